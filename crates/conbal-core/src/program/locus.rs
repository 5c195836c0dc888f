//! Yield-locus probing by Phillips' method (report §3.2, Fig. 8; docs/physics.md "Loading programmes").
//!
//! A probe is a strain-controlled leg at constant mean stress along a deviatoric direction of a
//! *probing plane* spanned by two orthogonal deviatoric directions D1, D2 (2D default: compression
//! ε11 − ε22 and shear γ12; 3D default: triaxial compression and shear γ12). Probe k of K goes
//! along D(θk) = cos θk D1 + sin θk D2, θk = 2πk/K, and its *yield point* is the stress reached
//! when the deviatoric strain along D(θk) has grown by Δγ (default 0.024 %), interpolated linearly
//! between the two steps that bracket Δγ.
//!
//! Plot coordinates: a stress (or strain increment) M is shown as yi = dev(M):Di / (Di:Di), with
//! Di normalized to unit shear invariant (γ in 2D, γoct in 3D). In 2D this gives exactly
//! docs/physics.md's axes (σ11 − σ22, 2σ12) and strain axes (ε11 − ε22, γ12); in 3D the triaxial axis
//! is 2τoct = (2√2/3) q. For an isotropic elastic medium the locus is then a circle of radius
//! 2G Δγ about the probes' start.
//!
//! Protocol of a subsequent locus: prestrain monotonically along a direction to a level γ (point
//! 1), unload by 2Δγ (point 2), reload by Δγ (point O'), probe from O'. Each probe, and each
//! unload–reload, is an independent continuation of a copy of the state where it starts; probes run
//! in parallel and give the same result in any order and with any number of threads (each is a
//! deterministic run of its own). The main run is not changed by a yield-locus stage: several
//! prestrain directions can start from the same isotropic state, as in the report, where every
//! prestrain level was a separate specimen prestrained monotonically from the isotropic state (the
//! prestrain path here is one monotonic path passing through every level, which is the same thing).

use crate::math::{ddot, deviator, Dim};
use crate::program::{
    normalize_direction, strain_along, EndRule, Flow, Observer, Progress, Run, RunError, Shear,
    Stage, StageKind, Stop,
};
use crate::state::World;
use crate::step::Pipeline;
use glam::DMat3;
use serde::{Deserialize, Serialize};

/// Error type of observers.
pub type BoxError = Box<dyn std::error::Error + Send + Sync>;

/// Monotonic prestraining before the probes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Prestrain {
    /// Deviatoric direction (normalized to unit shear invariant).
    pub direction: DMat3,
    /// Levels of strain along the direction, measured from the stage start, increasing; one locus
    /// at each.
    pub levels: Vec<f64>,
}

/// A yield-locus stage.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LocusSpec {
    /// Number of probes K.
    pub probes: usize,
    /// Yield criterion Δγ: strain increment along each probe's direction.
    pub increment: f64,
    /// The probing plane: two orthogonal directions of unit shear invariant.
    pub plane: [DMat3; 2],
    /// Mean stress held (Pa).
    pub mean_stress: f64,
    /// Rate of the shear invariant on every leg (1/s).
    pub rate: f64,
    /// Prestraining; without it the probes start from the state at the stage start.
    pub prestrain: Option<Prestrain>,
}

impl LocusSpec {
    /// Loci this stage produces.
    pub fn loci(&self) -> usize {
        self.prestrain.as_ref().map_or(1, |p| p.levels.len())
    }

    /// Direction of probe `k`.
    pub fn probe_direction(&self, k: usize) -> DMat3 {
        let th = self.angle(k);
        self.plane[0] * th.cos() + self.plane[1] * th.sin()
    }

    /// Angle θk of probe `k` (rad).
    pub fn angle(&self, k: usize) -> f64 {
        2.0 * std::f64::consts::PI * k as f64 / self.probes as f64
    }

