//! The stage kinds of a loading programme, each in one place: the control it sets on the cell,
//! the rule that ends it, and how far it has gone. [`StageKind`](super::StageKind) holds one of
//! them; [`Kind`] is what the programme asks of each.

use super::{strain_along, EndReason, EndRule, Progress};
use crate::control::{Component, ControlSpec};
use crate::math::{gamma_invariant, get, Dim, VOIGT};
use crate::state::World;
use glam::DMat3;
use serde::{Deserialize, Serialize};

/// What the programme asks of a stage kind. `d` is the strain since the stage started.
pub(super) trait Kind {
    /// Sets the driven components of `c` (at a stage start, after a resume, at a new leg).
    fn control(&self, dim: Dim, d: &DMat3, p: &Progress, c: &mut ControlSpec);
    /// Whether the stage has ended after a step; it may change the world (compaction lowers the
    /// friction) or the progress (a cyclic stage turns to its next leg).
    fn end(&self, w: &mut World, p: &mut Progress, rule: &EndRule, d: &DMat3) -> Outcome;
    /// Fraction done, in [0, 1], when it is known.
    fn fraction(&self, _w: &World, _p: &Progress, _d: &DMat3) -> Option<f64> {
        None
    }
    /// The strain along the stage's own direction since its start, the measure its end rule
    /// uses (shear and cyclic stages: along their direction; triaxial: ε11; strain paths: the
    /// leading component); `None` for stages without a direction.
    fn along(&self, _dim: Dim, _d: &DMat3) -> Option<f64> {
        None
    }
    /// Cycles done since the stage start (cyclic stages).
    fn cycles(&self, _w: &World, _p: &Progress, _d: &DMat3) -> Option<f64> {
        None
    }
}

/// What [`Kind::end`] found.
pub(super) enum Outcome {
    /// Go on.
    Continue,
    /// Go on under a new control (a cyclic stage's next leg).
    Recontrol,
    /// The stage has ended.
    Ended(EndReason),
}

impl From<Option<EndReason>> for Outcome {
    fn from(r: Option<EndReason>) -> Outcome {
        r.map_or(Outcome::Continue, Outcome::Ended)
    }
}

/// Largest shear stress a consolidation stage ends with, relative to its mean stress (1e-3: a
/// stress ratio τ/p of 0.1 %, a fiftieth of the smallest cyclic stress ratio a laboratory
/// applies), unless the stage's stress tolerance is tighter.
pub const SHEAR_TOLERANCE: f64 = 1e-3;

/// Every normal stress servo-controlled to `target` (Pa), every shear stress to zero.
fn isotropic_servo(dim: Dim, target: f64, c: &mut ControlSpec) {
    principal_servo(dim, [target; 3], c);
}

/// Normal stress a servo-controlled to `targets[a]` (Pa), every shear stress to zero: a
/// consolidation to principal stresses along the cell's axes.
fn principal_servo(dim: Dim, targets: [f64; 3], c: &mut ControlSpec) {
    for (i, &(a, b)) in VOIGT.iter().enumerate() {
        if dim.has_component(i) {
            c.components[i] = Component::Stress(if a == b { targets[a] } else { 0.0 });
        }
    }
}

/// Whether every normal stress a is within `tol` of `targets[a]` (relative), and every shear
/// stress within [`SHEAR_TOLERANCE`] (or `tol` if tighter) of zero, relative to the mean target.
fn principal_met(w: &World, targets: [f64; 3], tol: f64) -> bool {
    let s = &w.measures.stress;
    let dim = w.dim();
    let n = dim.n();
    let mean = targets[..n].iter().sum::<f64>() / n as f64;
    let shear_tol = tol.min(SHEAR_TOLERANCE) * mean.abs();
    VOIGT.iter().enumerate().all(|(i, &(a, b))| {
        !dim.has_component(i)
            || if a == b {
                (get(s, a, a) - targets[a]).abs() <= tol * targets[a].abs()
            } else {
                get(s, a, b).abs() <= shear_tol
            }
    })
}

/// The equilibrium end of the consolidation stages: more than 10 steps, the unbalanced-force
/// ratio below the rule's, every normal stress at its target and no shear stress.
fn at_principal_target(w: &World, p: &Progress, rule: &EndRule, targets: [f64; 3]) -> bool {
    p.stage_steps > 10
        && w.measures.unbalanced <= rule.unbalanced
        && principal_met(w, targets, rule.stress_tolerance)
}

