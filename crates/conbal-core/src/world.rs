//! The persistent state of a simulation ([`World`], the checkpoint) and the [`Pipeline`] that
//! advances it by one explicit step (design.md, "The flow of one time step").
//!
//! Particle velocities are *fluctuations* about the affine field v = L x; a particle moves by
//! (v + L x) dt and the cell by dH = L H dt, so a particle with zero fluctuation follows the cell
//! exactly. Contact forces are computed in parallel into a pair-indexed array and summed per
//! particle over a CSR list in a fixed order, and every reduction uses fixed chunks, so results are
//! bit-identical whatever the number of threads.

use crate::cell::Cell;
use crate::control::ControlSpec;
use crate::law::{LaneOut, Lanes, Law, PairConst, SpringHistory, SpringLaw, BLOCK};
use crate::material::Material;
use crate::math::{outer, sym, Dim, VOIGT};
use crate::md::{MdHistory, MdLaw};
use crate::neighbour;
use glam::{DMat3, DVec3, IVec3};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Fixed chunk length of every parallel loop: reductions are summed per chunk, then over chunks
/// in order, which makes them independent of the thread count.
pub const CHUNK: usize = 512;

/// Spheres, structure of arrays (SI units).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Particles {
    /// Centres (m); in 2D x3 = 0.
    pub pos: Vec<DVec3>,
    /// Fluctuating velocities (m/s) about the affine field L x.
    pub vel: Vec<DVec3>,
    /// Angular velocities (rad/s).
    pub spin: Vec<DVec3>,
    /// Radii (m).
    pub radius: Vec<f64>,
    /// Label of each particle in the input (0-based). The engine reorders particles in space at
    /// neighbour rebuilds for memory locality; exports list particles by this label.
    pub id: Vec<u32>,
}

impl Particles {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.pos.len()
    }
    /// Whether there are no particles.
    pub fn is_empty(&self) -> bool {
        self.pos.is_empty()
    }
    /// Particles at rest with the given centres and radii.
    pub fn at_rest(pos: Vec<DVec3>, radius: Vec<f64>) -> Particles {
        let n = pos.len();
        Particles {
            pos,
            vel: vec![DVec3::ZERO; n],
            spin: vec![DVec3::ZERO; n],
            radius,
            id: (0..n as u32).collect(),
        }
    }

    /// Indices of the particles in label order: `order()[k]` holds the particle labelled k.
    pub fn order(&self) -> Vec<usize> {
        let mut o: Vec<usize> = (0..self.len()).collect();
        o.sort_unstable_by_key(|&i| self.id[i]);
        o
    }
}

/// Rule for the time step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum TimeStep {
    /// A fixed step (s).
    Fixed(f64),
    /// A fraction of the Rayleigh step of the smallest sphere.
    Rayleigh(f64),
    /// `safety` × min over particles of √(m/K) (and √(I/K_rot) with rotation), K the sum of the
    /// current contact stiffnesses on the particle; re-estimated at every neighbour rebuild and
    /// every [`Dynamics::retune_every`] steps, never above the Rayleigh step of the smallest sphere.
    /// √(m/K) is itself 1/√2 of the Gershgorin bound √(2m/K) of the central-difference limit.
    Stiffness(f64),
}

/// Integration settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Dynamics {
    /// Particles rotate (false: spins stay zero, as in CONBAL-P's full-law runs).
    pub rotation: bool,
    /// Cundall's local non-viscous damping coefficient α in [0, 1).
    pub local_damping: f64,
    /// Mass scaling factor (≥ 1 scales inertia up for larger steps; 1 = true density).
    pub density_scaling: f64,
    /// Time-step rule.
    pub time_step: TimeStep,
    /// Verlet skin (m): pairs closer than r_i + r_j + skin are listed.
    pub skin: f64,
    /// Steps between time-step and servo-stiffness re-estimates.
    pub retune_every: u64,
}

/// Contact law of a world: one enum, the registry of laws and their history types.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum LawSpec {
    /// `linear`, `linear-pressure`, `hertz-mindlin`.
    Spring(SpringLaw),
    /// `mindlin-deresiewicz`.
    Md(MdLaw),
}

impl LawSpec {
    /// Friction coefficient of the law.
    pub fn friction(&self) -> f64 {
        match self {
            LawSpec::Spring(l) => l.friction,
            LawSpec::Md(l) => l.friction,
        }
    }
    /// Sets the friction coefficient.
    pub fn set_friction(&mut self, mu: f64) {
        match self {
            LawSpec::Spring(l) => l.friction = mu,
            LawSpec::Md(l) => l.friction = mu,
        }
    }
    /// Fresh (empty) history store for this law.
    pub fn new_histories(&self) -> Histories {
        self.fresh_histories(0)
    }

    /// History store of this law with `n` fresh entries.
    pub fn fresh_histories(&self, n: usize) -> Histories {
        match self {
            LawSpec::Spring(_) => Histories::Spring(vec![SpringHistory::default(); n]),
            LawSpec::Md(_) => Histories::Md(vec![MdHistory::default(); n]),
        }
    }

    /// Whether `h` is the history store of this law with `pairs` entries (a checkpoint check).
    pub fn matches(&self, h: &Histories, pairs: usize) -> bool {
        match (self, h) {
            (LawSpec::Spring(_), Histories::Spring(v)) => v.len() == pairs,
            (LawSpec::Md(_), Histories::Md(v)) => v.len() == pairs,
            _ => false,
        }
    }
}

/// Per-pair histories, typed per law, parallel to [`Neighbours::pairs`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Histories {
    /// Histories of a [`SpringLaw`].
    Spring(Vec<SpringHistory>),
    /// Histories of an [`MdLaw`].
    Md(Vec<MdHistory>),
}

/// A listed pair: particles i ≤ j and the periodic image k of j (branch l = x_j + H k − x_i).
/// Canonical: i < j, or i = j with k lexicographically positive. Pairs are kept sorted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct Pair {
    /// First particle.
    pub i: u32,
    /// Second particle.
    pub j: u32,
    /// Image of j.
    pub k: [i8; 3],
}

