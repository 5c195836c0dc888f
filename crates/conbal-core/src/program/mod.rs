//! Loading programs: stages that drive the controller and decide when they end, and [`Run`], the
//! whole resumable simulation (world + stages + progress), which is what a checkpoint holds.

pub mod locus;

use crate::control::{Component, ControlSpec};
use crate::math::{ddot, deviator, gamma_invariant, get, Dim, VOIGT};
use crate::state::World;
use crate::step::{Pipeline, StepError};
use glam::DMat3;
use serde::{Deserialize, Serialize};

/// What a stage does.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum StageKind {
    /// Compaction of a generated packing: isotropic servo to `pressure` with friction `friction`;
    /// if `target_porosity` is set and not reached at equilibrium, friction is halved and the
    /// packing re-equilibrated (down to frictionless). The law's friction is restored at the end.
    Compact {
        /// Confining stress (Pa).
        pressure: f64,
        /// Starting compaction friction.
        friction: f64,
        /// Porosity to reach (area porosity in 2D).
        target_porosity: Option<f64>,
    },
    /// Isotropic compression (or unloading) to `stress` and hold: servo on every normal component,
    /// no shear.
    Isotropic {
        /// Target σ0 (Pa).
        stress: f64,
    },
    /// Shear at constant mean stress along a deviatoric strain-rate direction; the volumetric rate is
    /// servo-controlled to hold p. Ends when the strain along the direction has grown by `strain`.
    Shear {
        /// Deviatoric direction (compression positive), normalized so its γ invariant is 1.
        direction: DMat3,
        /// Mean stress held (Pa).
        mean_stress: f64,
        /// Increment of the shear invariant along the direction (γ in 2D, γoct in 3D).
        strain: f64,
        /// Rate of that invariant (1/s).
        rate: f64,
        /// Simple shear (with spin) for shear components instead of pure shear.
        simple: bool,
    },
    /// Triaxial compression (or extension) at constant p (3D): ε11 prescribed, σ22 = σ33
    /// servo-controlled so that p stays fixed. Ends when γoct has grown by `strain`.
    Triaxial {
        /// Mean stress held (Pa).
        mean_stress: f64,
        /// Increment of γoct.
        strain: f64,
        /// Rate of γoct (1/s).
        rate: f64,
        /// Extension instead of compression.
        extension: bool,
    },
    /// Strain-controlled: each listed component changes by its increment at a common pace, the
    /// others are held at zero rate, or servo-controlled where a stress is given.
    Strain {
        /// Strain increments per Voigt component (tensor components, compression positive).
        increments: [f64; 6],
        /// Stress targets per Voigt component (Pa); those components are servo-controlled.
        stress: [Option<f64>; 6],
        /// Rate of the largest increment (1/s).
        rate: f64,
    },
    /// Cyclic shear at constant p along a direction: n cycles between +amplitude and −amplitude
    /// of the strain along the direction, measured from the stage start, then back to zero.
    Cyclic {
        /// Deviatoric direction, normalized as in `Shear`.
        direction: DMat3,
        /// Mean stress held (Pa).
        mean_stress: f64,
        /// Strain amplitude along the direction.
        amplitude: f64,
        /// Number of cycles.
        cycles: u32,
        /// Strain rate (1/s).
        rate: f64,
        /// Simple shear for shear components.
        simple: bool,
    },
    /// Yield-locus probing (Phillips): probes, with optional prestraining, run on copies of the
    /// state at the stage start, which the stage leaves unchanged (see [`locus`]).
    YieldLocus(locus::LocusSpec),
}

/// When a stage may end.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EndRule {
    /// Relative tolerance on stress targets, |σ − σ_t| ≤ tol σ_t.
    pub stress_tolerance: f64,
    /// Equilibrium: unbalanced-force ratio at most this.
    pub unbalanced: f64,
    /// Stage ends after this many steps whatever else (None: no limit).
    pub max_steps: Option<u64>,
}

/// One stage of a loading program.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stage {
    /// Name used in outputs.
    pub name: String,
    /// What it does.
    pub kind: StageKind,
    /// When it ends.
    pub end: EndRule,
    /// Cap on servo strain rates (1/s).
    pub max_rate: f64,
    /// Servo gain (see [`ControlSpec::gain`]).
    pub gain: f64,
}