/// [`at_principal_target`] with every normal stress at `target`.
fn at_stress_target(w: &World, p: &Progress, rule: &EndRule, target: f64) -> bool {
    at_principal_target(w, p, rule, [target; 3])
}

/// Rate components of a direction of unit shear invariant at `rate` (1/s).
fn direction_components(dir: &DMat3, rate: f64) -> [Component; 6] {
    let mut c = [Component::Rate(0.0); 6];
    for (i, &(a, b)) in VOIGT.iter().enumerate() {
        c[i] = Component::Rate(rate * get(dir, a, b));
    }
    c
}

/// Compaction of a generated packing: isotropic servo to `pressure` with friction `friction`;
/// if a density `target` is set and not reached at equilibrium, friction is halved and the
/// packing re-equilibrated (down to frictionless); as soon as the porosity reaches the target
/// (checked every [`TARGET_CHECK`] steps while the friction is lowered) the starting friction
/// comes back and the grains are stopped, which ends the densification there rather than at the
/// next equilibrium. The law's friction is restored at the end.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Compact {
    /// Confining stress (Pa).
    pub pressure: f64,
    /// Starting compaction friction.
    pub friction: f64,
    /// Density to reach.
    pub target: Option<Density>,
}

/// The density a compaction aims at.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Density {
    /// A porosity (area porosity in 2D).
    Porosity(f64),
    /// A relative density (a fraction) between the world's void-ratio limits, which are found
    /// before the compaction when the world has none ([`super::density`]).
    Relative(f64),
}

impl Compact {
    /// The porosity this compaction aims at, if any (for a relative density, from the world's
    /// void-ratio limits).
    pub fn target_porosity(&self, w: &World) -> Option<f64> {
        match self.target? {
            Density::Porosity(n) => Some(n),
            Density::Relative(dr) => {
                let e = w.params.void_ratio_limits?.void_ratio(dr);
                Some(e / (1.0 + e))
            }
        }
    }
}

/// How close the mean stress is to a consolidation's target `p`, in [0, 1].
fn closeness(w: &World, p: f64) -> Option<f64> {
    (p > 0.0).then(|| crate::math::mean_normal(&w.measures.stress, w.dim()) / p)
}

/// Steps between the porosity checks of a compaction whose friction is lowered.
pub const TARGET_CHECK: u64 = 25;

impl Kind for Compact {
    fn control(&self, dim: Dim, _: &DMat3, _: &Progress, c: &mut ControlSpec) {
        isotropic_servo(dim, self.pressure, c);
    }
    fn fraction(&self, w: &World, _: &Progress, _: &DMat3) -> Option<f64> {
        closeness(w, self.pressure)
    }
    fn end(&self, w: &mut World, p: &mut Progress, rule: &EndRule, _: &DMat3) -> Outcome {
        let mu = w.law.friction();
        let target = self.target_porosity(w);
        if let Some(t) = target {
            let lowered = mu < self.friction;
            if lowered && p.stage_steps.is_multiple_of(TARGET_CHECK) && w.porosity() <= t {
                // The collapse the lower friction set off is stopped where it is: the friction
                // back, the grains at rest, the servo's memory of the stress deficit of the
                // collapse cleared (else it keeps squeezing the cell).
                w.law.set_friction(self.friction);
                w.particles.vel.fill(glam::DVec3::ZERO);
                w.particles.spin.fill(glam::DVec3::ZERO);
                w.servo = crate::control::ServoMemory::default();
                return Outcome::Continue;
            }
        }
        if !at_stress_target(w, p, rule, self.pressure) {
            return Outcome::Continue;
        }
        match target {
            Some(t) if w.porosity() > t && mu > 0.0 => {
                let next = if mu < 0.01 { 0.0 } else { 0.5 * mu };
                w.law.set_friction(next);
                Outcome::Continue
            }
            _ => Outcome::Ended(EndReason::StressTarget),
        }
    }
}

/// Isotropic compression (or unloading) to `stress` and hold: servo on every normal component,
/// no shear; ends in equilibrium at the target.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Isotropic {
    /// Target σ0 (Pa).
    pub stress: f64,
}