impl Pair {
    /// Image index as an integer vector.
    #[inline]
    pub fn image(&self) -> IVec3 {
        IVec3::new(self.k[0] as i32, self.k[1] as i32, self.k[2] as i32)
    }
}

/// Verlet neighbour list with skin, and what decides when it is rebuilt.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Neighbours {
    /// Listed pairs, sorted.
    pub pairs: Vec<Pair>,
    /// Fluctuating displacement of each particle since the last rebuild (m).
    pub disp: Vec<DVec3>,
    /// Cell matrix at the last rebuild.
    pub h_ref: DMat3,
    /// A rebuild is due at the start of the next step.
    pub pending: bool,
    /// Number of rebuilds so far.
    pub rebuilds: u64,
}

/// Energy bookkeeping (J), accumulated since the start of the run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Energy {
    /// Work done on the sample by the cell: ∫ V σ : dε.
    pub boundary_work: f64,
    /// Dissipated by contact friction.
    pub friction: f64,
    /// Dissipated by local non-viscous damping.
    pub local_damping: f64,
    /// Dissipated by viscous contact damping.
    pub viscous: f64,
    /// Kinetic energy of the fluctuations (translation + rotation), at the last step.
    pub kinetic: f64,
}

/// Measurements of the last step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Measures {
    /// Love–Weber stress (Pa), compression positive, symmetric part.
    pub stress: DMat3,
    /// Unbalanced-force ratio: mean |ΣF| per particle / mean contact force.
    pub unbalanced: f64,
    /// Contacts (pairs with overlap).
    pub contacts: usize,
    /// Sliding contacts.
    pub sliding: usize,
    /// Servo stiffness per Voigt component (Pa per unit strain), Σ k_n l_a l_b ... / V.
    pub stiffness: [f64; 6],
}

/// The persistent state of a simulation; a checkpoint is a serialized `World` (plus the program).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct World {
    /// Periodic cell.
    pub cell: Cell,
    /// The spheres.
    pub particles: Particles,
    /// Masses (kg), density-scaled.
    pub mass: Vec<f64>,
    /// Moments of inertia (kg m²), density-scaled.
    pub inertia: Vec<f64>,
    /// Grain material.
    pub material: Material,
    /// Contact law.
    pub law: LawSpec,
    /// Integration settings.
    pub dynamics: Dynamics,
    /// Neighbour list.
    pub nb: Neighbours,
    /// Per-pair histories.
    pub hist: Histories,
    /// Control of the cell.
    pub control: ControlSpec,
    /// Steps done.
    pub step: u64,
    /// Simulated time (s).
    pub time: f64,
    /// Current time step (s).
    pub dt: f64,
    /// Time step of the previous step (s), 0 before the first: the velocity kick at t spans
    /// ½(dt_prev + dt), which keeps central differences second-order and symplectic when the
    /// time step is re-estimated during a run.
    pub dt_prev: f64,
    /// Accumulated strain −∫ sym(L) dt, compression positive.
    pub strain: DMat3,
    /// Energy bookkeeping.
    pub energy: Energy,
    /// Last step's measurements.
    pub measures: Measures,
}

/// Error raised by a step.
#[derive(Debug, thiserror::Error)]
pub enum StepError {
    /// The contact histories do not belong to the contact law (a corrupted state).
    #[error("the contact histories do not belong to the contact law (corrupted state)")]
    Inconsistent,
    /// A force became NaN or infinite.
    #[error(
        "non-finite contact force between particles {i} and {j} (input labels) at step {step}"
    )]
    NonFinite {
        /// First particle.
        i: u32,
        /// Second particle.
        j: u32,
        /// Step.
        step: u64,
    },
}

impl Default for Measures {
    fn default() -> Measures {
        Measures {
            stress: DMat3::ZERO,
            unbalanced: 1.0,
            contacts: 0,
            sliding: 0,
            stiffness: [0.0; 6],
        }
    }
}

impl World {
    /// Builds a world; masses from the material density times `dynamics.density_scaling`.
    pub fn new(
        cell: Cell,
        particles: Particles,
        material: Material,
        law: LawSpec,
        dynamics: Dynamics,
    ) -> World {
        let rho = material.density * dynamics.density_scaling;
        let dim = cell.dim;
        let mass: Vec<f64> = particles
            .radius
            .iter()
            .map(|r| rho * 4.0 / 3.0 * std::f64::consts::PI * r * r * r)
            .collect();
        let inertia = mass
            .iter()
            .zip(&particles.radius)
            .map(|(m, r)| 0.4 * m * r * r)
            .collect();
        let n = particles.len();
        let mut particles = particles;
        if dim == Dim::Two {
            for p in particles.pos.iter_mut() {
                p.z = 0.0;
            }
        }
        let hist = law.new_histories();
        let mut w = World {
            nb: Neighbours {
                disp: vec![DVec3::ZERO; n],
                h_ref: cell.h,
                pending: true,
                ..Default::default()
            },
            cell,
            particles,
            mass,
            inertia,
            material,
            law,
            dynamics,
            hist,
            control: ControlSpec::fixed(),
            step: 0,
            time: 0.0,
            dt: 0.0,
            dt_prev: 0.0,
            strain: DMat3::ZERO,
            energy: Energy::default(),
            measures: Measures::default(),
        };
        w.dt = w.rayleigh_cap();
        w
    }

    /// Dimension of the world.
    pub fn dim(&self) -> Dim {
        self.cell.dim
    }

    /// Smallest radius (m).
    pub fn r_min(&self) -> f64 {
        self.particles
            .radius
            .iter()
            .cloned()
            .fold(f64::INFINITY, f64::min)
    }

    /// Largest radius (m).
    pub fn r_max(&self) -> f64 {
        self.particles.radius.iter().cloned().fold(0.0, f64::max)
    }

    fn rayleigh_cap(&self) -> f64 {
        let r = self.r_min();
        let mut m = self.material;
        m.density *= self.dynamics.density_scaling;
        match self.dynamics.time_step {
            TimeStep::Fixed(dt) => dt,
            TimeStep::Rayleigh(f) => f * m.rayleigh_time_step(r),
            TimeStep::Stiffness(_) => m.rayleigh_time_step(r),
        }
    }

