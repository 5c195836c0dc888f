//! Loading programs: stages that drive the controller and decide when they end, and [`Run`], the
//! whole resumable simulation (world + stages + progress), which is what a checkpoint holds.

mod check;
pub mod density;
pub mod dynamic;
pub mod locus;
pub mod stages;
pub mod stiffness;

pub use stages::{
    Anisotropic, Compact, Cyclic, CyclicAmplitude, Density, Isotropic, Lateral, Liquefaction,
    Oedometer, Shear, StrainPath, Triaxial,
};
use stages::{Kind, Outcome};

use crate::control::{Component, ControlSpec, ServoMemory};
use crate::math::{ddot, deviator, gamma_invariant, Dim};
use crate::state::World;
use crate::step::{Pipeline, StepError};
use glam::DMat3;
use serde::{Deserialize, Serialize};

/// What a stage does: one of the kinds of [`stages`], each with its control, end rule and
/// progress in one place.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum StageKind {
    /// Compaction of a generated packing.
    Compact(Compact),
    /// Isotropic compression (or unloading) to a stress, and hold.
    Isotropic(Isotropic),
    /// Anisotropic consolidation to principal stresses, no shear.
    Anisotropic(Anisotropic),
    /// One-dimensional (K0) consolidation: the axial stress to a target, no lateral strain.
    Oedometer(Oedometer),
    /// Shear at constant mean stress along a direction.
    Shear(Shear),
    /// Triaxial compression or extension at constant p (3D).
    Triaxial(Triaxial),
    /// A strain-controlled path with optional stress targets.
    Strain(StrainPath),
    /// Cyclic shear at constant p.
    Cyclic(Cyclic),
    /// Yield-locus probing (Phillips): probes, with optional prestraining, run on copies of the
    /// state at the stage start, which the stage leaves unchanged (see [`locus`]).
    YieldLocus(locus::LocusSpec),
    /// Modulus reduction and damping: strain-controlled cycles at a list of amplitudes, each on a
    /// copy of the state at the stage start, which the stage leaves unchanged (see [`dynamic`]).
    DynamicProperties(dynamic::DynamicSpec),
    /// Small-strain stiffness by ± strain probes on copies of the state (see [`stiffness`]).
    Stiffness(stiffness::StiffnessSpec),
}

impl StageKind {
    /// The type's name as scenario files and summary.json write it (`compaction` for the
    /// preparation of a generated packing).
    pub fn name(&self) -> &'static str {
        match self {
            StageKind::Compact(_) => "compaction",
            StageKind::Isotropic(_) => "isotropic",
            StageKind::Anisotropic(_) => "anisotropic",
            StageKind::Oedometer(_) => "oedometer",
            StageKind::Shear(_) => "shear",
            StageKind::Triaxial(_) => "triaxial",
            StageKind::Strain(_) => "strain",
            StageKind::Cyclic(_) => "cyclic",
            StageKind::YieldLocus(_) => "yield-locus",
            StageKind::DynamicProperties(_) => "dynamic-properties",
            StageKind::Stiffness(_) => "stiffness",
        }
    }

    /// Whether the stage is an experiment on copies of the state, which takes no steps of the
    /// run and leaves its state unchanged.
    pub fn is_experiment(&self) -> bool {
        self.stepped().is_none()
    }

    /// Whether the stage consolidates to stress targets with no shear (its end states a K0).
    pub fn is_consolidation(&self) -> bool {
        matches!(
            self,
            StageKind::Isotropic(_) | StageKind::Anisotropic(_) | StageKind::Oedometer(_)
        )
    }

    /// Sets the strain rate `r` (1/s) of a strain-driven stage and returns the cap on its servo
    /// rates (1/s): 10 r where a strain is driven at r (the servo must outrun it), r itself for
    /// a consolidation stage, a compaction or stiffness probes, where r is only the cap.
    pub fn set_rate(&mut self, r: f64) -> f64 {
        match self {
            StageKind::Shear(k) => k.rate = r,
            StageKind::Triaxial(k) => k.rate = r,
            StageKind::Strain(k) => k.rate = r,
            StageKind::Cyclic(k) => k.rate = r,
            StageKind::YieldLocus(k) => k.rate = r,
            StageKind::DynamicProperties(k) => k.rate = r,
            StageKind::Compact(_)
            | StageKind::Isotropic(_)
            | StageKind::Anisotropic(_)
            | StageKind::Oedometer(_)
            | StageKind::Stiffness(_) => return r,
        }
        10.0 * r
    }

    /// The stage's behaviour; `None` for an experiment on copies of the state, which is not
    /// stepped (yield-locus probing).
    fn stepped(&self) -> Option<&dyn Kind> {
        match self {
            StageKind::Compact(k) => Some(k),
            StageKind::Isotropic(k) => Some(k),
            StageKind::Anisotropic(k) => Some(k),
            StageKind::Oedometer(k) => Some(k),
            StageKind::Shear(k) => Some(k),
            StageKind::Triaxial(k) => Some(k),
            StageKind::Strain(k) => Some(k),
            StageKind::Cyclic(k) => Some(k),
            StageKind::YieldLocus(_)
            | StageKind::DynamicProperties(_)
            | StageKind::Stiffness(_) => None,
        }
    }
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
    /// Servo integral gain (see [`ControlSpec::integral_gain`]).
    pub integral_gain: f64,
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
    /// The caller ended it ([`Run::end_stage`]: a script's loading decision).
    Requested,
    /// Its pore pressure ratio ru = 1 − p / p0 reached the `until` value (undrained cycles).
    PorePressureRatio,
    /// Its double-amplitude strain reached the `until` value (cyclic stages).
    DoubleAmplitudeStrain,
}

