//! Modulus reduction and damping (docs/physics.md, "Cyclic element tests"): strain-controlled
//! cycles at each of a list of amplitudes, each from its own copy of the state at the stage
//! start, which the stage leaves unchanged.
//!
//! Every amplitude runs the same cycle period, that of a ±1 % cycle at the stage's rate (the
//! rate scaled by amplitude / 1 %), as a laboratory runs a resonant-column or cyclic simple-shear
//! test at one frequency; the list of amplitudes does not change any one of them. The measured cycle is the last closed loop, from the reversal at −γa that ends
//! cycle n − 1 through +γa back to −γa; its half ranges give τa and γa, the secant modulus
//! G = τa / γa and the damping ratio D = ΔW / (4π W), ΔW = |∮ τ dγ| the loop area, W = ½ τa γa.
//! τ is the shear stress along the direction, [`shear_stress_along`]. The energy account over the
//! same loop splits D in proportion to the contact law's frictional dissipation and the numerical
//! (local and viscous) damping. After the cycles the copy returns to zero strain, where its
//! residual volumetric strain (drained) and pore pressure ratio (undrained) are read.
//! Amplitudes run in parallel; each is a deterministic run of its own, so the results do not
//! depend on the number of threads.

use super::{
    shear_stress_along, strain_along, Cyclic, CyclicAmplitude, EndRule, Flow, Observer, Progress,
    Run, RunError, Stage, StageKind, Stop,
};
use crate::math::mean_normal;
use crate::step::Pipeline;
use glam::DMat3;
use serde::{Deserialize, Serialize};

/// A modulus-reduction and damping stage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DynamicSpec {
    /// Strain amplitudes along the direction, increasing.
    pub amplitudes: Vec<f64>,
    /// Cycles at each amplitude (≥ 2: the measured loop is the last closed one).
    pub cycles: u32,
    /// Constant volume instead of constant p.
    pub undrained: bool,
    /// Deviatoric direction of unit shear invariant.
    pub direction: DMat3,
    /// Simple shear kinematics for shear components.
    pub simple: bool,
    /// Mean stress held when drained (Pa).
    pub mean_stress: f64,
    /// Strain rate of a cycle of ±[`REFERENCE_AMPLITUDE`] (1/s): every amplitude runs at that
    /// cycle's period, T = 4 × 1 % / rate.
    pub rate: f64,
    /// Local damping coefficient of the copies (None: the run's).
    pub local_damping: Option<f64>,
}

/// What one amplitude gave.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DynamicPoint {
    /// The prescribed amplitude (strain).
    pub amplitude: f64,
    /// Half the strain range of the measured loop.
    pub gamma_a: f64,
    /// Half the shear stress range of the measured loop (Pa).
    pub tau_a: f64,
    /// Secant modulus τa / γa (Pa).
    pub secant_modulus: f64,
    /// G over Gmax, the secant modulus of the smallest amplitude.
    pub g_over_gmax: f64,
    /// D = ΔW / (4π W).
    pub damping_ratio: f64,
    /// The share of D dissipated by the contact law's friction (microslip and sliding).
    pub damping_ratio_friction: f64,
    /// The share of D dissipated by the numerical (local and viscous) damping.
    pub damping_ratio_numerical: f64,
    /// Volumetric strain after the cycles, back at zero strain (compression positive).
    pub volumetric_strain: f64,
    /// Pore pressure ratio 1 − p / p0 after the cycles.
    pub pore_pressure_ratio: f64,
    /// Cycles run.
    pub cycles: u32,
    /// The measured loop: (strain along the direction, τ (Pa)) at every step, from −γa round.
    pub loop_points: Vec<(f64, f64)>,
}

/// The whole stage's result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DynamicResult {
    /// One point per amplitude, in the order of the amplitudes.
    pub points: Vec<DynamicPoint>,
    /// Mean stress at the stage start (Pa).
    pub p0: f64,
    /// Gmax (Pa): the secant modulus at the smallest amplitude.
    pub gmax: f64,
    /// Linear threshold: the strain where G/Gmax falls below [`LINEAR_LIMIT`], interpolated in
    /// log γ between the two amplitudes that bracket it (None when it is not reached).
    pub linear_threshold: Option<f64>,
    /// Volumetric threshold: the smallest amplitude whose residual |εv| (drained) or ru
    /// (undrained) exceeds its tolerance (None when none does).
    pub volumetric_threshold: Option<f64>,
    /// The tolerance of the volumetric threshold (a strain when drained, a ratio when undrained).
    pub volumetric_tolerance: f64,
}