    /// Porosity: 1 − V_solid / V_cell in 3D; area porosity on the plane x3 = 0 in 2D.
    pub fn porosity(&self) -> f64 {
        let pi = std::f64::consts::PI;
        match self.dim() {
            Dim::Three => {
                let vs: f64 = self
                    .particles
                    .radius
                    .iter()
                    .map(|r| 4.0 / 3.0 * pi * r * r * r)
                    .sum();
                1.0 - vs / self.cell.volume()
            }
            Dim::Two => {
                let a: f64 = self.particles.radius.iter().map(|r| pi * r * r).sum();
                1.0 - a / self.cell.area()
            }
        }
    }

    /// Number of listed pairs in contact and, per particle, its contact count.
    pub fn contact_counts(&self) -> (usize, Vec<u32>) {
        let mut per = vec![0u32; self.particles.len()];
        let mut n = 0;
        self.for_each_contact(|c| {
            n += 1;
            per[c.pair.i as usize] += 1;
            per[c.pair.j as usize] += 1;
        });
        (n, per)
    }

    /// Calls `f` for every pair in contact, in pair order, with its geometry and forces.
    pub fn for_each_contact(&self, f: impl FnMut(ContactView)) {
        match (&self.law, &self.hist) {
            (LawSpec::Spring(law), Histories::Spring(hist)) => self.contacts_of(law, hist, f),
            (LawSpec::Md(law), Histories::Md(hist)) => self.contacts_of(law, hist, f),
            // Excluded by construction and checked when a checkpoint is read.
            _ => {}
        }
    }

    /// Pair, stiffnesses k_n, k_t (N/m), branch vector (m) and overlap (m) of every contact in
    /// pair order (computed in parallel): what [`World::retune`] needs of [`ContactView`].
    fn stiffnesses<L: Law>(
        &self,
        law: &L,
        hist: &[L::History],
    ) -> Vec<(Pair, f64, f64, DVec3, f64)> {
        self.nb
            .pairs
            .par_iter()
            .zip(hist.par_iter())
            .with_min_len(CHUNK)
            .filter_map(|(pair, h)| {
                let (l, _, overlap, c) = self.touching(pair)?;
                let s = law.stiffness(&c, overlap, h);
                Some((*pair, s.kn, s.kt, l, overlap))
            })
            .collect()
    }

    /// Branch vector (m), distance (m), overlap (m) and constants of a pair, if it touches.
    fn touching(&self, pair: &Pair) -> Option<(DVec3, f64, f64, PairConst)> {
        let p = &self.particles;
        let (i, j) = (pair.i as usize, pair.j as usize);
        let l = p.pos[j] + self.cell.shift(pair.image()) - p.pos[i];
        let d = l.length();
        let overlap = p.radius[i] + p.radius[j] - d;
        if overlap <= 0.0 {
            return None;
        }
        let c = PairConst::new(p.radius[i], p.radius[j], self.mass[i], self.mass[j]);
        Some((l, d, overlap, c))
    }

    fn contacts_of<L: Law>(&self, law: &L, hist: &[L::History], mut f: impl FnMut(ContactView)) {
        for (idx, pair) in self.nb.pairs.iter().enumerate() {
            let Some((l, d, overlap, c)) = self.touching(pair) else {
                continue;
            };
            let h = &hist[idx];
            let s = law.stiffness(&c, overlap, h);
            let fn_el = law.normal_force(&c, overlap, h);
            let normal = l / d;
            let ft = law.tangential_force(h, normal);
            f(ContactView {
                pair: *pair,
                branch: l,
                normal,
                overlap,
                fn_el,
                ft,
                kn: s.kn,
                kt: s.kt,
                sliding: ft.length() >= law.friction() * fn_el * (1.0 - 1e-9) && fn_el > 0.0,
                elastic_energy: law.elastic_energy(&c, overlap, h),
            });
        }
    }

    /// Elastic energy stored in all contacts (J).
    pub fn elastic_energy(&self) -> f64 {
        let mut e = 0.0;
        self.for_each_contact(|c| e += c.elastic_energy);
        e
    }

    /// Re-estimates the time step (per [`TimeStep`]) and the servo stiffnesses from the current
    /// contacts. Called at defined points of the step so that results stay reproducible.
    pub fn retune(&mut self) {
        let n = self.particles.len();
        let mut k_trans = vec![0.0; n];
        let mut k_rot = vec![0.0; n];
        let mut stiff = [0.0; 6];
        let radius = &self.particles.radius;
        let views = match (&self.law, &self.hist) {
            (LawSpec::Spring(law), Histories::Spring(hist)) => self.stiffnesses(law, hist),
            (LawSpec::Md(law), Histories::Md(hist)) => self.stiffnesses(law, hist),
            // Excluded by construction and checked when a checkpoint is read.
            _ => Vec::new(),
        };
        // In pair order, as the sums must not depend on the number of threads.
        for (pair, kn, kt, l, overlap) in views {
            let (i, j) = (pair.i as usize, pair.j as usize);
            let kmax = kn.max(kt);
            k_trans[i] += kmax;
            k_trans[j] += kmax;
            let (di, dj) = (radius[i] - 0.5 * overlap, radius[j] - 0.5 * overlap);
            k_rot[i] += kt * di * di;
            k_rot[j] += kt * dj * dj;
            for (c, &(a, b)) in VOIGT.iter().enumerate() {
                stiff[c] += if a == b {
                    kn * l[a] * l[a]
                } else {
                    0.25 * (kn + kt) * (l[a] * l[a] + l[b] * l[b])
                };
            }
        }
        let v = self.cell.volume();
        for s in stiff.iter_mut() {
            *s /= v;
        }
        self.measures.stiffness = stiff;
        let cap = self.rayleigh_cap();
        self.dt = match self.dynamics.time_step {
            TimeStep::Fixed(dt) => dt,
            TimeStep::Rayleigh(_) => cap,
            TimeStep::Stiffness(safety) => {
                let mut t2 = f64::INFINITY;
                for i in 0..n {
                    if k_trans[i] > 0.0 {
                        t2 = t2.min(self.mass[i] / k_trans[i]);
                    }
                    if self.dynamics.rotation && k_rot[i] > 0.0 {
                        t2 = t2.min(self.inertia[i] / k_rot[i]);
                    }
                }
                (safety * t2.sqrt()).min(cap)
            }
        };
    }