/// How a finished stage ended, and what it measured on the way.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Ended {
    /// The stage's name.
    pub name: String,
    /// Why it ended.
    pub reason: EndReason,
    /// Its steps.
    pub steps: u64,
    /// The stress at its end (Pa).
    pub stress: DMat3,
    /// Cycles to the liquefaction criteria (cyclic stages).
    pub liquefaction: Option<Liquefaction>,
    /// Cycles done at its end (cyclic stages).
    pub cycles: Option<f64>,
    /// The void ratio at its end.
    pub void_ratio: f64,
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
    /// Mean stress p at the start of the current stage (Pa): the reference of the pore pressure
    /// ratio ru = 1 − p / p0 of undrained stages.
    pub start_p: f64,
    /// Stress at the start of the current stage (Pa): what a conventional triaxial stage holds
    /// its lateral stresses at.
    pub start_stress: DMat3,
    /// The start strain and p of the stage that ended last (the rows that close it are measured
    /// from them).
    pub ended_start: Option<(DMat3, f64)>,
    /// Current leg of a cyclic stage.
    pub leg: usize,
    /// Strain along a cyclic stage's direction at its last reversal (0 before the first): the
    /// double-amplitude strain is measured from it.
    pub reversal_strain: f64,
    /// The law's own friction, saved while a compaction stage changes it.
    pub saved_friction: Option<f64>,
    /// How each finished stage ended.
    pub ended: Vec<Ended>,
    /// Cycles to the liquefaction criteria met so far in the current stage (cyclic stages).
    pub liquefaction: Liquefaction,
    /// Cycles done in the current (cyclic) stage at the step before and at this step: the
    /// outputs write a row whenever a fraction of a cycle has been crossed.
    pub cycles: (f64, f64),
    /// The current stage has been set up (its start strain and friction recorded).
    pub started: bool,
}