impl Kind for Isotropic {
    fn control(&self, dim: Dim, _: &DMat3, _: &Progress, c: &mut ControlSpec) {
        isotropic_servo(dim, self.stress, c);
    }
    fn fraction(&self, w: &World, _: &Progress, _: &DMat3) -> Option<f64> {
        closeness(w, self.stress)
    }
    fn end(&self, w: &mut World, p: &mut Progress, rule: &EndRule, _: &DMat3) -> Outcome {
        at_stress_target(w, p, rule, self.stress)
            .then_some(EndReason::StressTarget)
            .into()
    }
}

/// Anisotropic consolidation to principal stresses along the cell's axes: servo on each normal
/// stress to its target, every shear stress to zero; ends in equilibrium at the targets.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Anisotropic {
    /// Targets σ11, σ22, σ33 (Pa; σ33 unused in 2D).
    pub stresses: [f64; 3],
}

impl Kind for Anisotropic {
    fn control(&self, dim: Dim, _: &DMat3, _: &Progress, c: &mut ControlSpec) {
        principal_servo(dim, self.stresses, c);
    }
    fn fraction(&self, w: &World, _: &Progress, _: &DMat3) -> Option<f64> {
        let n = w.dim().n();
        closeness(w, self.stresses[..n].iter().sum::<f64>() / n as f64)
    }
    fn end(&self, w: &mut World, p: &mut Progress, rule: &EndRule, _: &DMat3) -> Outcome {
        at_principal_target(w, p, rule, self.stresses)
            .then_some(EndReason::StressTarget)
            .into()
    }
}

/// One-dimensional (K0) consolidation, as in an oedometer: the axial stress σaa servo-controlled
/// to `stress`, the lateral normal strains held at zero, every shear stress servo-controlled to
/// zero; ends in equilibrium with σaa at its target. The lateral stresses follow: σ3/σ1 at the
/// end is the packing's K0.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Oedometer {
    /// Target axial stress (Pa).
    pub stress: f64,
    /// The axis a (0, 1, 2 for x1, x2, x3): the vertical.
    pub axis: usize,
}

impl Kind for Oedometer {
    fn control(&self, dim: Dim, _: &DMat3, _: &Progress, c: &mut ControlSpec) {
        principal_servo(dim, [0.0; 3], c);
        for a in 0..dim.n() {
            c.components[a] = if a == self.axis {
                Component::Stress(self.stress)
            } else {
                Component::Rate(0.0)
            };
        }
    }
    fn fraction(&self, w: &World, _: &Progress, _: &DMat3) -> Option<f64> {
        let axial = get(&w.measures.stress, self.axis, self.axis);
        (self.stress > 0.0).then(|| axial / self.stress)
    }
    fn end(&self, w: &mut World, p: &mut Progress, rule: &EndRule, _: &DMat3) -> Outcome {
        let s = &w.measures.stress;
        let dim = w.dim();
        let tol = rule.stress_tolerance;
        let axial = (get(s, self.axis, self.axis) - self.stress).abs() <= tol * self.stress;
        let shear_tol = tol.min(SHEAR_TOLERANCE) * crate::math::mean_normal(s, dim).abs();
        let no_shear = VOIGT
            .iter()
            .enumerate()
            .all(|(i, &(a, b))| a == b || !dim.has_component(i) || get(s, a, b).abs() <= shear_tol);
        (p.stage_steps > 10 && w.measures.unbalanced <= rule.unbalanced && axial && no_shear)
            .then_some(EndReason::StressTarget)
            .into()
    }
}

/// Shear at constant mean stress along a deviatoric strain-rate direction; the volumetric rate is
/// servo-controlled to hold p. Ends when the strain along the direction has grown by `strain`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Shear {
    /// Deviatoric direction (compression positive), normalized so its γ invariant is 1.
    pub direction: DMat3,
    /// Mean stress held (Pa).
    pub mean_stress: f64,
    /// Increment of the shear invariant along the direction (γ in 2D, γoct in 3D).
    pub strain: f64,
    /// Rate of that invariant (1/s).
    pub rate: f64,
    /// Simple shear (with spin) for shear components instead of pure shear.
    pub simple: bool,
}