    /// Kinetic energy of the fluctuating motion at mid-step velocities (J).
    pub fn kinetic_energy(&self) -> f64 {
        let p = &self.particles;
        let mut e = 0.0;
        for i in 0..p.len() {
            e += 0.5 * self.mass[i] * p.vel[i].length_squared();
            if self.dynamics.rotation {
                e += 0.5 * self.inertia[i] * p.spin[i].length_squared();
            }
        }
        e
    }
}

/// One contact as seen by measurements and statistics.
#[derive(Clone, Copy, Debug)]
pub struct ContactView {
    /// The pair.
    pub pair: Pair,
    /// Branch vector x_j + H k − x_i (m).
    pub branch: DVec3,
    /// Unit normal from i to j.
    pub normal: DVec3,
    /// Overlap (m).
    pub overlap: f64,
    /// Elastic normal force (N).
    pub fn_el: f64,
    /// Tangential force on j (N).
    pub ft: DVec3,
    /// Normal stiffness (N/m).
    pub kn: f64,
    /// Tangential stiffness (N/m).
    pub kt: f64,
    /// At the Coulomb limit.
    pub sliding: bool,
    /// Stored elastic energy (J).
    pub elastic_energy: f64,
}

/// Per-pair output of the force loop: force on j, the torque factor F × n, half the overlap;
/// one cache line each (the sums read them in an order of their own).
#[derive(Clone, Copy, Debug, Default)]
#[repr(align(64))]
struct PairOut {
    f: DVec3,
    m: DVec3,
    half_overlap: f64,
}

#[derive(Clone, Copy)]
struct PairSums {
    stress: DMat3,
    fsum: f64,
    contacts: usize,
    sliding: usize,
    friction: f64,
    viscous: f64,
    bad: Option<(u32, u32)>,
}

impl Default for PairSums {
    // glam's Default for matrices is the identity: spell out the zero.
    fn default() -> PairSums {
        PairSums {
            stress: DMat3::ZERO,
            fsum: 0.0,
            contacts: 0,
            sliding: 0,
            friction: 0.0,
            viscous: 0.0,
            bad: None,
        }
    }
}

impl PairSums {
    fn add(mut self, o: &PairSums) -> PairSums {
        self.stress += o.stress;
        self.fsum += o.fsum;
        self.contacts += o.contacts;
        self.sliding += o.sliding;
        self.friction += o.friction;
        self.viscous += o.viscous;
        self.bad = self.bad.or(o.bad);
        self
    }
}

#[derive(Clone, Copy, Default)]
struct BodySums {
    unbalanced: f64,
    damping: f64,
    kinetic: f64,
    max_disp2: f64,
}

/// Scratch buffers for stepping a [`World`]; holds no state that affects results.
#[derive(Default)]
pub struct Pipeline {
    out: Vec<PairOut>,
    /// Per particle x: the first listed pair with i = x (pairs are sorted by i), n + 1 entries.
    i_start: Vec<u32>,
    /// Per particle x: where its pairs with j = x, i ≠ x start in `j_pairs`, n + 1 entries.
    j_start: Vec<u32>,
    /// Indices of the pairs with j = x, i ≠ x, by particle x and then in pair order.
    j_pairs: Vec<u32>,
    /// Some pair joins a particle to its own image (a cell narrower than a contact).
    self_pairs: bool,
    csr_for: Option<(u64, usize)>,
    consts: Vec<PairConst>,
    inv_mass: Vec<f64>,
    inv_inertia: Vec<f64>,
    r_max: f64,
    search: neighbour::Scratch,
    /// Per listed pair: it touched at the last step (its history and output may be non-zero).
    /// Pairs apart at two steps in a row are not written again (nor their histories read).
    touched: Vec<bool>,
    /// The world's step count and rebuild count after the last step of this pipeline, if any.
    next_step: Option<(u64, u64)>,
}

impl Pipeline {
    /// A pipeline with empty scratch.
    pub fn new() -> Pipeline {
        Pipeline::default()
    }