impl Default for Progress {
    fn default() -> Progress {
        Progress {
            stage: 0,
            stage_steps: 0,
            start_strain: DMat3::ZERO,
            start_p: 0.0,
            start_stress: DMat3::ZERO,
            ended_start: None,
            leg: 0,
            reversal_strain: 0.0,
            saved_friction: None,
            ended: Vec::new(),
            liquefaction: Liquefaction::default(),
            cycles: (0.0, 0.0),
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

/// A check that experiment stages poll at every step of the copies they run (a signal's flag):
/// `true` asks the stage to stop; it is then redone from its start when the run goes on.
#[derive(Clone, Copy, Default)]
pub struct Stop(pub Option<fn() -> bool>);

impl Stop {
    /// Never asks to stop.
    pub const NEVER: Stop = Stop(None);

    /// Whether a stop is asked for now.
    pub fn now(&self) -> bool {
        self.0.is_some_and(|f| f())
    }
}

/// Runs `copy` (a leg of an experiment on a copy of the state) to its end through `obs`, polling
/// `stop` after each step: [`RunError::Stopped`] when it asked to stop.
pub fn run_copy(
    copy: &mut Run,
    pipe: &mut Pipeline,
    obs: &mut dyn Observer,
    stop: Stop,
) -> Result<(), RunError> {
    struct Polled<'a> {
        inner: &'a mut dyn Observer,
        stop: Stop,
        stopped: bool,
    }
    impl Observer for Polled<'_> {
        fn step(&mut self, run: &Run) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
            // A copy of a part stops on every rank when asked on any.
            let asked = self.stop.now();
            if run.world.ranks.any(asked) {
                self.stopped = true;
                return Ok(Flow::Stop);
            }
            self.inner.step(run)
        }
        fn stage_end(
            &mut self,
            run: &Run,
            index: usize,
        ) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
            self.inner.stage_end(run, index)
        }
    }
    let mut polled = Polled {
        inner: obs,
        stop,
        stopped: false,
    };
    copy.run(pipe, &mut polled)?;
    if polled.stopped {
        return Err(RunError::Stopped);
    }
    Ok(())
}

/// Receives the run after each step and at each stage end (outputs, progress bars, checkpoints).
pub trait Observer {
    /// Called after every step.
    fn step(&mut self, run: &Run) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>>;
    /// Called when stage `index` has ended (the run's progress already points past it); the
    /// default goes on.
    fn stage_end(
        &mut self,
        _run: &Run,
        _index: usize,
    ) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        Ok(Flow::Continue)
    }
    /// What experiment stages (yield loci, dynamic properties, stiffness), which do not step the
    /// run itself, poll at each step of their copies; the default never stops.
    fn stop(&self) -> Stop {
        Stop::NEVER
    }
    /// Where the branches of a yield-locus stage report (None: they are not recorded).
    fn branches(&self) -> Option<&dyn locus::LocusObserver> {
        None
    }
    /// Called with the result of an experiment stage `index` (dynamic properties, stiffness),
    /// before its `stage_end`.
    fn experiment(
        &mut self,
        _run: &Run,
        _index: usize,
        _result: &Experiment,
    ) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
        Ok(())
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

/// The result of an experiment stage on copies of the state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Experiment {
    /// Modulus reduction and damping.
    Dynamic(dynamic::DynamicResult),
    /// Small-strain stiffness.
    Stiffness(stiffness::Stiffness),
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
    /// An experiment stage was asked to stop ([`Observer::stop`]); [`Run::run`] returns with the
    /// stage still current, to be redone from its start.
    #[error("the experiment stage was asked to stop")]
    Stopped,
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

/// Shear stress along a direction (Pa): τ = dev(σ):D / (2 D:D), the conjugate of
/// [`strain_along`] such that τ / (strain along D) is the shear modulus G of an isotropic elastic
/// medium for any direction and any scale of D. With D of unit largest shear strain
/// ([`crate::math::normalize_max_shear`], as cyclic stages use) it is the largest shear stress:
/// σ12 for simple shear, (σ11 − σ22)/2 for 2D compression, q/2 for 3D triaxial compression.
pub fn shear_stress_along(stress: &DMat3, dir: &DMat3, dim: Dim) -> f64 {
    0.5 * ddot(&deviator(stress, dim), dir) / ddot(dir, dir)
}

impl Run {
    /// The number users see for stage `index` (from 0), in messages, files, legends and
    /// `history.csv`: its place in the scenario file, from 1; the preparation of a generated
    /// packing (a leading compaction) is stage 0.
    pub fn number(&self, index: usize) -> usize {
        match self.stages.first().map(|s| &s.kind) {
            Some(StageKind::Compact(_)) => index,
            _ => index + 1,
        }
    }

    /// The strain along stage `index`'s own direction since its start (shear, cyclic,
    /// triaxial: ε11, strain paths: the leading component), when it is the current stage or the
    /// one that ended last; the shear invariant of the stage's strain (γ in 2D, γoct in 3D) for
    /// stages without a direction.
    pub fn stage_along(&self, index: usize) -> f64 {
        let (e0, _) = self.stage_start(index + 1);
        let d = self.world.strain - e0;
        let dim = self.world.dim();
        self.stages
            .get(index)
            .and_then(|s| s.kind.stepped())
            .and_then(|k| k.along(dim, &d))
            .unwrap_or_else(|| gamma_invariant(&d, dim))
    }