    /// Plot coordinates of a stress or strain tensor `m` (see the module docs).
    pub fn coords(&self, m: &DMat3, dim: Dim) -> [f64; 2] {
        plane_coords(&self.plane, m, dim)
    }
}

/// Coordinates of `m` in a probing plane: dev(m):Di / (Di:Di) (see the module docs).
pub fn plane_coords(plane: &[DMat3; 2], m: &DMat3, dim: Dim) -> [f64; 2] {
    let d = deviator(m, dim);
    [
        ddot(&d, &plane[0]) / ddot(&plane[0], &plane[0]),
        ddot(&d, &plane[1]) / ddot(&plane[1], &plane[1]),
    ]
}

/// Orthonormalizes two directions for a probing plane (Gram–Schmidt under A:B, each of unit shear
/// invariant); `None` when they are parallel or not deviatoric.
pub fn plane(d1: &DMat3, d2: &DMat3, dim: Dim) -> Option<[DMat3; 2]> {
    let a = normalize_direction(d1, dim)?;
    let b = normalize_direction(d2, dim)?;
    let c = b - a * (ddot(&b, &a) / ddot(&a, &a));
    if ddot(&c, &c) <= 1e-12 * ddot(&b, &b) {
        return None;
    }
    Some([a, normalize_direction(&c, dim)?])
}

/// One probe's result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct YieldPoint {
    /// Probe index k.
    pub probe: usize,
    /// Its direction θk in the plane (rad).
    pub angle: f64,
    /// Strain increment from the probe's start, plot coordinates.
    pub strain: [f64; 2],
    /// Stress at the yield point, plot coordinates (Pa).
    pub stress: [f64; 2],
    /// Mean stress there (Pa).
    pub p: f64,
}

/// One yield locus.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Locus {
    /// Number of the locus in the run, from 1.
    pub id: usize,
    /// Prestrain level (None for a locus from the stage's start state).
    pub level: Option<f64>,
    /// Unit vector of the prestrain direction in plot coordinates (None without prestrain).
    pub direction: Option<[f64; 2]>,
    /// Stress where the probes start (O or O'), plot coordinates (Pa).
    pub origin: [f64; 2],
    /// Stress at point 1 (end of prestrain) and point 2 (after unloading), plot coordinates (Pa).
    pub reference: Option<([f64; 2], [f64; 2])>,
    /// Yield points, in probe order.
    pub points: Vec<YieldPoint>,
}

impl Locus {
    /// Caliper width of the polygon of yield points along the unit vector `e` (Pa).
    pub fn width(&self, e: [f64; 2]) -> f64 {
        let proj = self
            .points
            .iter()
            .map(|y| y.stress[0] * e[0] + y.stress[1] * e[1]);
        let (lo, hi) = proj.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
            (lo.min(x), hi.max(x))
        });
        if hi >= lo {
            hi - lo
        } else {
            0.0
        }
    }

    /// Widths along and across the prestrain direction (along the plane's first axis and its
    /// second when there is no prestrain) (Pa).
    pub fn widths(&self) -> (f64, f64) {
        let e = self.direction.unwrap_or([1.0, 0.0]);
        (self.width(e), self.width([-e[1], e[0]]))
    }
}

/// Receives the side branches of a yield-locus stage. Methods are called from several threads.
pub trait LocusObserver: Sync {
    /// An observer of the steps of one branch of locus `locus`: `"prestrain"`, `"unload"`,
    /// `"reload"` or `"probe-K"` (K from 1).
    fn branch(&self, locus: usize, name: &str) -> Box<dyn Observer + Send>;
    /// A state on the way: `"1"`, `"2"`, `"O"` (where the probes start) or `"probe-K"` (at its
    /// yield point).
    fn point(&self, locus: usize, label: &str, run: &Run) -> Result<(), BoxError>;
}

/// Records nothing.
pub struct NoBranches;