    /// Advances the world by one step (design.md's flow, steps 1–7).
    pub fn step(&mut self, w: &mut World) -> Result<(), StepError> {
        let just_rebuilt = w.nb.pending;
        if w.nb.pending {
            neighbour::rebuild(w, &mut self.search);
        }
        if just_rebuilt || w.step.is_multiple_of(w.dynamics.retune_every.max(1)) {
            w.retune();
        }
        let key = (w.nb.rebuilds, w.nb.pairs.len());
        if self.csr_for != Some(key) {
            self.build_csr(w);
            self.csr_for = Some(key);
            self.r_max = w.r_max();
            let (r, m) = (&w.particles.radius, &w.mass);
            self.consts.clear();
            self.consts.extend(w.nb.pairs.iter().map(|q| {
                let (i, j) = (q.i as usize, q.j as usize);
                PairConst::new(r[i], r[j], m[i], m[j])
            }));
            self.inv_mass.clear();
            self.inv_mass.extend(w.mass.iter().map(|m| 1.0 / m));
            self.inv_inertia.clear();
            self.inv_inertia.extend(w.inertia.iter().map(|m| 1.0 / m));
        }
        self.out.resize(w.nb.pairs.len(), PairOut::default());
        // Unless this is the next step of the same run on the same list, any pair may carry a
        // history or an output.
        if self.next_step != Some((w.step, w.nb.rebuilds))
            || just_rebuilt
            || self.touched.len() != w.nb.pairs.len()
        {
            self.touched.clear();
            self.touched.resize(w.nb.pairs.len(), true);
        }

        // 3–5: contact forces from positions at t, velocities at t − dt/2 and the last L.
        if !w.law.matches(&w.hist, w.nb.pairs.len()) {
            return Err(StepError::Inconsistent);
        }
        let (pairs, consts, parts, cell) = (&w.nb.pairs, &self.consts, &w.particles, &w.cell);
        let (dt, rot) = (w.dt, w.dynamics.rotation);
        let (out, tch) = (&mut self.out, &mut self.touched);
        let sums = match (&w.law, &mut w.hist) {
            (LawSpec::Spring(law), Histories::Spring(hist)) => {
                pair_forces(law, hist, out, tch, pairs, consts, parts, cell, dt, rot)
            }
            (LawSpec::Md(law), Histories::Md(hist)) => {
                pair_forces(law, hist, out, tch, pairs, consts, parts, cell, dt, rot)
            }
            _ => return Err(StepError::Inconsistent),
        };
        if let Some((i, j)) = sums.bad {
            let id = &w.particles.id;
            let (i, j) = (id[i as usize], id[j as usize]);
            return Err(StepError::NonFinite { i, j, step: w.step });
        }
        let vol = w.cell.volume();
        w.measures.stress = sym(&sums.stress) * (1.0 / vol);
        w.measures.contacts = sums.contacts;
        w.measures.sliding = sums.sliding;
        w.energy.friction += sums.friction;
        w.energy.viscous += sums.viscous;

        // 1: control sets L for the motion of this step.
        let l =
            w.control
                .velocity_gradient(w.dim(), &w.measures.stress, &w.measures.stiffness, w.dt);
        w.cell.l = l;

        // 6–7: per-particle sums in CSR order, then central-difference integration.
        let body = self.integrate(w);
        let np = w.particles.len().max(1) as f64;
        let mean_contact = if sums.contacts > 0 {
            sums.fsum / sums.contacts as f64
        } else {
            0.0
        };
        w.measures.unbalanced = if mean_contact > 0.0 {
            body.unbalanced / np / mean_contact
        } else {
            1.0
        };
        w.energy.local_damping += body.damping;
        w.energy.kinetic = body.kinetic;

        let d_eps = sym(&l) * (-w.dt);
        w.energy.boundary_work += vol * crate::math::ddot(&w.measures.stress, &d_eps);
        w.strain += d_eps;
        w.cell.advance(w.dt);
        w.dt_prev = w.dt;
        w.time += w.dt;
        w.step += 1;
        self.next_step = Some((w.step, w.nb.rebuilds));

        // Rebuild criterion: |r − r0| ≤ ‖H H0⁻¹ − I‖ |r0| + 2 max|disp| must stay below the skin.
        let f = w.cell.h * w.nb.h_ref.inverse() - DMat3::IDENTITY;
        let e = (crate::math::ddot(&f, &f)).sqrt();
        let skin = w.dynamics.skin;
        if 2.0 * body.max_disp2.sqrt() + e * (2.0 * self.r_max + skin) > 0.9 * skin {
            w.nb.pending = true;
        }
        Ok(())
    }

    /// Per-particle views of the pair list for the force sums: the pairs where a particle is i
    /// (contiguous, the list being sorted by i) and the pairs where it is j.
    fn build_csr(&mut self, w: &World) {
        let n = w.particles.len();
        let pairs = &w.nb.pairs;
        debug_assert!(
            pairs.windows(2).all(|p| p[0] <= p[1]),
            "pairs must be sorted"
        );
        let mut count = vec![0u32; n + 1];
        let mut first = vec![0u32; n + 1];
        self.self_pairs = false;
        for p in pairs {
            first[p.i as usize + 1] += 1;
            if p.i != p.j {
                count[p.j as usize + 1] += 1;
            } else {
                self.self_pairs = true;
            }
        }
        for x in 0..n {
            count[x + 1] += count[x];
            first[x + 1] += first[x];
        }
        let mut fill = count.clone();
        self.j_pairs.resize(count[n] as usize, 0);
        for (idx, p) in pairs.iter().enumerate() {
            if p.i != p.j {
                let j = p.j as usize;
                self.j_pairs[fill[j] as usize] = idx as u32;
                fill[j] += 1;
            }
        }
        self.j_start = count;
        self.i_start = first;
    }