/// Why a stage ended.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum EndReason {
    /// Its strain target was reached.
    StrainTarget,
    /// Its stress target was met within tolerance in equilibrium.
    StressTarget,
    /// Its step limit was reached first.
    StepLimit,
    /// An experiment on copies of the state (yield-locus probing) is complete.
    Experiment,
}

/// Progress through the program.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    /// Index of the current stage (== stages.len() when finished).
    pub stage: usize,
    /// Steps done in the current stage.
    pub stage_steps: u64,
    /// Strain at the start of the current stage.
    pub start_strain: DMat3,
    /// Current leg of a cyclic stage.
    pub leg: usize,
    /// The law's own friction, saved while a compaction stage changes it.
    pub saved_friction: Option<f64>,
    /// How each finished stage ended, with its step count.
    pub ended: Vec<(String, EndReason, u64)>,
    /// The current stage has been set up (its start strain and friction recorded).
    pub started: bool,
}

impl Default for Progress {
    fn default() -> Progress {
        Progress {
            stage: 0,
            stage_steps: 0,
            start_strain: DMat3::ZERO,
            leg: 0,
            saved_friction: None,
            ended: Vec::new(),
            started: false,
        }
    }
}

/// A resumable simulation: the world, its stages and where it is in them.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Run {
    /// The world.
    pub world: World,
    /// The loading program.
    pub stages: Vec<Stage>,
    /// Where the program is.
    pub progress: Progress,
}

/// What an observer asks for after each step.
pub enum Flow {
    /// Go on.
    Continue,
    /// Stop the run now (the state stays consistent and can be checkpointed).
    Stop,
}

/// Receives the run after each step and at each stage end (outputs, progress bars, checkpoints).
pub trait Observer {
    /// Called after every step.
    fn step(&mut self, run: &Run) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>>;
    /// Called when stage `index` has ended (the run's progress already points past it).
    fn stage_end(
        &mut self,
        run: &Run,
        index: usize,
    ) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>>;
    /// Where the branches of a yield-locus stage report (None: they are not recorded).
    fn branches(&self) -> Option<&dyn locus::LocusObserver> {
        None
    }
    /// Called with the loci of yield-locus stage `index`, before its `stage_end`.
    fn loci(
        &mut self,
        _run: &Run,
        _index: usize,
        _loci: &[locus::Locus],
    ) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
        Ok(())
    }
}

/// Error of a run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The physics failed.
    #[error(transparent)]
    Step(#[from] StepError),
    /// An observer failed (I/O).
    #[error("{0}")]
    Observer(Box<dyn std::error::Error + Send + Sync>),
}

/// Normalizes a direction so that its deviatoric part has shear invariant 1.
pub fn normalize_direction(d: &DMat3, dim: Dim) -> Option<DMat3> {
    let dv = deviator(d, dim);
    let g = gamma_invariant(&dv, dim);
    (g > 0.0 && g.is_finite()).then(|| dv * (1.0 / g))
}

/// Signed strain along a normalized direction: the projection of dev(Δε) onto it, scaled so that
/// straining exactly along the direction by γ gives γ.
pub fn strain_along(delta: &DMat3, dir: &DMat3, dim: Dim) -> f64 {
    let dv = deviator(delta, dim);
    ddot(&dv, dir) / ddot(dir, dir)
}

fn direction_components(dir: &DMat3, rate: f64) -> [Component; 6] {
    let mut c = [Component::Rate(0.0); 6];
    for (i, &(a, b)) in VOIGT.iter().enumerate() {
        c[i] = Component::Rate(rate * get(dir, a, b));
    }
    c
}

impl Run {
    /// Number of the first locus of stage `index`: one more than the loci of the stages before.
    pub fn first_locus_id(&self, index: usize) -> usize {
        1 + self.stages[..index]
            .iter()
            .map(|s| match &s.kind {
                StageKind::YieldLocus(l) => l.loci(),
                _ => 0,
            })
            .sum::<usize>()
    }

    /// Whether every stage has ended.
    pub fn finished(&self) -> bool {
        self.progress.stage >= self.stages.len()
    }

    /// Strain accumulated since the current stage started.
    pub fn stage_strain(&self) -> DMat3 {
        self.world.strain - self.progress.start_strain
    }