/// The amplitude whose cycle at the stage's rate sets the period of every amplitude: 1 %.
pub const REFERENCE_AMPLITUDE: f64 = 0.01;

/// G/Gmax below which the response is no longer linear.
pub const LINEAR_LIMIT: f64 = 0.99;
/// Residual |εv| above which drained cycles have changed the packing (1e-5: two orders above the
/// volumetric strain that cycles at γ = 1e-6 leave, see docs/validation.md).
pub const VOLUMETRIC_TOLERANCE_DRAINED: f64 = 1e-5;
/// Residual ru above which undrained cycles have built up pore pressure.
pub const VOLUMETRIC_TOLERANCE_UNDRAINED: f64 = 0.005;

/// One step's sample of a cyclic copy.
#[derive(Clone, Copy)]
struct Sample {
    leg: usize,
    xi: f64,
    tau: f64,
    friction: f64,
    numerical: f64,
}

struct Recorder {
    direction: DMat3,
    samples: Vec<Sample>,
    first_leg: usize,
}

impl Recorder {
    fn sample(&mut self, run: &Run) {
        let w = &run.world;
        if run.progress.leg < self.first_leg {
            return;
        }
        self.samples.push(Sample {
            leg: run.progress.leg,
            xi: strain_along(&run.stage_strain(), &self.direction, w.dim()),
            tau: shear_stress_along(&w.measures.stress, &self.direction, w.dim()),
            friction: w.energy.friction + w.energy.rolling,
            numerical: w.energy.local_damping + w.energy.viscous,
        });
    }
}

impl Observer for Recorder {
    fn step(&mut self, run: &Run) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        self.sample(run);
        Ok(Flow::Continue)
    }
}

/// Runs the dynamic-properties stage `index` of `run` (which is not changed);
/// [`RunError::Stopped`] when `stop` asks for it during the cycles.
pub fn run_stage(run: &Run, index: usize, stop: Stop) -> Result<DynamicResult, RunError> {
    let stage = &run.stages[index];
    let StageKind::DynamicProperties(spec) = &stage.kind else {
        return Err(RunError::Observer("not a dynamic-properties stage".into()));
    };
    let dim = run.world.dim();
    let p0 = mean_normal(&run.world.measures.stress, dim);
    let mut points = run.world.ranks.each(&spec.amplitudes, |&a| {
        one_amplitude(
            run,
            stage,
            spec,
            a,
            a / REFERENCE_AMPLITUDE * spec.rate,
            p0,
            stop,
        )
    })?;
    let gmax = points
        .iter()
        .zip(&spec.amplitudes)
        .min_by(|x, y| x.1.total_cmp(y.1))
        .map_or(0.0, |(p, _)| p.secant_modulus);
    for p in &mut points {
        p.g_over_gmax = if gmax > 0.0 {
            p.secant_modulus / gmax
        } else {
            0.0
        };
    }
    let linear_threshold = points.windows(2).find_map(|w| {
        let (a, b) = (&w[0], &w[1]);
        (a.g_over_gmax >= LINEAR_LIMIT && b.g_over_gmax < LINEAR_LIMIT).then(|| {
            let f = (a.g_over_gmax - LINEAR_LIMIT) / (a.g_over_gmax - b.g_over_gmax);
            (a.amplitude.ln() + f * (b.amplitude.ln() - a.amplitude.ln())).exp()
        })
    });
    let volumetric_tolerance = if spec.undrained {
        VOLUMETRIC_TOLERANCE_UNDRAINED
    } else {
        VOLUMETRIC_TOLERANCE_DRAINED
    };
    let volumetric_threshold = points
        .iter()
        .find(|p| {
            let x = if spec.undrained {
                p.pore_pressure_ratio
            } else {
                p.volumetric_strain.abs()
            };
            x > volumetric_tolerance
        })
        .map(|p| p.amplitude);
    Ok(DynamicResult {
        points,
        p0,
        gmax,
        linear_threshold,
        volumetric_threshold,
        volumetric_tolerance,
    })
}