    fn integrate(&mut self, w: &mut World) -> BodySums {
        let dt = w.dt;
        // Kick of the velocity at t: from t − dt_prev/2 to t + dt/2.
        let kick = if w.dt_prev > 0.0 {
            0.5 * (w.dt_prev + dt)
        } else {
            dt
        };
        let alpha = w.dynamics.local_damping;
        let rotation = w.dynamics.rotation;
        let two_d = w.dim() == Dim::Two;
        let l = w.cell.l;
        let out = &self.out;
        let (i_start, j_start, j_pairs) = (&self.i_start, &self.j_start, &self.j_pairs);
        let (self_pairs, pairs) = (self.self_pairs, &w.nb.pairs);
        let mass = &w.mass;
        let inertia = &w.inertia;
        let inv_mass = &self.inv_mass;
        let inv_inertia = &self.inv_inertia;
        let p = &mut w.particles;
        let radius = &p.radius;
        let disp = &mut w.nb.disp;
        let chunks: Vec<BodySums> = p
            .pos
            .as_mut_slice()
            .par_chunks_mut(CHUNK)
            .zip(p.vel.par_chunks_mut(CHUNK))
            .zip(p.spin.par_chunks_mut(CHUNK))
            .zip(disp.par_chunks_mut(CHUNK))
            .enumerate()
            .map(|(ci, (((pos, vel), spin), disp))| {
                let mut s = BodySums::default();
                for k in 0..pos.len() {
                    let i = ci * CHUNK + k;
                    // In pair order: first the pairs where i is j (their i is smaller), +f; then
                    // those where it is i, −f (and +f too for a pair with its own image).
                    let mut f = DVec3::ZERO;
                    let mut t = DVec3::ZERO;
                    for &e in &j_pairs[j_start[i] as usize..j_start[i + 1] as usize] {
                        let o = &out[e as usize];
                        f += o.f;
                        t += o.m * (radius[i] - o.half_overlap);
                    }
                    let own = i_start[i] as usize..i_start[i + 1] as usize;
                    if self_pairs {
                        for (o, q) in out[own.clone()].iter().zip(&pairs[own]) {
                            f -= o.f;
                            t += o.m * (radius[i] - o.half_overlap);
                            if q.j as usize == i {
                                f += o.f;
                                t += o.m * (radius[i] - o.half_overlap);
                            }
                        }
                    } else {
                        for o in &out[own] {
                            f -= o.f;
                            t += o.m * (radius[i] - o.half_overlap);
                        }
                    }
                    if two_d {
                        f.z = 0.0;
                        t.x = 0.0;
                        t.y = 0.0;
                    }
                    s.unbalanced += f.length();
                    let (v_new, wd) = damped_update(vel[k], f, alpha, kick * inv_mass[i]);
                    s.damping += wd * kick;
                    let v_mid = 0.5 * (vel[k] + v_new);
                    s.kinetic += 0.5 * mass[i] * v_mid.length_squared();
                    vel[k] = v_new;
                    let mut dx = (v_new + l * pos[k]) * dt;
                    if two_d {
                        dx.z = 0.0;
                    }
                    pos[k] += dx;
                    disp[k] += v_new * dt;
                    s.max_disp2 = s.max_disp2.max(disp[k].length_squared());
                    if rotation {
                        let (w_new, wr) = damped_update(spin[k], t, alpha, kick * inv_inertia[i]);
                        s.damping += wr * kick;
                        let w_mid = 0.5 * (spin[k] + w_new);
                        s.kinetic += 0.5 * inertia[i] * w_mid.length_squared();
                        spin[k] = w_new;
                    }
                }
                s
            })
            .collect();
        chunks.iter().fold(BodySums::default(), |a, b| BodySums {
            unbalanced: a.unbalanced + b.unbalanced,
            damping: a.damping + b.damping,
            kinetic: a.kinetic + b.kinetic,
            max_disp2: a.max_disp2.max(b.max_disp2),
        })
    }
}

/// Central-difference velocity update with Cundall's local damping: each component of the force is
/// reduced by α|F| against the sign of the velocity at t (estimated as v(t−dt/2) + ½ a dt).
/// Returns the new velocity and the damping power (W, ≥ 0) at mid-step velocity.
#[inline]
fn damped_update(v: DVec3, f: DVec3, alpha: f64, dt_over_m: f64) -> (DVec3, f64) {
    let est = v + f * (0.5 * dt_over_m);
    let fd = DVec3::new(
        -alpha * f.x.abs() * est.x.signum() * (est.x != 0.0) as i32 as f64,
        -alpha * f.y.abs() * est.y.signum() * (est.y != 0.0) as i32 as f64,
        -alpha * f.z.abs() * est.z.signum() * (est.z != 0.0) as i32 as f64,
    );
    let v_new = v + (f + fd) * dt_over_m;
    let power = -fd.dot(0.5 * (v + v_new));
    (v_new, power)
}

/// What the force loop gathers for the touching pairs of a block, lane by lane (scratch of
/// [`pair_forces`]): lane c is the pair `pair[c]` of the chunk.
struct Gather {
    pair: [usize; BLOCK],
    /// Branch vector from i to j (m), then its length squared and length, its inverse.
    l: [[f64; BLOCK]; 3],
    dist: [f64; BLOCK],
    inv_d: [f64; BLOCK],
    sum_r: [f64; BLOCK],
    ri: [f64; BLOCK],
    rj: [f64; BLOCK],
    /// v_j − v_i (m/s), ω_i, ω_j (rad/s).
    dv: [[f64; BLOCK]; 3],
    wi: [[f64; BLOCK]; 3],
    wj: [[f64; BLOCK]; 3],
}

/// Per lane of a block: the force on j (N), its torque factor F × n (N) and magnitude (N), and
/// whether it is finite.
struct Forces {
    f: [[f64; BLOCK]; 3],
    m: [[f64; BLOCK]; 3],
    len: [f64; BLOCK],
    finite: [bool; BLOCK],
}

impl Forces {
    /// Contact forces on j, F = f_n n + F_t, their torque factors F × n and magnitudes |F|, of
    /// the block's lanes.
    #[inline(always)]
    fn compute(&mut self, lanes: &Lanes, res: &LaneOut) {
        let o = self;
        let m = lanes.len.min(BLOCK);
        for c in 0..m {
            let (nx, ny, nz) = (lanes.n[0][c], lanes.n[1][c], lanes.n[2][c]);
            let fnt = res.fn_total[c];
            let fx = nx * fnt + res.ft[0][c];
            let fy = ny * fnt + res.ft[1][c];
            let fz = nz * fnt + res.ft[2][c];
            o.f[0][c] = fx;
            o.f[1][c] = fy;
            o.f[2][c] = fz;
            o.m[0][c] = fy * nz - ny * fz;
            o.m[1][c] = fz * nx - nz * fx;
            o.m[2][c] = fx * ny - nx * fy;
            o.len[c] = (fx * fx + fy * fy + fz * fz).sqrt();
            o.finite[c] = fx.is_finite() & fy.is_finite() & fz.is_finite();
        }
    }
}

impl Default for Forces {
    fn default() -> Forces {
        Forces {
            f: [[0.0; BLOCK]; 3],
            m: [[0.0; BLOCK]; 3],
            len: [0.0; BLOCK],
            finite: [false; BLOCK],
        }
    }
}

thread_local! {
    /// Each thread's block scratch for [`pair_forces`].
    static BLOCKS: std::cell::RefCell<Box<Blocks>> = std::cell::RefCell::new(Box::default());
}

/// The scratch of the stages of one block of [`pair_forces`].
struct Blocks {
    g: Gather,
    /// Pairs of the block (offsets in it) apart now that touched at the last step.
    apart: [u16; BLOCK],
    lanes: Lanes,
    res: LaneOut,
    fm: Forces,
}