    /// Cycles done in stage `index` (a cyclic stage, current or the one that ended last; 0
    /// otherwise).
    pub fn stage_cycles(&self, index: usize) -> f64 {
        if index == self.progress.stage {
            self.stages
                .get(index)
                .and_then(|s| s.kind.stepped())
                .and_then(|k| k.cycles(&self.world, &self.progress, &self.stage_strain()))
                .unwrap_or(0.0)
        } else if index + 1 == self.progress.stage {
            self.progress
                .ended
                .get(index)
                .and_then(|e| e.cycles)
                .unwrap_or(0.0)
        } else {
            0.0
        }
    }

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
        let f = st
            .kind
            .stepped()?
            .fraction(&self.world, &self.progress, &self.stage_strain())?;
        Some(f.clamp(0.0, 1.0))
    }

    /// Sets the world's control for the current stage (at a stage start, after a resume, at a new
    /// leg of a cyclic stage).
    fn control_for_stage(&mut self) {
        let Some(st) = self.stages.get(self.progress.stage) else {
            self.world.control = ControlSpec::fixed();
            return;
        };
        let mut c = ControlSpec {
            components: [Component::Rate(0.0); 6],
            mean_stress: None,
            volumetric_servo: false,
            max_rate: st.max_rate,
            gain: st.gain,
            integral_gain: st.integral_gain,
            simple_shear: false,
        };
        if let Some(k) = st.kind.stepped() {
            let d = self.world.strain - self.progress.start_strain;
            k.control(self.world.dim(), &d, &self.progress, &mut c);
        }
        self.world.control = c;
    }

    /// Checks whether the current stage has ended after a step (its own rule, then the step
    /// limit); returns the reason when it has.
    fn check_end(&mut self) -> Option<EndReason> {
        let st = &self.stages[self.progress.stage];
        let d = self.world.strain - self.progress.start_strain;
        let outcome = match st.kind.stepped() {
            Some(k) => k.end(&mut self.world, &mut self.progress, &st.end, &d),
            None => Outcome::Ended(EndReason::Experiment),
        };
        let max_steps = st.end.max_steps;
        let reason = match outcome {
            Outcome::Ended(r) => Some(r),
            Outcome::Continue => None,
            Outcome::Recontrol => {
                self.control_for_stage();
                None
            }
        };
        reason.or_else(|| {
            max_steps
                .filter(|&m| self.progress.stage_steps >= m)
                .map(|_| EndReason::StepLimit)
        })
    }

    /// Ends the current stage for `reason` and begins the next.
    fn close_stage(&mut self, reason: EndReason) {
        let idx = self.progress.stage;
        if let Some(mu) = self.progress.saved_friction.take() {
            self.world.law.set_friction(mu);
        }
        let cyclic = matches!(self.stages[idx].kind, StageKind::Cyclic(_));
        let cycles = self.stages[idx]
            .kind
            .stepped()
            .and_then(|k| k.cycles(&self.world, &self.progress, &self.stage_strain()));
        self.progress.ended.push(Ended {
            name: self.stages[idx].name.clone(),
            reason,
            steps: self.progress.stage_steps,
            stress: self.world.measures.stress,
            liquefaction: cyclic.then_some(self.progress.liquefaction),
            cycles,
            void_ratio: self.world.void_ratio(),
        });
        self.progress.ended_start = Some((self.progress.start_strain, self.progress.start_p));
        self.progress.stage += 1;
        self.begin_stage();
    }

    /// The start strain and start p of stage `stage` (from 1) when it is the current stage or the
    /// one that ended last (zero strain and p otherwise).
    pub fn stage_start(&self, stage: usize) -> (DMat3, f64) {
        let current = self.progress.stage + 1;
        if stage == current {
            (self.progress.start_strain, self.progress.start_p)
        } else if stage + 1 == current {
            self.progress.ended_start.unwrap_or((DMat3::ZERO, 0.0))
        } else {
            (DMat3::ZERO, 0.0)
        }
    }

    /// Ends the current stage now, as if its end rule had been met (reason
    /// [`EndReason::Requested`]), and begins the next; false when the programme has ended.
    pub fn end_stage(&mut self) -> bool {
        if self.finished() {
            return false;
        }
        if !self.progress.started {
            self.begin_stage();
        }
        self.close_stage(EndReason::Requested);
        true
    }

    fn begin_stage(&mut self) {
        self.progress.started = true;
        self.progress.stage_steps = 0;
        self.progress.leg = 0;
        self.progress.reversal_strain = 0.0;
        self.progress.liquefaction = Liquefaction::default();
        self.progress.cycles = (0.0, 0.0);
        self.progress.start_strain = self.world.strain;
        self.progress.start_p =
            crate::math::mean_normal(&self.world.measures.stress, self.world.dim());
        self.progress.start_stress = self.world.measures.stress;
        self.world.servo = ServoMemory::default();
        if let Some(st) = self.stages.get(self.progress.stage) {
            if let StageKind::Compact(c) = &st.kind {
                self.progress.saved_friction = Some(self.world.law.friction());
                self.world.law.set_friction(c.friction);
            }
        }
        self.control_for_stage();
    }

    /// Runs experiment stage `idx` (dynamic properties, stiffness, yield loci) on copies of this
    /// run's state (of this rank's part, every rank alike), and gives its result to the
    /// observer.
    fn experiment_stage(&self, idx: usize, obs: &mut dyn Observer) -> Result<(), RunError> {
        let stop = obs.stop();
        match &self.stages[idx].kind {
            StageKind::DynamicProperties(_) => {
                let e = Experiment::Dynamic(dynamic::run_stage(self, idx, stop)?);
                obs.experiment(self, idx, &e).map_err(RunError::Observer)
            }
            StageKind::Stiffness(spec) => {
                let e = Experiment::Stiffness(stiffness::measure(&self.world, spec, stop)?);
                obs.experiment(self, idx, &e).map_err(RunError::Observer)
            }
            _ => {
                let first = self.first_locus_id(idx);
                let sink = obs.branches().unwrap_or(&locus::NoBranches);
                let loci = locus::run_stage_on(self, idx, first, sink, stop)?;
                obs.loci(self, idx, &loci).map_err(RunError::Observer)
            }
        }
    }

    /// Whether work on copies that gave `r` was asked to stop, on this rank or any other.
    fn stopped_anywhere<T>(&self, r: &Result<T, RunError>) -> bool {
        let stopped = matches!(r, Err(RunError::Stopped));
        self.world.ranks.any(stopped)
    }

    /// Runs the program to its end (or until the observer stops it: after a step, or inside an
    /// experiment stage, which then stays the current stage and is redone from its start).
    pub fn run(&mut self, pipe: &mut Pipeline, obs: &mut dyn Observer) -> Result<(), RunError> {
        if !self.progress.started && density::needs_limits(self, self.progress.stage) {
            // A compaction to a relative density first finds the limits, on copies of the state
            // (of every rank's part, collectively); asked to stop, nothing has changed.
            let r = density::find_limits(self, self.progress.stage, obs.stop());
            if self.stopped_anywhere(&r) {
                return Ok(());
            }
            self.world.params.void_ratio_limits = Some(r?);
        }
        if !self.progress.started {
            self.begin_stage();
        } else {
            self.control_for_stage();
        }
        while !self.finished() {
            let idx = self.progress.stage;
            let experimental = matches!(
                self.stages[idx].kind,
                StageKind::DynamicProperties(_)
                    | StageKind::Stiffness(_)
                    | StageKind::YieldLocus(_)
            );
            // An experiment runs on copies of the state: of the parts, on every rank alike.
            let ended = if experimental {
                let r = self.experiment_stage(idx, obs);
                // Asked to stop (on any rank): the stage stays current, to be redone.
                if self.stopped_anywhere(&r) {
                    return Ok(());
                }
                // Every rank goes on or stops alike (only rank 0 writes, and may fail to).
                if self.world.ranks.any(r.is_err()) && r.is_ok() {
                    return Err(RunError::Observer(
                        "another rank failed in the experiment stage".into(),
                    ));
                }
                r?;
                Some(EndReason::Experiment)
            } else {
                pipe.step(&mut self.world)?;
                self.progress.stage_steps += 1;
                self.check_end()
            };
            if let Some(reason) = ended {
                self.close_stage(reason);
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