/// The cycles at amplitude `a` and rate `rate` on a copy of the state.
fn one_amplitude(
    run: &Run,
    stage: &Stage,
    spec: &DynamicSpec,
    a: f64,
    rate: f64,
    p0: f64,
    stop: Stop,
) -> Result<DynamicPoint, RunError> {
    let dim = run.world.dim();
    let n = spec.cycles.max(2);
    let mut world = run.world.clone();
    if let Some(a) = spec.local_damping {
        world.params.dynamics.local_damping = a;
    }
    let mut copy = Run {
        world,
        stages: vec![Stage {
            name: format!("{}-{a:e}", stage.name),
            kind: StageKind::Cyclic(Cyclic {
                direction: spec.direction,
                mean_stress: spec.mean_stress,
                undrained: spec.undrained,
                until_ru: None,
                until_double_amplitude: None,
                amplitude: CyclicAmplitude::Strain(a),
                cycles: n,
                rate,
                simple: spec.simple,
            }),
            end: EndRule {
                max_steps: None,
                ..stage.end.clone()
            },
            max_rate: 10.0 * rate,
            gain: stage.gain,
            integral_gain: stage.integral_gain,
        }],
        progress: Progress::default(),
    };
    let e0 = run.world.strain;
    // The loop: from the step that reached −γa ending leg 2n − 3 (the first sample under leg
    // 2n − 2) to the step that reached it again (the first under leg 2n).
    let mut rec = Recorder {
        direction: spec.direction,
        samples: Vec::new(),
        first_leg: 2 * n as usize - 2,
    };
    super::run_copy(&mut copy, &mut Pipeline::new(), &mut rec, stop)?;
    let last = 2 * n as usize;
    // Up to and with the first sample of the last leg (all of them if it never came).
    let end = rec
        .samples
        .iter()
        .position(|s| s.leg == last)
        .map_or(rec.samples.len(), |k| k + 1);
    let lp = &rec.samples[..end];
    let (mut xlo, mut xhi, mut tlo, mut thi) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    let mut area = 0.0;
    for (i, s) in lp.iter().enumerate() {
        xlo = xlo.min(s.xi);
        xhi = xhi.max(s.xi);
        tlo = tlo.min(s.tau);
        thi = thi.max(s.tau);
        if i > 0 {
            area += 0.5 * (s.tau + lp[i - 1].tau) * (s.xi - lp[i - 1].xi);
        }
    }
    let gamma_a = 0.5 * (xhi - xlo);
    let tau_a = 0.5 * (thi - tlo);
    let g = if gamma_a > 0.0 { tau_a / gamma_a } else { 0.0 };
    let w = 0.5 * tau_a * gamma_a;
    let d = if w > 0.0 {
        area.abs() / (4.0 * std::f64::consts::PI * w)
    } else {
        0.0
    };
    let (first, final_) = (lp.first(), lp.last());
    let (df, dn) = match (first, final_) {
        (Some(f), Some(l)) => (l.friction - f.friction, l.numerical - f.numerical),
        _ => (0.0, 0.0),
    };
    let share = if df + dn > 0.0 { df / (df + dn) } else { 0.0 };
    let ev = mean_normal(&(copy.world.strain - e0), dim) * dim.n() as f64;
    let p_end = mean_normal(&copy.world.measures.stress, dim);
    // Drained, ru measures how well the servo held its target; undrained, the build-up.
    let p0 = if spec.undrained { p0 } else { spec.mean_stress };
    Ok(DynamicPoint {
        amplitude: a,
        gamma_a,
        tau_a,
        secant_modulus: g,
        g_over_gmax: 0.0,
        damping_ratio: d,
        damping_ratio_friction: d * share,
        damping_ratio_numerical: d * (1.0 - share),
        volumetric_strain: ev,
        pore_pressure_ratio: if p0 > 0.0 { 1.0 - p_end / p0 } else { 0.0 },
        cycles: n,
        loop_points: lp.iter().map(|s| (s.xi, s.tau)).collect(),
    })
}