impl Kind for Shear {
    fn control(&self, _: Dim, _: &DMat3, _: &Progress, c: &mut ControlSpec) {
        c.components = direction_components(&self.direction, self.rate);
        c.mean_stress = Some(self.mean_stress);
        c.volumetric_servo = true;
        c.simple_shear = self.simple;
    }
    fn end(&self, w: &mut World, _: &mut Progress, _: &EndRule, d: &DMat3) -> Outcome {
        (strain_along(d, &self.direction, w.dim()) >= self.strain)
            .then_some(EndReason::StrainTarget)
            .into()
    }
    fn fraction(&self, w: &World, _: &Progress, d: &DMat3) -> Option<f64> {
        Some(strain_along(d, &self.direction, w.dim()) / self.strain)
    }
    fn along(&self, dim: Dim, d: &DMat3) -> Option<f64> {
        Some(strain_along(d, &self.direction, dim))
    }
}

/// Triaxial compression (or extension) (3D): ε11 prescribed; the lateral sides as [`Lateral`]
/// says: σ22 = σ33 servo-controlled so that p stays fixed, each held at its value at the stage
/// start (the conventional drained test: σ3 constant, p rising by q/3), or undrained (constant
/// volume: ε22 = ε33 = −ε11/2, p free). Ends when γoct (or, with `axial`, |ε11|) has grown by
/// `strain`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Triaxial {
    /// Mean stress held (Pa), at constant p.
    pub mean_stress: f64,
    /// Increment of γoct, or of |ε11| with `axial`.
    pub strain: f64,
    /// `strain` is the axial strain ε11 instead of γoct.
    pub axial: bool,
    /// Rate of γoct (1/s).
    pub rate: f64,
    /// Extension instead of compression.
    pub extension: bool,
    /// What the lateral sides do.
    pub lateral: Lateral,
}

/// The lateral sides of a triaxial stage.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Lateral {
    /// Drained at constant p: σ22 = σ33 servo-controlled so that p stays at its target.
    MeanStress,
    /// Drained at constant cell pressure: σ22, σ33 held at their stage-start values.
    Constant,
    /// Undrained: the volume held (ε22 = ε33 = −ε11/2), p free.
    Undrained,
}

impl Triaxial {
    fn done(&self, w: &World, d: &DMat3) -> f64 {
        if self.axial {
            get(d, 0, 0).abs()
        } else {
            gamma_invariant(d, w.dim())
        }
    }
}

impl Kind for Triaxial {
    fn control(&self, _: Dim, _: &DMat3, p: &Progress, c: &mut ControlSpec) {
        // With lateral strains ≈ −ε11/2, γoct = √2 ε11: ε̇11 = rate/√2.
        let r = self.rate / 2f64.sqrt();
        c.components[0] = Component::Rate(if self.extension { -r } else { r });
        match self.lateral {
            Lateral::Constant => {
                c.components[1] = Component::Stress(get(&p.start_stress, 1, 1));
                c.components[2] = Component::Stress(get(&p.start_stress, 2, 2));
            }
            Lateral::MeanStress => {
                c.components[1] = Component::HoldMean;
                c.components[2] = Component::HoldMean;
                c.mean_stress = Some(self.mean_stress);
            }
            Lateral::Undrained => {
                let lateral = if self.extension { 0.5 * r } else { -0.5 * r };
                c.components[1] = Component::Rate(lateral);
                c.components[2] = Component::Rate(lateral);
            }
        }
    }
    fn end(&self, w: &mut World, _: &mut Progress, _: &EndRule, d: &DMat3) -> Outcome {
        (self.done(w, d) >= self.strain)
            .then_some(EndReason::StrainTarget)
            .into()
    }
    fn fraction(&self, w: &World, _: &Progress, d: &DMat3) -> Option<f64> {
        Some(self.done(w, d) / self.strain)
    }
    fn along(&self, _: Dim, d: &DMat3) -> Option<f64> {
        Some(get(d, 0, 0))
    }
}

/// Strain-controlled: each listed component changes by its increment at a common pace, the
/// others are held at zero rate, or servo-controlled where a stress is given. Ends when the
/// largest increment is reached.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StrainPath {
    /// Strain increments per Voigt component (tensor components, compression positive).
    pub increments: [f64; 6],
    /// Stress targets per Voigt component (Pa); those components are servo-controlled.
    pub stress: [Option<f64>; 6],
    /// Rate of the largest increment (1/s).
    pub rate: f64,
}