    /// Fraction of the current stage done, in [0, 1], when it is known (strain-target stages).
    pub fn stage_fraction(&self) -> Option<f64> {
        let st = self.stages.get(self.progress.stage)?;
        let dim = self.world.dim();
        let d = self.stage_strain();
        let f = match &st.kind {
            StageKind::Shear {
                direction, strain, ..
            } => strain_along(&d, direction, dim) / strain,
            StageKind::Triaxial { strain, .. } => gamma_invariant(&d, dim) / strain,
            StageKind::Strain { increments, .. } => lead_fraction(increments, &d),
            StageKind::Cyclic { cycles, .. } => {
                self.progress.leg as f64 / (2.0 * *cycles as f64 + 1.0)
            }
            _ => return None,
        };
        Some(f.clamp(0.0, 1.0))
    }

    /// Sets the world's control for the current stage (at a stage start and after a resume).
    fn control_for_stage(&mut self) {
        let Some(st) = self.stages.get(self.progress.stage) else {
            self.world.control = ControlSpec::fixed();
            return;
        };
        let dim = self.world.dim();
        let mut c = ControlSpec {
            components: [Component::Rate(0.0); 6],
            mean_stress: None,
            volumetric_servo: false,
            max_rate: st.max_rate,
            gain: st.gain,
            simple_shear: false,
        };
        match &st.kind {
            StageKind::Compact { pressure: s, .. } | StageKind::Isotropic { stress: s } => {
                for i in 0..dim.n() {
                    c.components[i] = Component::Stress(*s);
                }
            }
            StageKind::Shear {
                direction,
                mean_stress,
                rate,
                simple,
                ..
            } => {
                c.components = direction_components(direction, *rate);
                c.mean_stress = Some(*mean_stress);
                c.volumetric_servo = true;
                c.simple_shear = *simple;
            }
            StageKind::Triaxial {
                mean_stress,
                rate,
                extension,
                ..
            } => {
                // With lateral strains ≈ −ε11/2, γoct = √2 ε11: ε̇11 = rate/√2.
                let r = rate / 2f64.sqrt();
                c.components[0] = Component::Rate(if *extension { -r } else { r });
                c.components[1] = Component::HoldMean;
                c.components[2] = Component::HoldMean;
                c.mean_stress = Some(*mean_stress);
            }
            StageKind::Strain {
                increments,
                stress,
                rate,
            } => {
                let lead = increments.iter().fold(0.0f64, |m, x| m.max(x.abs()));
                for i in 0..6 {
                    c.components[i] = match stress[i] {
                        Some(t) => Component::Stress(t),
                        None if lead > 0.0 => Component::Rate(rate * increments[i] / lead),
                        None => Component::Rate(0.0),
                    };
                }
            }
            StageKind::Cyclic {
                direction,
                mean_stress,
                rate,
                simple,
                ..
            } => {
                let d = self.stage_strain();
                let xi = strain_along(&d, direction, dim);
                let target = self.cyclic_target();
                let sign = if target >= xi { 1.0 } else { -1.0 };
                c.components = direction_components(direction, sign * rate);
                c.mean_stress = Some(*mean_stress);
                c.volumetric_servo = true;
                c.simple_shear = *simple;
            }
            StageKind::YieldLocus(_) => {}
        }
        self.world.control = c;
    }

    fn cyclic_target(&self) -> f64 {
        match &self.stages[self.progress.stage].kind {
            StageKind::Cyclic {
                amplitude, cycles, ..
            } => {
                let leg = self.progress.leg;
                if leg >= 2 * *cycles as usize {
                    0.0
                } else if leg.is_multiple_of(2) {
                    *amplitude
                } else {
                    -*amplitude
                }
            }
            _ => 0.0,
        }
    }

    fn stress_met(&self, target: f64, tol: f64) -> bool {
        let s = &self.world.measures.stress;
        (0..self.world.dim().n()).all(|a| (get(s, a, a) - target).abs() <= tol * target.abs())
    }