impl Observer for NoBranches {
    fn step(&mut self, _: &Run) -> Result<Flow, BoxError> {
        Ok(Flow::Continue)
    }
    fn stage_end(&mut self, _: &Run, _: usize) -> Result<Flow, BoxError> {
        Ok(Flow::Continue)
    }
}

impl LocusObserver for NoBranches {
    fn branch(&self, _: usize, _: &str) -> Box<dyn Observer + Send> {
        Box::new(NoBranches)
    }
    fn point(&self, _: usize, _: &str, _: &Run) -> Result<(), BoxError> {
        Ok(())
    }
}

/// Observes a probe: remembers the last two (strain along, stress) samples and passes every call
/// on.
struct Tracker<'a> {
    inner: &'a mut dyn Observer,
    samples: [(f64, [f64; 2], f64); 2],
    spec: &'a LocusSpec,
    direction: DMat3,
    start: DMat3,
    dim: Dim,
}

impl Tracker<'_> {
    fn sample(&mut self, run: &Run) {
        let w = &run.world;
        let xi = strain_along(&(w.strain - self.start), &self.direction, self.dim);
        let y = self.spec.coords(&w.measures.stress, self.dim);
        let p = crate::math::mean_normal(&w.measures.stress, self.dim);
        self.samples = [self.samples[1], (xi, y, p)];
    }
}

impl Observer for Tracker<'_> {
    fn step(&mut self, run: &Run) -> Result<Flow, BoxError> {
        self.sample(run);
        self.inner.step(run)
    }
    fn stage_end(&mut self, run: &Run, index: usize) -> Result<Flow, BoxError> {
        self.sample(run);
        self.inner.stage_end(run, index)
    }
}

/// A run of one shear leg from `world`: `strain` along `direction` at the stage's p and rate, with
/// its end rule and servo settings.
fn leg(
    world: &World,
    template: &Stage,
    spec: &LocusSpec,
    name: &str,
    direction: DMat3,
    strain: f64,
) -> Run {
    Run {
        world: world.clone(),
        stages: vec![Stage {
            name: name.to_string(),
            kind: StageKind::Shear(Shear {
                direction,
                mean_stress: spec.mean_stress,
                strain,
                rate: spec.rate,
                simple: false,
            }),
            end: EndRule {
                max_steps: None,
                ..template.end.clone()
            },
            max_rate: template.max_rate,
            gain: template.gain,
            integral_gain: template.integral_gain,
        }],
        progress: Progress::default(),
    }
}

fn go(run: &mut Run, obs: &mut dyn Observer, stop: Stop) -> Result<(), RunError> {
    super::run_copy(run, &mut Pipeline::new(), obs, stop)
}

/// Runs the K probes from `start` for locus `id` (in parallel on a whole world, one after the
/// other on a part).
fn probes(
    start: &World,
    stage: &Stage,
    spec: &LocusSpec,
    id: usize,
    sink: &dyn LocusObserver,
    stop: Stop,
) -> Result<Vec<YieldPoint>, RunError> {
    let dim = start.dim();
    let ks: Vec<usize> = (0..spec.probes).collect();
    start.ranks.each(&ks, |&k| {
        let name = format!("probe-{}", k + 1);
        let d = spec.probe_direction(k);
        let mut run = leg(start, stage, spec, &name, d, spec.increment);
        let mut inner = sink.branch(id, &name);
        let y0 = spec.coords(&start.measures.stress, dim);
        let p0 = crate::math::mean_normal(&start.measures.stress, dim);
        let mut t = Tracker {
            inner: inner.as_mut(),
            samples: [(0.0, y0, p0); 2],
            spec,
            direction: d,
            start: start.strain,
            dim,
        };
        go(&mut run, &mut t, stop)?;
        let [(x0, y0, p0), (x1, y1, p1)] = t.samples;
        // Linear interpolation to exactly Δγ between the two bracketing steps.
        let f = if x1 > x0 {
            ((spec.increment - x0) / (x1 - x0)).clamp(0.0, 1.0)
        } else {
            1.0
        };
        let lerp = |a: f64, b: f64| a + f * (b - a);
        sink.point(id, &name, &run).map_err(RunError::Observer)?;
        let de = run.world.strain - start.strain;
        let reached = spec.coords(&de, dim);
        let scale = if x1 > 0.0 { lerp(x0, x1) / x1 } else { 1.0 };
        Ok(YieldPoint {
            probe: k,
            angle: spec.angle(k),
            strain: [reached[0] * scale, reached[1] * scale],
            stress: [lerp(y0[0], y1[0]), lerp(y0[1], y1[1])],
            p: lerp(p0, p1),
        })
    })
}