impl Default for Blocks {
    fn default() -> Blocks {
        Blocks {
            g: Gather::default(),
            apart: [0; BLOCK],
            lanes: Lanes::default(),
            res: LaneOut::default(),
            fm: Forces::default(),
        }
    }
}

impl Default for Gather {
    fn default() -> Gather {
        Gather {
            pair: [0; BLOCK],
            l: [[0.0; BLOCK]; 3],
            dist: [0.0; BLOCK],
            inv_d: [0.0; BLOCK],
            sum_r: [0.0; BLOCK],
            ri: [0.0; BLOCK],
            rj: [0.0; BLOCK],
            dv: [[0.0; BLOCK]; 3],
            wi: [[0.0; BLOCK]; 3],
            wj: [[0.0; BLOCK]; 3],
        }
    }
}

impl Gather {
    /// Loads the velocities of the first `m` lanes' particles.
    #[inline(always)]
    fn gather(&mut self, m: usize, pairs: &[Pair], p: &Particles, rotation: bool) {
        let m = m.min(BLOCK);
        for c in 0..m {
            let pair = &pairs[self.pair[c]];
            let (i, j) = (pair.i as usize, pair.j as usize);
            let dv = p.vel[j] - p.vel[i];
            self.dv[0][c] = dv.x;
            self.dv[1][c] = dv.y;
            self.dv[2][c] = dv.z;
            if rotation {
                let (wi, wj) = (p.spin[i], p.spin[j]);
                self.wi[0][c] = wi.x;
                self.wi[1][c] = wi.y;
                self.wi[2][c] = wi.z;
                self.wj[0][c] = wj.x;
                self.wj[1][c] = wj.y;
                self.wj[2][c] = wj.z;
            }
        }
    }

    /// Normals, overlaps and relative motion of the first `lanes.len` lanes, several contacts per
    /// instruction; each lane sees the operations of glam's vector code in the same order.
    #[inline(always)]
    fn kinematics<const ROT: bool>(&mut self, lanes: &mut Lanes, lg: &DMat3, dt: f64) {
        let m = lanes.len.min(BLOCK);
        for c in 0..m {
            self.dist[c] = self.dist[c].sqrt();
            self.inv_d[c] = 1.0 / self.dist[c];
        }
        let (gx, gy, gz) = (lg.x_axis, lg.y_axis, lg.z_axis);
        for c in 0..m {
            let (lx, ly, lz) = (self.l[0][c], self.l[1][c], self.l[2][c]);
            let inv = self.inv_d[c];
            let (nx, ny, nz) = (lx * inv, ly * inv, lz * inv);
            let overlap = self.sum_r[c] - self.dist[c];
            // v_j − v_i + L l, L l summed column by column as glam does.
            let mut vx = self.dv[0][c] + (gx.x * lx + gy.x * ly + gz.x * lz);
            let mut vy = self.dv[1][c] + (gx.y * lx + gy.y * ly + gz.y * lz);
            let mut vz = self.dv[2][c] + (gx.z * lx + gy.z * ly + gz.z * lz);
            let mut twist = 0.0;
            if ROT {
                let di = self.ri[c] - 0.5 * overlap;
                let dj = self.rj[c] - 0.5 * overlap;
                let (wix, wiy, wiz) = (self.wi[0][c], self.wi[1][c], self.wi[2][c]);
                let (wjx, wjy, wjz) = (self.wj[0][c], self.wj[1][c], self.wj[2][c]);
                let (sx, sy, sz) = (
                    wix * di + wjx * dj,
                    wiy * di + wjy * dj,
                    wiz * di + wjz * dj,
                );
                // (ω_i d_i + ω_j d_j) × n
                vx -= sy * nz - ny * sz;
                vy -= sz * nx - nz * sx;
                vz -= sx * ny - nx * sy;
                let spin_n = (wix + wjx) * nx + (wiy + wjy) * ny + (wiz + wjz) * nz;
                twist = 0.5 * spin_n * dt;
            }
            let vn = vx * nx + vy * ny + vz * nz;
            lanes.n[0][c] = nx;
            lanes.n[1][c] = ny;
            lanes.n[2][c] = nz;
            lanes.overlap[c] = overlap;
            lanes.vn[c] = vn;
            lanes.du[0][c] = (vx - nx * vn) * dt;
            lanes.du[1][c] = (vy - ny * vn) * dt;
            lanes.du[2][c] = (vz - nz * vn) * dt;
            lanes.twist[c] = twist;
        }
    }
}