    /// Checks whether the current stage has ended; handles compaction's friction steps and cyclic
    /// legs. Returns the reason when it has.
    fn check_end(&mut self) -> Option<EndReason> {
        let st = self.stages[self.progress.stage].clone();
        let dim = self.world.dim();
        let d = self.stage_strain();
        let equilibrium = self.world.measures.unbalanced <= st.end.unbalanced;
        let reason = match &st.kind {
            StageKind::Compact {
                pressure,
                target_porosity,
                ..
            } => {
                if self.progress.stage_steps > 10
                    && equilibrium
                    && self.stress_met(*pressure, st.end.stress_tolerance)
                {
                    let mu = self.world.law.friction();
                    match target_porosity {
                        Some(t) if self.world.porosity() > *t && mu > 0.0 => {
                            let next = if mu < 0.01 { 0.0 } else { 0.5 * mu };
                            self.world.law.set_friction(next);
                            None
                        }
                        _ => Some(EndReason::StressTarget),
                    }
                } else {
                    None
                }
            }
            StageKind::Isotropic { stress } => (self.progress.stage_steps > 10
                && equilibrium
                && self.stress_met(*stress, st.end.stress_tolerance))
            .then_some(EndReason::StressTarget),
            StageKind::Shear {
                direction, strain, ..
            } => (strain_along(&d, direction, dim) >= *strain).then_some(EndReason::StrainTarget),
            StageKind::Triaxial { strain, .. } => {
                (gamma_invariant(&d, dim) >= *strain).then_some(EndReason::StrainTarget)
            }
            StageKind::Strain { increments, .. } => {
                (lead_fraction(increments, &d) >= 1.0).then_some(EndReason::StrainTarget)
            }
            StageKind::Cyclic {
                direction, cycles, ..
            } => {
                let xi = strain_along(&d, direction, dim);
                let target = self.cyclic_target();
                let last = 2 * *cycles as usize;
                let leg = self.progress.leg;
                // Even legs go up to +A, odd legs down to −A, the last leg back to 0 from −A.
                let reached = if leg == last || leg % 2 == 1 {
                    xi <= target
                } else {
                    xi >= target
                };
                if reached {
                    if leg == last {
                        Some(EndReason::StrainTarget)
                    } else {
                        self.progress.leg += 1;
                        self.control_for_stage();
                        None
                    }
                } else {
                    None
                }
            }
            StageKind::YieldLocus(_) => Some(EndReason::Experiment),
        };
        reason.or_else(|| {
            st.end
                .max_steps
                .filter(|&m| self.progress.stage_steps >= m)
                .map(|_| EndReason::StepLimit)
        })
    }

    fn begin_stage(&mut self) {
        self.progress.started = true;
        self.progress.stage_steps = 0;
        self.progress.leg = 0;
        self.progress.start_strain = self.world.strain;
        if let Some(st) = self.stages.get(self.progress.stage) {
            if let StageKind::Compact { friction, .. } = st.kind {
                self.progress.saved_friction = Some(self.world.law.friction());
                self.world.law.set_friction(friction);
            }
        }
        self.control_for_stage();
    }

    /// Runs the program to its end (or until the observer stops it).
    pub fn run(&mut self, pipe: &mut Pipeline, obs: &mut dyn Observer) -> Result<(), RunError> {
        if !self.progress.started {
            self.begin_stage();
        } else {
            self.control_for_stage();
        }
        while !self.finished() {
            let idx = self.progress.stage;
            let ended = if matches!(self.stages[idx].kind, StageKind::YieldLocus(_)) {
                let first = self.first_locus_id(idx);
                let loci = match obs.branches() {
                    Some(sink) => locus::run_stage(self, idx, first, sink)?,
                    None => locus::run_stage(self, idx, first, &locus::NoBranches)?,
                };
                obs.loci(self, idx, &loci).map_err(RunError::Observer)?;
                Some(EndReason::Experiment)
            } else {
                pipe.step(&mut self.world)?;
                self.progress.stage_steps += 1;
                self.check_end()
            };
            if let Some(reason) = ended {
                let idx = self.progress.stage;
                if let Some(mu) = self.progress.saved_friction.take() {
                    self.world.law.set_friction(mu);
                }
                self.progress.ended.push((
                    self.stages[idx].name.clone(),
                    reason,
                    self.progress.stage_steps,
                ));
                self.progress.stage += 1;
                self.begin_stage();
                if let Flow::Stop = obs.stage_end(self, idx).map_err(RunError::Observer)? {
                    return Ok(());
                }
            } else if let Flow::Stop = obs.step(self).map_err(RunError::Observer)? {
                return Ok(());
            }
        }
        Ok(())
    }
}

fn lead_fraction(increments: &[f64; 6], d: &DMat3) -> f64 {
    let (mut best, mut idx) = (0.0f64, None);
    for (i, x) in increments.iter().enumerate() {
        if x.abs() > best {
            best = x.abs();
            idx = Some(i);
        }
    }
    match idx {
        Some(i) => {
            let (a, b) = VOIGT[i];
            get(d, a, b) / increments[i]
        }
        None => 1.0,
    }
}
