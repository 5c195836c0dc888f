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

/// Every normal stress servo-controlled to `target` (Pa).
fn isotropic_servo(dim: Dim, target: f64, c: &mut ControlSpec) {
    for i in 0..dim.n() {
        c.components[i] = Component::Stress(target);
    }
}

/// Whether every normal stress is within `tol` of `target` (relative).
fn stress_met(w: &World, target: f64, tol: f64) -> bool {
    let s = &w.measures.stress;
    (0..w.dim().n()).all(|a| (get(s, a, a) - target).abs() <= tol * target.abs())
}

/// The equilibrium end of the stress-target stages: more than 10 steps, the unbalanced-force
/// ratio below the rule's, every normal stress at `target`.
fn at_stress_target(w: &World, p: &Progress, rule: &EndRule, target: f64) -> bool {
    p.stage_steps > 10
        && w.measures.unbalanced <= rule.unbalanced
        && stress_met(w, target, rule.stress_tolerance)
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
/// if `target_porosity` is set and not reached at equilibrium, friction is halved and the
/// packing re-equilibrated (down to frictionless). The law's friction is restored at the end.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Compact {
    /// Confining stress (Pa).
    pub pressure: f64,
    /// Starting compaction friction.
    pub friction: f64,
    /// Porosity to reach (area porosity in 2D).
    pub target_porosity: Option<f64>,
}

impl Kind for Compact {
    fn control(&self, dim: Dim, _: &DMat3, _: &Progress, c: &mut ControlSpec) {
        isotropic_servo(dim, self.pressure, c);
    }
    fn end(&self, w: &mut World, p: &mut Progress, rule: &EndRule, _: &DMat3) -> Outcome {
        if !at_stress_target(w, p, rule, self.pressure) {
            return Outcome::Continue;
        }
        let mu = w.law.friction();
        match self.target_porosity {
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
    fn end(&self, w: &mut World, p: &mut Progress, rule: &EndRule, _: &DMat3) -> Outcome {
        at_stress_target(w, p, rule, self.stress)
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
}

/// Triaxial compression (or extension) (3D): ε11 prescribed; σ22 = σ33 servo-controlled so that
/// p stays fixed (`lateral_constant` false), or each held at its value at the stage start (the
/// conventional test: σ3 constant, p rising by q/3). Ends when γoct (or, with `axial`, |ε11|) has
/// grown by `strain`.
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
    /// The lateral stresses held at their stage-start values instead of p held.
    pub lateral_constant: bool,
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
        if self.lateral_constant {
            c.components[1] = Component::Stress(get(&p.start_stress, 1, 1));
            c.components[2] = Component::Stress(get(&p.start_stress, 2, 2));
        } else {
            c.components[1] = Component::HoldMean;
            c.components[2] = Component::HoldMean;
            c.mean_stress = Some(self.mean_stress);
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
    /// Cyclic stress ratio τa / p0, p0 the mean stress at the stage start.
    StressRatio(f64),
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
            CyclicAmplitude::StressRatio(r) => (
                super::shear_stress_along(&w.measures.stress, &self.direction, dim),
                r * p.start_p,
            ),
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
        if let Some(limit) = self.until_ru {
            let pm = crate::math::mean_normal(&w.measures.stress, w.dim());
            if p.start_p > 0.0 && 1.0 - pm / p.start_p >= limit {
                return Outcome::Ended(EndReason::PorePressureRatio);
            }
        }
        let xi = strain_along(d, &self.direction, w.dim());
        if let Some(limit) = self.until_double_amplitude {
            if (xi - p.reversal_strain).abs() >= limit {
                return Outcome::Ended(EndReason::DoubleAmplitudeStrain);
            }
        }
        let (x, a) = self.measure(w, p, d);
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
}