/// Runs the yield-locus stage `index` of `run` (which is not changed); `first_id` numbers its
/// first locus.
pub fn run_stage(
    run: &Run,
    index: usize,
    first_id: usize,
    sink: &dyn LocusObserver,
) -> Result<Vec<Locus>, RunError> {
    run_stage_on(run, index, first_id, sink, Stop::NEVER)
}

/// [`run_stage`], asked to stop by `stop` ([`RunError::Stopped`]). On a part of a world spread
/// over ranks every rank runs every leg and probe of its part, together.
pub fn run_stage_on(
    run: &Run,
    index: usize,
    first_id: usize,
    sink: &dyn LocusObserver,
    stop: Stop,
) -> Result<Vec<Locus>, RunError> {
    let stage = &run.stages[index];
    let StageKind::YieldLocus(spec) = &stage.kind else {
        return Ok(Vec::new());
    };
    let dim = run.world.dim();
    let Some(pre) = &spec.prestrain else {
        sink.point(first_id, "O", run).map_err(RunError::Observer)?;
        let points = probes(&run.world, stage, spec, first_id, sink, stop)?;
        return Ok(vec![Locus {
            id: first_id,
            level: None,
            direction: None,
            origin: spec.coords(&run.world.measures.stress, dim),
            reference: None,
            points,
        }]);
    };
    let e = spec.coords(&pre.direction, dim);
    let norm = (e[0] * e[0] + e[1] * e[1]).sqrt();
    let e = if norm > 0.0 {
        [e[0] / norm, e[1] / norm]
    } else {
        [1.0, 0.0]
    };
    let mut loci = Vec::new();
    let mut path = run.world.clone();
    let mut done = 0.0;
    for (li, &level) in pre.levels.iter().enumerate() {
        let id = first_id + li;
        // Prestrain from the last level to this one (point 1).
        let mut r = leg(&path, stage, spec, "prestrain", pre.direction, level - done);
        go(&mut r, sink.branch(id, "prestrain").as_mut(), stop)?;
        sink.point(id, "1", &r).map_err(RunError::Observer)?;
        path = r.world;
        done = level;
        // Unload by 2Δγ (point 2), reload by Δγ (point O').
        let mut u = leg(
            &path,
            stage,
            spec,
            "unload",
            -pre.direction,
            2.0 * spec.increment,
        );
        go(&mut u, sink.branch(id, "unload").as_mut(), stop)?;
        sink.point(id, "2", &u).map_err(RunError::Observer)?;
        let p2 = spec.coords(&u.world.measures.stress, dim);
        let mut o = leg(
            &u.world,
            stage,
            spec,
            "reload",
            pre.direction,
            spec.increment,
        );
        go(&mut o, sink.branch(id, "reload").as_mut(), stop)?;
        sink.point(id, "O", &o).map_err(RunError::Observer)?;
        let points = probes(&o.world, stage, spec, id, sink, stop)?;
        loci.push(Locus {
            id,
            level: Some(level),
            direction: Some(e),
            origin: spec.coords(&o.world.measures.stress, dim),
            reference: Some((spec.coords(&path.measures.stress, dim), p2)),
            points,
        });
    }
    Ok(loci)
}