impl StrainPath {
    /// How far the largest increment has gone (1 when there is none).
    fn lead_fraction(&self, d: &DMat3) -> f64 {
        let (mut best, mut idx) = (0.0f64, None);
        for (i, x) in self.increments.iter().enumerate() {
            if x.abs() > best {
                best = x.abs();
                idx = Some(i);
            }
        }
        match idx {
            Some(i) => {
                let (a, b) = VOIGT[i];
                get(d, a, b) / self.increments[i]
            }
            None => 1.0,
        }
    }
}

impl Kind for StrainPath {
    fn control(&self, _: Dim, _: &DMat3, _: &Progress, c: &mut ControlSpec) {
        let lead = self.increments.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        for i in 0..6 {
            c.components[i] = match self.stress[i] {
                Some(t) => Component::Stress(t),
                None if lead > 0.0 => Component::Rate(self.rate * self.increments[i] / lead),
                None => Component::Rate(0.0),
            };
        }
    }
    fn end(&self, _: &mut World, _: &mut Progress, _: &EndRule, d: &DMat3) -> Outcome {
        (self.lead_fraction(d) >= 1.0)
            .then_some(EndReason::StrainTarget)
            .into()
    }
    fn fraction(&self, _: &World, _: &Progress, d: &DMat3) -> Option<f64> {
        Some(self.lead_fraction(d))
    }
    fn along(&self, _: Dim, d: &DMat3) -> Option<f64> {
        let lead = (0..6).max_by(|&a, &b| {
            self.increments[a]
                .abs()
                .total_cmp(&self.increments[b].abs())
                .then(b.cmp(&a))
        })?;
        let (a, b) = VOIGT[lead];
        Some(get(d, a, b))
    }
}

/// How a cyclic stage sets its reversals: at a strain along the direction, or at a shear stress
/// along it (τ of [`shear_stress_along`](super::shear_stress_along)).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum CyclicAmplitude {
    /// Strain amplitude along the direction (measured from the stage start; with a direction of
    /// unit largest shear strain, the engineering shear strain).
    Strain(f64),
    /// Shear stress amplitude τa (Pa).
    Stress(f64),
    /// Mean-stress ratio τa / p0, p0 the mean stress at the stage start.
    MeanStressRatio(f64),
    /// The laboratory's cyclic stress ratio τa / σ′n0, σ′n0 the normal stress σaa (a = `normal`,
    /// 0 to 2) at the stage start: σ′v0 of cyclic simple shear (the vertical x2), σ′3c of cyclic
    /// triaxial (the lateral stress σ22).
    StressRatio {
        /// τa / σ′n0.
        ratio: f64,
        /// The axis a of σ′n0.
        normal: usize,
    },
}

/// The pore pressure ratio of the liquefaction criterion (Idriss & Boulanger 2008: ru ≥ 0.9 to 1).
pub const LIQUEFACTION_RU: f64 = 0.9;
/// The double-amplitude strain of the liquefaction criterion (5 %, the usual laboratory one).
pub const LIQUEFACTION_DOUBLE_AMPLITUDE: f64 = 0.05;
/// The single-amplitude strain of the liquefaction criterion (3 %).
pub const LIQUEFACTION_SINGLE_AMPLITUDE: f64 = 0.03;

/// The cycles a cyclic stage took to meet each liquefaction criterion (cycles since its start,
/// counted from the controlled quantity's progress through the legs; `None` until met): what a
/// CSR–N curve is drawn from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Liquefaction {
    /// Cycles to ru ≥ [`LIQUEFACTION_RU`].
    pub ru: Option<f64>,
    /// Cycles to a double-amplitude strain ≥ [`LIQUEFACTION_DOUBLE_AMPLITUDE`] (between the last
    /// reversal and now).
    pub double_amplitude: Option<f64>,
    /// Cycles to a single-amplitude strain ≥ [`LIQUEFACTION_SINGLE_AMPLITUDE`] (from the stage
    /// start).
    pub single_amplitude: Option<f64>,
}