/// Contact forces of all listed pairs, in blocks of [`BLOCK`] pairs and four stages per block:
/// distances (touching pairs listed, the others reset), kinematics, the law, and the sums. The
/// touching contacts of a block are held lane by lane (structures of arrays, [`Lanes`]), so that
/// the kinematics, laws that override [`Law::force_lanes`] and the forces work on several contacts
/// per instruction. Each contact sees the same operations in the same order as in a single loop,
/// and the sums run in pair order, so the results do not depend on the blocking.
#[allow(clippy::too_many_arguments)]
fn pair_forces<L: Law>(
    law: &L,
    hist: &mut [L::History],
    out: &mut [PairOut],
    touched: &mut [bool],
    pairs: &[Pair],
    consts: &[PairConst],
    p: &Particles,
    cell: &Cell,
    dt: f64,
    rotation: bool,
) -> PairSums {
    let h = cell.h;
    let lg = cell.l;
    let chunks: Vec<PairSums> = pairs
        .par_chunks(CHUNK)
        .zip(hist.par_chunks_mut(CHUNK))
        .zip(out.par_chunks_mut(CHUNK))
        .zip(consts.par_chunks(CHUNK))
        .zip(touched.par_chunks_mut(CHUNK))
        // At most four chunks per task, so that a thread that runs out of work can take over
        // part of what is left (5 % faster on 2 threads than rayon's default splitting).
        .with_max_len(4)
        // The block scratch is made once per thread: every stage writes the lanes it reads, so
        // nothing passes from one block to the next.
        .map(|((((pairs, hist), out), consts), touched)| {
            BLOCKS.with_borrow_mut(|b| {
                let mut s = PairSums::default();
                let Blocks {
                    g,
                    apart,
                    lanes,
                    res,
                    fm,
                } = &mut **b;
                for b0 in (0..pairs.len()).step_by(BLOCK) {
                    let b1 = (b0 + BLOCK).min(pairs.len());
                    // 1: branch vectors; touching pairs are listed (without branches), those that
                    // touched at the last step reset. A non-finite distance counts as touching, so
                    // that it is reported.
                    let (mut m, mut a) = (0, 0);
                    for (q, pair) in pairs[b0..b1].iter().enumerate() {
                        let (i, j) = (pair.i as usize, pair.j as usize);
                        // Most pairs are inside the cell: skip the image shift for them.
                        let mut l = p.pos[j] - p.pos[i];
                        if pair.k != [0; 3] {
                            l += h * pair.image().as_dvec3();
                        }
                        let (ri, rj) = (p.radius[i], p.radius[j]);
                        let rs = ri + rj;
                        let d2 = l.length_squared();
                        let sep = d2 >= rs * rs;
                        g.l[0][m] = l.x;
                        g.l[1][m] = l.y;
                        g.l[2][m] = l.z;
                        g.dist[m] = d2;
                        g.sum_r[m] = rs;
                        g.ri[m] = ri;
                        g.rj[m] = rj;
                        g.pair[m] = b0 + q;
                        apart[a] = q as u16;
                        m += !sep as usize;
                        a += (sep & touched[b0 + q]) as usize;
                        touched[b0 + q] = !sep;
                    }
                    for &q in &apart[..a] {
                        let q = b0 + q as usize;
                        hist[q] = L::History::default();
                        out[q] = PairOut::default();
                    }
                    // 2: the normal, overlap and relative motion at the contact point.
                    g.gather(m, pairs, p, rotation);
                    lanes.len = m;
                    if rotation {
                        g.kinematics::<true>(lanes, &lg, dt);
                    } else {
                        g.kinematics::<false>(lanes, &lg, dt);
                    }
                    // 3: the law.
                    law.force_lanes(lanes, dt, &g.pair, consts, hist, res);
                    // 4: forces, torque factors and force magnitudes lane by lane; then out, and
                    // the sums in pair order.
                    fm.compute(lanes, res);
                    for c in 0..m {
                        let q = g.pair[c];
                        let f = DVec3::new(fm.f[0][c], fm.f[1][c], fm.f[2][c]);
                        if !fm.finite[c] {
                            s.bad = s.bad.or(Some((pairs[q].i, pairs[q].j)));
                        }
                        out[q] = PairOut {
                            f,
                            m: DVec3::new(fm.m[0][c], fm.m[1][c], fm.m[2][c]),
                            half_overlap: 0.5 * lanes.overlap[c],
                        };
                        let l = DVec3::new(g.l[0][c], g.l[1][c], g.l[2][c]);
                        s.stress += outer(f, l);
                        s.fsum += fm.len[c];
                        s.contacts += 1;
                        s.sliding += res.sliding[c] as usize;
                        s.friction += res.friction_work[c];
                        s.viscous += res.viscous_work[c];
                    }
                }
                s
            })
        })
        .collect();
    chunks.iter().fold(PairSums::default(), |a, b| a.add(b))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::lcg;

    #[test]
    fn lane_kinematics_equal_the_vector_formulas() {
        // The lanes must give, bit for bit, what glam's vector code gives contact by contact.
        let mut seed = 3u64;
        let mut r = || lcg(&mut seed);
        for trial in 0..200 {
            let lg = DMat3::from_cols_array(&std::array::from_fn(|_| 10.0 * r()));
            let dt = 1e-7 * (1.0 + r());
            let m = 1 + trial % BLOCK;
            let mut g = Gather::default();
            let mut lanes = Lanes {
                len: m,
                ..Lanes::default()
            };
            let mut input = Vec::new();
            for c in 0..m {
                let l = DVec3::new(r(), r(), r()) * 2.5e-3;
                let (ri, rj) = (5e-4 * (1.5 + r()), 7.5e-4 * (1.5 + r()));
                let dv = DVec3::new(r(), r(), r()) * 1e-2;
                let (wi, wj) = (DVec3::new(r(), r(), r()), DVec3::new(r(), r(), r()) * 30.0);
                for a in 0..3 {
                    g.l[a][c] = l[a];
                    g.dv[a][c] = dv[a];
                    g.wi[a][c] = wi[a];
                    g.wj[a][c] = wj[a];
                }
                g.dist[c] = l.length_squared();
                g.sum_r[c] = l.length() * (1.0 + 1e-3 * r());
                g.ri[c] = ri;
                g.rj[c] = rj;
                input.push((l, g.sum_r[c], ri, rj, dv, wi, wj));
            }
            let rot = trial % 2 == 0;
            if rot {
                g.kinematics::<true>(&mut lanes, &lg, dt);
            } else {
                g.kinematics::<false>(&mut lanes, &lg, dt);
            }
            for (c, &(l, sum_r, ri, rj, dv, wi, wj)) in input.iter().enumerate() {
                let d = l.length_squared().sqrt();
                let n = l * (1.0 / d);
                let overlap = sum_r - d;
                let (di, dj) = (ri - 0.5 * overlap, rj - 0.5 * overlap);
                let mut vrel = dv + lg * l;
                let mut twist = 0.0;
                if rot {
                    vrel -= (wi * di + wj * dj).cross(n);
                    twist = 0.5 * (wi + wj).dot(n) * dt;
                }
                let vn = vrel.dot(n);
                let du = (vrel - n * vn) * dt;
                let k = lanes.kinematics(c, dt);
                let got = [k.normal, k.du_t].map(|v| v.to_array().map(f64::to_bits));
                let want = [n, du].map(|v| v.to_array().map(f64::to_bits));
                assert_eq!(got, want, "trial {trial}, lane {c}");
                assert_eq!(k.overlap.to_bits(), overlap.to_bits());
                assert_eq!((-k.overlap_rate).to_bits(), vn.to_bits());
                assert_eq!(lanes.twist[c].to_bits(), twist.to_bits());
            }
        }
    }
}