/// Cyclic shear along a direction: n cycles between +A and −A, then back to zero. Leg k of the
/// progress goes to +A (k even), to −A (k odd), and the last leg, 2n, back to 0. A is a strain
/// along the direction, measured from the stage start, or a shear stress along it (the strain is
/// then driven at the stage's rate and reverses when τ reaches ±τa: a rate-controlled cyclic
/// test with load reversals). Drained: at constant p (the volumetric rate servo-controlled);
/// undrained: at constant volume (the deviatoric direction only, every other strain component
/// held, p free: an undrained test on saturated sand).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cyclic {
    /// Deviatoric direction (scenarios give it unit largest shear strain,
    /// [`crate::math::normalize_max_shear`]).
    pub direction: DMat3,
    /// Mean stress held (Pa), when drained.
    pub mean_stress: f64,
    /// Constant volume instead of constant p.
    pub undrained: bool,
    /// End as soon as the pore pressure ratio ru = 1 − p / p0 reaches this (p0: p at the stage
    /// start), whatever cycle it is in.
    pub until_ru: Option<f64>,
    /// End as soon as the double-amplitude strain (between the last reversal and now, along the
    /// direction) reaches this.
    pub until_double_amplitude: Option<f64>,
    /// Where the legs reverse.
    pub amplitude: CyclicAmplitude,
    /// Number of cycles.
    pub cycles: u32,
    /// Strain rate (1/s).
    pub rate: f64,
    /// Simple shear for shear components.
    pub simple: bool,
}

impl Cyclic {
    /// The sign of the target of leg `leg`: +1 (even legs before the last), −1 (odd), 0 (the
    /// last, back to zero).
    fn side(&self, leg: usize) -> f64 {
        if leg >= 2 * self.cycles as usize {
            0.0
        } else if leg.is_multiple_of(2) {
            1.0
        } else {
            -1.0
        }
    }

    /// The controlled quantity now (strain along the direction, or τ) and the amplitude it
    /// reverses at.
    fn measure(&self, w: &World, p: &Progress, d: &DMat3) -> (f64, f64) {
        let dim = w.dim();
        match self.amplitude {
            CyclicAmplitude::Strain(a) => (strain_along(d, &self.direction, dim), a),
            CyclicAmplitude::Stress(t) => (
                super::shear_stress_along(&w.measures.stress, &self.direction, dim),
                t,
            ),
            CyclicAmplitude::MeanStressRatio(r) => (
                super::shear_stress_along(&w.measures.stress, &self.direction, dim),
                r * p.start_p,
            ),
            CyclicAmplitude::StressRatio { ratio, normal } => (
                super::shear_stress_along(&w.measures.stress, &self.direction, dim),
                ratio * get(&p.start_stress, normal, normal),
            ),
        }
    }

    /// Cycles done since the stage start: a quarter for the first leg (0 to +A), a half for
    /// each leg between the amplitudes, a quarter for the last (−A to 0), each leg counted by the
    /// fraction of its way the controlled quantity `x` has gone (amplitude `a`); the stage
    /// counts the furthest it has gone ([`Progress::cycles`]).
    fn cycles_done(&self, leg: usize, x: f64, a: f64) -> f64 {
        let last = 2 * self.cycles as usize;
        let part = |f: f64| {
            if f.is_finite() {
                f.clamp(0.0, 1.0)
            } else {
                0.0
            }
        };
        if leg == 0 {
            0.25 * part(x / a)
        } else if leg >= last {
            self.cycles as f64 - 0.25 + 0.25 * part((x + a) / a)
        } else {
            let s = self.side(leg);
            0.25 + 0.5 * (leg - 1) as f64 + 0.5 * part((x + s * a) / (2.0 * s * a))
        }
    }

    /// Records the cycles done at this step, and those at which each liquefaction criterion is
    /// first met.
    fn track_liquefaction(&self, w: &World, p: &mut Progress, xi: f64, x: f64, a: f64) {
        // The furthest the legs have gone: a stress-controlled leg whose τ falls back before
        // the amplitude (flow liquefaction) does not count backwards.
        let n = self.cycles_done(p.leg, x, a).max(p.cycles.1);
        p.cycles = (p.cycles.1, n);
        let pm = crate::math::mean_normal(&w.measures.stress, w.dim());
        let l = &mut p.liquefaction;
        if p.start_p > 0.0 && 1.0 - pm / p.start_p >= LIQUEFACTION_RU {
            l.ru.get_or_insert(n);
        }
        if (xi - p.reversal_strain).abs() >= LIQUEFACTION_DOUBLE_AMPLITUDE {
            l.double_amplitude.get_or_insert(n);
        }
        if xi.abs() >= LIQUEFACTION_SINGLE_AMPLITUDE {
            l.single_amplitude.get_or_insert(n);
        }
    }
}

impl Kind for Cyclic {
    fn control(&self, _: Dim, _: &DMat3, p: &Progress, c: &mut ControlSpec) {
        // Even legs go up (to +A, and the last one from −A back to 0), odd legs down to −A.
        let sign = if p.leg % 2 == 1 { -1.0 } else { 1.0 };
        c.components = direction_components(&self.direction, sign * self.rate);
        c.mean_stress = (!self.undrained).then_some(self.mean_stress);
        c.volumetric_servo = !self.undrained;
        c.simple_shear = self.simple;
    }
    fn end(&self, w: &mut World, p: &mut Progress, _: &EndRule, d: &DMat3) -> Outcome {
        let xi = strain_along(d, &self.direction, w.dim());
        let (x, a) = self.measure(w, p, d);
        self.track_liquefaction(w, p, xi, x, a);
        if let Some(limit) = self.until_ru {
            let pm = crate::math::mean_normal(&w.measures.stress, w.dim());
            if p.start_p > 0.0 && 1.0 - pm / p.start_p >= limit {
                return Outcome::Ended(EndReason::PorePressureRatio);
            }
        }
        if let Some(limit) = self.until_double_amplitude {
            if (xi - p.reversal_strain).abs() >= limit {
                return Outcome::Ended(EndReason::DoubleAmplitudeStrain);
            }
        }
        let target = self.side(p.leg) * a;
        let last = 2 * self.cycles as usize;
        let leg = p.leg;
        let reached = if leg % 2 == 1 {
            x <= target
        } else {
            x >= target
        };
        if !reached {
            Outcome::Continue
        } else if leg == last {
            Outcome::Ended(if matches!(self.amplitude, CyclicAmplitude::Strain(_)) {
                EndReason::StrainTarget
            } else {
                EndReason::StressTarget
            })
        } else {
            p.leg += 1;
            p.reversal_strain = xi;
            Outcome::Recontrol
        }
    }
    fn fraction(&self, _: &World, p: &Progress, _: &DMat3) -> Option<f64> {
        Some(p.leg as f64 / (2.0 * self.cycles as f64 + 1.0))
    }
    fn along(&self, dim: Dim, d: &DMat3) -> Option<f64> {
        Some(strain_along(d, &self.direction, dim))
    }
    fn cycles(&self, _: &World, p: &Progress, _: &DMat3) -> Option<f64> {
        Some(p.cycles.1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cyclic(cycles: u32) -> Cyclic {
        Cyclic {
            direction: DMat3::ZERO,
            mean_stress: 0.0,
            undrained: true,
            until_ru: None,
            until_double_amplitude: None,
            amplitude: CyclicAmplitude::Strain(0.01),
            cycles,
            rate: 1.0,
            simple: false,
        }
    }

    /// Cycles counted along the legs, by hand: a quarter to +A, a half from +A to −A and back,
    /// a quarter from −A to 0, each leg by the share of its way done.
    #[test]
    fn cycles_are_counted_along_the_legs() {
        let c = cyclic(3);
        let a = 0.01;
        let close = |x: f64, y: f64| assert!((x - y).abs() < 1e-12, "{x} vs {y}");
        close(c.cycles_done(0, 0.0, a), 0.0);
        close(c.cycles_done(0, 0.5 * a, a), 0.125);
        close(c.cycles_done(0, a, a), 0.25);
        // Leg 1, +A to −A: at 0 half-way, 0.5 cycles.
        close(c.cycles_done(1, a, a), 0.25);
        close(c.cycles_done(1, 0.0, a), 0.5);
        close(c.cycles_done(1, -a, a), 0.75);
        // Leg 2, −A to +A.
        close(c.cycles_done(2, -a, a), 0.75);
        close(c.cycles_done(2, 0.5 * a, a), 0.75 + 0.5 * 0.75);
        // Leg 5 (the third cycle's second half) and the last leg, −A to 0.
        close(c.cycles_done(5, 0.0, a), 2.5);
        close(c.cycles_done(6, -a, a), 2.75);
        close(c.cycles_done(6, 0.0, a), 3.0);
        // A leg cut short or overshot counts no more than its share.
        close(c.cycles_done(1, -2.0 * a, a), 0.75);
        close(c.cycles_done(0, -a, a), 0.0);
    }
}
