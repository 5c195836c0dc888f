//! Contact laws (step 5 of the flow): pure kernels that map a contact's kinematics and its own
//! typed history to a force.
//!
//! A law is composed of one model per slot — normal, tangential, damping — chosen by enums, so the
//! enums are the registry (the names users see are in [`LawName`]). Every kernel also reports the
//! energy it stores and dissipates, so runs can check work in = stored + dissipated.
//!
//! Sign conventions: `n` is the unit normal from particle i to particle j; the kernel returns the
//! force **on j** (the force on i is its opposite); a positive normal force is compressive.

use crate::material::{r_star, Material};
use glam::DVec3;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// Per-pair constants a kernel needs, computed from the two particles (once per neighbour-list
/// rebuild, so the force loop does no divisions for them).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PairConst {
    /// Effective radius R* (m).
    pub r_star: f64,
    /// Effective mass m* = m1 m2 / (m1 + m2) (kg), for viscous damping.
    pub m_star: f64,
    /// 1/R* (1/m), to spare laws a division per contact and step.
    pub inv_r_star: f64,
}

impl PairConst {
    /// Constants of a pair from radii and masses.
    pub fn new(r1: f64, r2: f64, m1: f64, m2: f64) -> PairConst {
        let r_star = r_star(r1, r2);
        PairConst {
            r_star,
            m_star: m1 * m2 / (m1 + m2),
            inv_r_star: 1.0 / r_star,
        }
    }
}

/// Kinematics of one contact over one step.
#[derive(Clone, Copy, Debug)]
pub struct Kinematics {
    /// Overlap δ > 0 (m).
    pub overlap: f64,
    /// Rate of overlap dδ/dt (m/s), positive when approaching.
    pub overlap_rate: f64,
    /// Increment of tangential displacement of j relative to i at the contact point (m), ⊥ n.
    pub du_t: DVec3,
    /// Unit contact normal from i to j (for laws that keep a frame in the tangent plane).
    pub normal: DVec3,
    /// Time step (s).
    pub dt: f64,
}

/// What a kernel returns for one contact and step.
#[derive(Clone, Copy, Debug, Default)]
pub struct LawOut {
    /// Normal force magnitude including viscous damping (N), ≥ 0.
    pub fn_total: f64,
    /// Tangential force on j (N), ⊥ n.
    pub ft: DVec3,
    /// Whether the contact slides (|ft| = μ fn) this step.
    pub sliding: bool,
    /// Energy dissipated by friction this step (J).
    pub friction_work: f64,
    /// Energy dissipated by viscous contact damping this step (J).
    pub viscous_work: f64,
}

/// Contacts per block of the force loop: the kinematics and results of a block are held as
/// structures of arrays of this length (lane c = the c-th touching pair of the block).
pub const BLOCK: usize = 64;

/// Kinematics of the touching contacts of one block over one step, lane by lane (the fields of
/// [`Kinematics`], as arrays, so that laws can work on several contacts per instruction).
#[derive(Clone, Copy, Debug)]
pub struct Lanes {
    /// Contacts in use (lanes `0..len`).
    pub len: usize,
    /// Unit normal from i to j, by component.
    pub n: [[f64; BLOCK]; 3],
    /// Overlap δ > 0 (m).
    pub overlap: [f64; BLOCK],
    /// Normal relative velocity of j from i (m/s), positive when separating: −dδ/dt.
    pub vn: [f64; BLOCK],
    /// Increment of tangential displacement of j relative to i at the contact point (m), by
    /// component.
    pub du: [[f64; BLOCK]; 3],
    /// Rigid twist of the pair about the normal in this step (rad).
    pub twist: [f64; BLOCK],
}

impl Default for Lanes {
    fn default() -> Lanes {
        Lanes {
            len: 0,
            n: [[0.0; BLOCK]; 3],
            overlap: [0.0; BLOCK],
            vn: [0.0; BLOCK],
            du: [[0.0; BLOCK]; 3],
            twist: [0.0; BLOCK],
        }
    }
}

impl Lanes {
    /// The unit normal of lane `c`.
    #[inline(always)]
    pub fn normal(&self, c: usize) -> DVec3 {
        DVec3::new(self.n[0][c], self.n[1][c], self.n[2][c])
    }
    /// The [`Kinematics`] of lane `c` with time step `dt` (s).
    #[inline(always)]
    pub fn kinematics(&self, c: usize, dt: f64) -> Kinematics {
        Kinematics {
            overlap: self.overlap[c],
            overlap_rate: -self.vn[c],
            du_t: DVec3::new(self.du[0][c], self.du[1][c], self.du[2][c]),
            normal: self.normal(c),
            dt,
        }
    }
}

/// What a law returns for the contacts of one block, lane by lane (the fields of [`LawOut`]).
#[derive(Clone, Copy, Debug)]
pub struct LaneOut {
    /// Normal force magnitude including viscous damping (N).
    pub fn_total: [f64; BLOCK],
    /// Tangential force on j (N), by component.
    pub ft: [[f64; BLOCK]; 3],
    /// Whether the contact slides.
    pub sliding: [bool; BLOCK],
    /// Energy dissipated by friction this step (J).
    pub friction_work: [f64; BLOCK],
    /// Energy dissipated by viscous damping this step (J).
    pub viscous_work: [f64; BLOCK],
}

impl Default for LaneOut {
    fn default() -> LaneOut {
        LaneOut {
            fn_total: [0.0; BLOCK],
            ft: [[0.0; BLOCK]; 3],
            sliding: [false; BLOCK],
            friction_work: [0.0; BLOCK],
            viscous_work: [0.0; BLOCK],
        }
    }
}

impl LaneOut {
    /// Stores the result of lane `c`.
    #[inline(always)]
    pub fn set(&mut self, c: usize, r: &LawOut) {
        self.fn_total[c] = r.fn_total;
        self.ft[0][c] = r.ft.x;
        self.ft[1][c] = r.ft.y;
        self.ft[2][c] = r.ft.z;
        self.sliding[c] = r.sliding;
        self.friction_work[c] = r.friction_work;
        self.viscous_work[c] = r.viscous_work;
    }
}

/// Rotates and updates the contacts of a block one at a time ([`Law::rotate`], then
/// [`Law::force`]), prefetching the history four contacts ahead: the default of
/// [`Law::force_lanes`]. Lane c is the pair `pair[c]` of `consts` and `hist`.
#[inline(always)]
pub fn force_each<L: Law + ?Sized>(
    law: &L,
    k: &Lanes,
    dt: f64,
    pair: &[usize; BLOCK],
    consts: &[PairConst],
    hist: &mut [L::History],
    out: &mut LaneOut,
) {
    let m = k.len.min(BLOCK);
    for c in 0..m {
        // Two stages: the history itself eight contacts ahead, so that the law can read it four
        // contacts ahead to prefetch what it points to.
        if c + 8 < m {
            prefetch_value(&hist[pair[c + 8]]);
        }
        if c + 4 < m {
            law.prefetch(&hist[pair[c + 4]]);
        }
        let q = pair[c];
        let h = &mut hist[q];
        law.rotate(h, k.normal(c), k.twist[c]);
        let r = law.force(&consts[q], &k.kinematics(c, dt), h);
        out.set(c, &r);
    }
}

/// Prefetches the cache lines of one value into L1 (a hint: no effect on results): as many as the
/// type can span at its alignment, a number fixed at compile time.
#[inline(always)]
fn prefetch_value<T>(v: &T) {
    let misalign = 64 - std::mem::align_of::<T>().min(64);
    let lines = (std::mem::size_of::<T>() + misalign).div_ceil(64);
    prefetch_lines(v as *const T as *const u8, lines);
}

/// Prefetches into L1 the `lines` cache lines from the one holding `start` (a hint: never a fault,
/// whatever the address). A fixed count, not a byte range: a loop whose exit depends on the data
/// mispredicts, which cost 5-8 % of the 3D `mindlin-deresiewicz` benchmark.
#[inline(always)]
pub(crate) fn prefetch_lines(start: *const u8, lines: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        let first = start as usize & !63;
        for l in 0..lines {
            // SAFETY: prefetching never faults, whatever the address.
            unsafe { _mm_prefetch((first + 64 * l) as *const i8, _MM_HINT_T0) };
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (start, lines);
}

/// Current tangent stiffnesses of a contact (N/m), for time-step and servo estimates.
#[derive(Clone, Copy, Debug, Default)]
pub struct Stiffness {
    /// Normal stiffness dF_n/dδ.
    pub kn: f64,
    /// Tangential stiffness.
    pub kt: f64,
}

/// A contact law: a pure kernel over its own per-contact history type.
pub trait Law: Sync + Send {
    /// Per-contact history; `Default` is the state of a fresh contact.
    type History: Clone
        + Default
        + Send
        + Sync
        + PartialEq
        + std::fmt::Debug
        + Serialize
        + DeserializeOwned;
    /// Rotates the stored tangential quantities into the tangent plane of the new normal `n`,
    /// then by `twist` (rad) about `n` (see [`rotate_tangent`]).
    fn rotate(&self, h: &mut Self::History, n: DVec3, twist: f64);
    /// Force for this step; updates the history.
    fn force(&self, c: &PairConst, k: &Kinematics, h: &mut Self::History) -> LawOut;
    /// Elastic normal force (N) at overlap `overlap` (m), without viscous damping.
    fn normal_force(&self, c: &PairConst, overlap: f64, h: &Self::History) -> f64;
    /// Friction coefficient μ of the contact.
    fn friction(&self) -> f64;
    /// Re-expresses the history for the same contact seen from the other particle (i and j
    /// swapped, normal reversed): every stored tangential vector changes sign.
    fn mirror(&self, h: &mut Self::History);
    /// Current tangent stiffnesses at overlap `overlap`.
    fn stiffness(&self, c: &PairConst, overlap: f64, h: &Self::History) -> Stiffness;
    /// Elastic energy stored in the contact (J).
    fn elastic_energy(&self, c: &PairConst, overlap: f64, h: &Self::History) -> f64;
    /// Hints the processor to load the parts of `h` the next `force` call will read (a history
    /// that lives outside the history array); a no-op unless a law overrides it.
    #[inline]
    fn prefetch(&self, _h: &Self::History) {}
    /// Tangential force on j currently stored (N), for statistics; `n` is the current normal.
    fn tangential_force(&self, h: &Self::History, n: DVec3) -> DVec3;
    /// [`Law::rotate`] and [`Law::force`] for the contacts of a block (lane c is the pair
    /// `pair[c]` of `consts` and `hist`). A law may override it to work on several contacts per
    /// instruction, but must give the numbers of the contact-by-contact default bit for bit.
    #[inline(always)]
    fn force_lanes(
        &self,
        k: &Lanes,
        dt: f64,
        pair: &[usize; BLOCK],
        consts: &[PairConst],
        hist: &mut [Self::History],
        out: &mut LaneOut,
    ) {
        force_each(self, k, dt, pair, consts, hist, out);
    }
}

/// Rotates a stored tangential vector into the tangent plane of the new unit normal `n` and then
/// about `n` by `twist` (rad).
///
/// The projection removes the component along the new normal and restores the length, which is the
/// first-order rotation by the change of normal (LAMMPS `pair granular` history rotation; Yade
/// `ScGeom::rotate` "orthonormal_axis" step); the twist term is the rigid spin of the pair about the
/// normal, ½(ω_i + ω_j)·n dt (Yade `ScGeom::rotate` "twist_axis" step). Zero stays zero; a vector that
/// is (numerically) parallel to the new normal carries no tangential information and becomes zero.
#[inline(always)]
pub fn rotate_tangent(v: DVec3, n: DVec3, twist: f64) -> DVec3 {
    let len2 = v.length_squared();
    if len2 == 0.0 {
        return v;
    }
    let vn = n.dot(v);
    let p = v - n * vn;
    // Restore the length: factor 1/√(1 − x), x = (n·v)²/|v|² ≈ θ², θ the turn of the normal in
    // this step; for x < 1e-6 (always, in practice) by the series 1 + x/2 + 3x²/8, exact to
    // round-off there (next term 5x³/16 < 4e-19), which saves the square root.
    let vn2 = vn * vn;
    let x = vn2 / len2;
    let p = if x < 1e-6 {
        p * (1.0 + x * (0.5 + 0.375 * x))
    } else if x < 1.0 - 1e-12 {
        p * (1.0 / (1.0 - x)).sqrt()
    } else {
        return DVec3::ZERO;
    };
    if twist == 0.0 {
        return p;
    }
    // p ⊥ n: Rodrigues' formula reduces to p cos θ + (n × p) sin θ.
    let (s, c) = crate::math::sin_cos_small(twist);
    p * c + n.cross(p) * s
}

/// Normal-force model.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NormalModel {
    /// F = k δ with a constant stiffness (TRUBAL's original law).
    Linear {
        /// Normal stiffness k_n (N/m).
        stiffness: f64,
    },
    /// Incremental F with a stiffness that grows with the normal force,
    /// k_n = k0 (max(F, F_ref/1000) / F_ref)^(1/3) (in the spirit of Zhang & Cundall 1986).
    LinearPressure {
        /// Stiffness k0 at the reference force (N/m).
        stiffness: f64,
        /// Reference force F_ref (N).
        reference_force: f64,
    },
    /// Hertz: F = (4/3) E* √R* δ^{3/2}, k_n = 2 E* a, a = √(R* δ).
    Hertz {
        /// Effective modulus E* (Pa).
        e_star: f64,
    },
}

/// Tangential-force model.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TangentialModel {
    /// Constant stiffness k_t (N/m).
    Linear {
        /// Tangential stiffness (N/m).
        stiffness: f64,
    },
    /// k_t = ratio × current k_n.
    ScaledNormal {
        /// k_t / k_n.
        ratio: f64,
    },
    /// Incremental Mindlin no-slip stiffness k_t = 8 G* a, a = √(R* δ).
    Mindlin {
        /// Effective shear modulus G* (Pa).
        g_star: f64,
    },
}

/// The simple (one-yield-surface) laws: an elastic tangential spring rotated with the contact and
/// capped by Coulomb's |T| ≤ μ N; optional viscous damping of the normal motion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct SpringLaw {
    /// Normal slot.
    pub normal: NormalModel,
    /// Tangential slot.
    pub tangential: TangentialModel,
    /// Friction coefficient μ used at contacts.
    pub friction: f64,
    /// Viscous normal damping as a fraction of critical, c = 2 β √(m* k_n); 0 disables it.
    pub viscous_damping: f64,
}

/// History of a [`SpringLaw`] contact.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SpringHistory {
    /// Tangential elastic force on j (N).
    pub ft: DVec3,
    /// Normal elastic force (N); used by the incremental `linear-pressure` normal model.
    pub fn_el: f64,
}

impl SpringLaw {
    /// Contact radius a = √(R* δ) (m) if a slot needs it, else 0 (one square root per contact).
    #[inline]
    fn contact_radius(&self, c: &PairConst, overlap: f64) -> f64 {
        let hertz = matches!(self.normal, NormalModel::Hertz { .. });
        let mindlin = matches!(self.tangential, TangentialModel::Mindlin { .. });
        if hertz || mindlin {
            (c.r_star * overlap).sqrt()
        } else {
            0.0
        }
    }
    #[inline]
    fn kn(&self, a: f64, fn_el: f64) -> f64 {
        match self.normal {
            NormalModel::Linear { stiffness } => stiffness,
            NormalModel::LinearPressure {
                stiffness,
                reference_force,
            } => stiffness * (fn_el.max(reference_force * 1e-3) / reference_force).cbrt(),
            NormalModel::Hertz { e_star } => 2.0 * e_star * a,
        }
    }
    #[inline]
    fn kt(&self, a: f64, kn: f64) -> f64 {
        match self.tangential {
            TangentialModel::Linear { stiffness } => stiffness,
            TangentialModel::ScaledNormal { ratio } => ratio * kn,
            TangentialModel::Mindlin { g_star } => 8.0 * g_star * a,
        }
    }
}

impl Law for SpringLaw {
    type History = SpringHistory;

    #[inline(always)]
    fn rotate(&self, h: &mut SpringHistory, n: DVec3, twist: f64) {
        h.ft = rotate_tangent(h.ft, n, twist);
    }

    #[inline(always)]
    fn force(&self, c: &PairConst, k: &Kinematics, h: &mut SpringHistory) -> LawOut {
        let a = self.contact_radius(c, k.overlap);
        let (fn_el, kn) = match self.normal {
            NormalModel::Linear { stiffness } => (stiffness * k.overlap, stiffness),
            NormalModel::LinearPressure { .. } => {
                let kn = self.kn(a, h.fn_el);
                let f = (h.fn_el + kn * k.overlap_rate * k.dt).max(0.0);
                h.fn_el = f;
                (f, kn)
            }
            NormalModel::Hertz { e_star } => (4.0 / 3.0 * e_star * a * k.overlap, 2.0 * e_star * a),
        };
        let kt = self.kt(a, kn);
        let mut ft = h.ft - k.du_t * kt;
        let cap = self.friction * fn_el;
        let mut out = LawOut::default();
        let t2 = ft.length_squared();
        // Without branches (a third of the contacts slide, unpredictably): both outcomes are
        // computed and one is selected, which gives the same numbers as branching.
        let slide = t2 > cap * cap;
        let t = t2.sqrt();
        let scale = if t > 0.0 { cap / t } else { 0.0 };
        let work = if kt > 0.0 { cap * (t - cap) / kt } else { 0.0 };
        ft *= if slide { scale } else { 1.0 };
        out.friction_work = if slide { work } else { 0.0 };
        out.sliding = slide;
        h.ft = ft;
        out.ft = ft;
        let mut fn_total = fn_el;
        if self.viscous_damping > 0.0 {
            let fv = 2.0 * self.viscous_damping * (c.m_star * kn).sqrt() * k.overlap_rate;
            fn_total = (fn_el + fv).max(0.0);
            out.viscous_work = (fn_total - fn_el) * k.overlap_rate * k.dt;
        }
        out.fn_total = fn_total;
        out
    }

    fn normal_force(&self, c: &PairConst, overlap: f64, h: &SpringHistory) -> f64 {
        match self.normal {
            NormalModel::Linear { stiffness } => stiffness * overlap,
            NormalModel::LinearPressure { .. } => h.fn_el,
            NormalModel::Hertz { e_star } => {
                4.0 / 3.0 * e_star * (c.r_star * overlap).sqrt() * overlap
            }
        }
    }

    fn friction(&self) -> f64 {
        self.friction
    }

    fn mirror(&self, h: &mut SpringHistory) {
        h.ft = -h.ft;
    }

    fn stiffness(&self, c: &PairConst, overlap: f64, h: &SpringHistory) -> Stiffness {
        let kn = self.kn(self.contact_radius(c, overlap), h.fn_el);
        Stiffness {
            kn,
            kt: self.kt(self.contact_radius(c, overlap), kn),
        }
    }

    fn elastic_energy(&self, c: &PairConst, overlap: f64, h: &SpringHistory) -> f64 {
        let s = self.stiffness(c, overlap, h);
        let un = match self.normal {
            NormalModel::Linear { stiffness } => 0.5 * stiffness * overlap * overlap,
            // ∫F dδ with k ∝ F^{1/3}: (3/5) F² / k.
            NormalModel::LinearPressure { .. } => 0.6 * h.fn_el * h.fn_el / s.kn,
            // ∫ (4/3) E* √R* δ^{3/2} dδ = (2/5) F δ.
            NormalModel::Hertz { .. } => 0.4 * self.normal_force(c, overlap, h) * overlap,
        };
        let ut = if s.kt > 0.0 {
            0.5 * h.ft.length_squared() / s.kt
        } else {
            0.0
        };
        un + ut
    }

    fn tangential_force(&self, h: &SpringHistory, _n: DVec3) -> DVec3 {
        h.ft
    }

    #[inline(always)]
    fn force_lanes(
        &self,
        k: &Lanes,
        dt: f64,
        pair: &[usize; BLOCK],
        consts: &[PairConst],
        hist: &mut [SpringHistory],
        out: &mut LaneOut,
    ) {
        match (self.normal, self.tangential, self.viscous_damping > 0.0) {
            (NormalModel::Hertz { e_star }, TangentialModel::Mindlin { g_star }, false) => {
                self.hertz_mindlin_lanes::<false>(e_star, g_star, k, dt, pair, consts, hist, out)
            }
            (NormalModel::Hertz { e_star }, TangentialModel::Mindlin { g_star }, true) => {
                self.hertz_mindlin_lanes::<true>(e_star, g_star, k, dt, pair, consts, hist, out)
            }
            _ => force_each(self, k, dt, pair, consts, hist, out),
        }
    }
}

impl SpringLaw {
    /// `hertz-mindlin` ([`rotate_tangent`] and [`Law::force`]) lane by lane, without branches, so
    /// that the compiler works on several contacts per instruction: every lane sees the scalar
    /// code's operations in the scalar code's order, and the outcome of each of its branches is
    /// selected, which gives its numbers bit for bit. Twists of 1e-3 rad or more (which take the
    /// library sine and cosine) are redone one contact at a time.
    // Lane loops index several arrays by lane, which is the shape the vectorizer needs.
    #[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
    #[inline(always)]
    fn hertz_mindlin_lanes<const VISCOUS: bool>(
        &self,
        e_star: f64,
        g_star: f64,
        k: &Lanes,
        dt: f64,
        pair: &[usize; BLOCK],
        consts: &[PairConst],
        hist: &mut [SpringHistory],
        out: &mut LaneOut,
    ) {
        let m = k.len.min(BLOCK);
        // The inputs are gathered into the output arrays (no scratch to clear): the stored
        // tangential force into `ft`, R* into `fn_total`, m* into `viscous_work`; each lane reads
        // its input before it writes its result.
        for c in 0..m {
            let q = pair[c];
            let ft = hist[q].ft;
            out.ft[0][c] = ft.x;
            out.ft[1][c] = ft.y;
            out.ft[2][c] = ft.z;
            out.fn_total[c] = consts[q].r_star;
            if VISCOUS {
                out.viscous_work[c] = consts[q].m_star;
            }
        }
        let ft = &mut out.ft;
        for c in 0..m {
            let (vx, vy, vz) = (ft[0][c], ft[1][c], ft[2][c]);
            let (nx, ny, nz) = (k.n[0][c], k.n[1][c], k.n[2][c]);
            // rotate_tangent, every branch computed.
            let len2 = vx * vx + vy * vy + vz * vz;
            let vn = nx * vx + ny * vy + nz * vz;
            let (px, py, pz) = (vx - nx * vn, vy - ny * vn, vz - nz * vn);
            let vn2 = vn * vn;
            let x = vn2 / len2;
            let series = 1.0 + x * (0.5 + 0.375 * x);
            let exact = (1.0 / (1.0 - x)).sqrt();
            let fac = if x < 1e-6 { series } else { exact };
            let keep = x < 1.0 - 1e-12;
            let (px, py, pz) = (px * fac, py * fac, pz * fac);
            let angle = k.twist[c];
            let t2 = angle * angle;
            let s = angle * (1.0 - t2 * (1.0 / 6.0) * (1.0 - t2 * (1.0 / 20.0)));
            let co = 1.0 - t2 * 0.5 * (1.0 - t2 * (1.0 / 12.0) * (1.0 - t2 * (1.0 / 30.0)));
            let (cx, cy, cz) = (ny * pz - py * nz, nz * px - pz * nx, nx * py - px * ny);
            let (tx, ty, tz) = (px * co + cx * s, py * co + cy * s, pz * co + cz * s);
            let twisted = angle != 0.0;
            let (rx, ry, rz) = if len2 == 0.0 {
                (vx, vy, vz)
            } else if !keep {
                (0.0, 0.0, 0.0)
            } else if twisted {
                (tx, ty, tz)
            } else {
                (px, py, pz)
            };
            ft[0][c] = rx;
            ft[1][c] = ry;
            ft[2][c] = rz;
        }
        for c in 0..m {
            let angle = k.twist[c];
            if angle.abs() >= 1e-3 || angle.is_nan() {
                let r = rotate_tangent(hist[pair[c]].ft, k.normal(c), angle);
                ft[0][c] = r.x;
                ft[1][c] = r.y;
                ft[2][c] = r.z;
            }
        }
        let mu = self.friction;
        let beta = self.viscous_damping;
        for c in 0..m {
            let overlap = k.overlap[c];
            let a = (out.fn_total[c] * overlap).sqrt();
            let fn_el = 4.0 / 3.0 * e_star * a * overlap;
            let kn = 2.0 * e_star * a;
            let kt = 8.0 * g_star * a;
            let mut fx = out.ft[0][c] - k.du[0][c] * kt;
            let mut fy = out.ft[1][c] - k.du[1][c] * kt;
            let mut fz = out.ft[2][c] - k.du[2][c] * kt;
            let cap = mu * fn_el;
            let t2 = fx * fx + fy * fy + fz * fz;
            let slide = t2 > cap * cap;
            let t = t2.sqrt();
            let scale = if t > 0.0 { cap / t } else { 0.0 };
            let work = if kt > 0.0 { cap * (t - cap) / kt } else { 0.0 };
            let f = if slide { scale } else { 1.0 };
            fx *= f;
            fy *= f;
            fz *= f;
            out.ft[0][c] = fx;
            out.ft[1][c] = fy;
            out.ft[2][c] = fz;
            out.sliding[c] = slide;
            out.friction_work[c] = if slide { work } else { 0.0 };
            let mut fn_total = fn_el;
            if VISCOUS {
                let rate = -k.vn[c];
                let fv = 2.0 * beta * (out.viscous_work[c] * kn).sqrt() * rate;
                fn_total = (fn_el + fv).max(0.0);
                out.viscous_work[c] = (fn_total - fn_el) * rate * dt;
            } else {
                out.viscous_work[c] = 0.0;
            }
            out.fn_total[c] = fn_total;
        }
        for c in 0..m {
            hist[pair[c]].ft = DVec3::new(out.ft[0][c], out.ft[1][c], out.ft[2][c]);
        }
    }
}

/// The law names users write in scenarios (physics.md, "The laws conbal offers").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LawName {
    /// TRUBAL's original: constant k_n, k_t, Coulomb slip.
    Linear,
    /// Zhang & Cundall 1986: linear stiffnesses that grow with the normal force.
    LinearPressure,
    /// The report's simplified model: Hertz normal, incremental Mindlin 8G*a, one yield surface.
    HertzMindlin,
    /// The report's CONTACT: full Mindlin–Deresiewicz history (see [`crate::md`]).
    MindlinDeresiewicz,
}

impl LawName {
    /// All names, for error messages.
    pub const ALL: [&'static str; 4] = [
        "linear",
        "linear-pressure",
        "hertz-mindlin",
        "mindlin-deresiewicz",
    ];

    /// Parses a user-facing name.
    pub fn parse(s: &str) -> Option<LawName> {
        match s {
            "linear" => Some(LawName::Linear),
            "linear-pressure" => Some(LawName::LinearPressure),
            "hertz-mindlin" => Some(LawName::HertzMindlin),
            "mindlin-deresiewicz" => Some(LawName::MindlinDeresiewicz),
            _ => None,
        }
    }
}

/// Builds the `hertz-mindlin` law of a material with friction `mu`.
pub fn hertz_mindlin(m: &Material, mu: f64, viscous_damping: f64) -> SpringLaw {
    SpringLaw {
        normal: NormalModel::Hertz { e_star: m.e_star() },
        tangential: TangentialModel::Mindlin { g_star: m.g_star() },
        friction: mu,
        viscous_damping,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::lcg;

    fn kin(overlap: f64, du: DVec3) -> Kinematics {
        Kinematics {
            overlap,
            overlap_rate: 0.0,
            du_t: du,
            normal: DVec3::X,
            dt: 1e-7,
        }
    }

    #[test]
    fn hertz_force_and_mindlin_stiffness_closed_form() {
        // Two glass spheres R = 1 mm: R* = 0.5 mm. δ = 1 µm.
        let m = Material::GLASS_BEADS;
        let law = hertz_mindlin(&m, 0.32, 0.0);
        let c = PairConst::new(1e-3, 1e-3, 1.0, 1.0);
        let d = 1e-6;
        let mut h = SpringHistory::default();
        let out = law.force(&c, &kin(d, DVec3::ZERO), &mut h);
        let e_star = 69e9 / (2.0 * (1.0 - 0.15f64 * 0.15));
        let n_ref = 4.0 / 3.0 * e_star * (0.5e-3f64).sqrt() * d.powf(1.5);
        assert!(
            (out.fn_total / n_ref - 1.0).abs() < 1e-12,
            "{} vs {}",
            out.fn_total,
            n_ref
        );
        // Tangential: a tiny increment gives T = 8 G* a du.
        let du = 1e-12;
        let out = law.force(&c, &kin(d, DVec3::new(0.0, du, 0.0)), &mut h);
        let g_star = 30e9 / (2.0 * (2.0 - 0.15));
        let a = (0.5e-3 * d).sqrt();
        assert!((out.ft.y / (-8.0 * g_star * a * du) - 1.0).abs() < 1e-12);
        // Coulomb cap: a large increment slides at μN.
        let out = law.force(&c, &kin(d, DVec3::new(0.0, 1e-6, 0.0)), &mut h);
        assert!(out.sliding);
        assert!((out.ft.length() / (0.32 * n_ref) - 1.0).abs() < 1e-12);
        assert!(out.friction_work > 0.0);
    }

    #[test]
    fn rotate_tangent_keeps_length_and_plane() {
        let v = DVec3::new(0.0, 2.0, 0.0);
        let n = DVec3::new(0.1, 1.0, 0.0).normalize();
        let w = rotate_tangent(v, DVec3::new(1.0, 0.1, 0.0).normalize(), 0.0);
        assert!((w.length() - 2.0).abs() < 1e-14);
        assert!(w.dot(DVec3::new(1.0, 0.1, 0.0)).abs() < 1e-14);
        // Twist by π/2 about x3 of a vector in the x1-x2 plane.
        let z = rotate_tangent(DVec3::X, DVec3::Z, std::f64::consts::FRAC_PI_2);
        assert!((z - DVec3::Y).length() < 1e-15);
        assert_eq!(rotate_tangent(DVec3::ZERO, n, 0.3), DVec3::ZERO);
    }

    #[test]
    fn hertz_mindlin_lanes_equal_the_contact_by_contact_law() {
        // The lane kernel must give the scalar kernel's numbers bit for bit, on every branch:
        // zero, tiny (underflowing), ordinary and nearly normal histories; no, small and large
        // twists (the last take the library sine); sticking and sliding; with and without
        // viscous damping.
        let mut seed = 7u64;
        for trial in 0..400 {
            let viscous = if trial % 2 == 0 { 0.0 } else { 0.05 };
            let law = hertz_mindlin(&Material::GLASS_BEADS, 0.32, viscous);
            let m = 1 + (trial * 7) % BLOCK;
            let mut k = Lanes {
                len: m,
                ..Lanes::default()
            };
            let mut pair = [0usize; BLOCK];
            let mut hist = vec![SpringHistory::default(); BLOCK + 3];
            let consts: Vec<PairConst> = (0..BLOCK + 3)
                .map(|q| PairConst::new(5e-4 + 1e-6 * q as f64, 7.5e-4, 1e-6, 2e-6))
                .collect();
            for c in 0..m {
                let n = DVec3::new(lcg(&mut seed), lcg(&mut seed), lcg(&mut seed)).normalize();
                let t = n.any_orthonormal_vector();
                pair[c] = (c * 5 + trial) % (BLOCK + 3);
                // (n·f)²/|f|²: ≈ 1 − 1e-14 (dropped), ≈ 1 − 1e-11 (kept), ≈ 0.08 (the square
                // root), below 1e-6 (the series).
                let ft = match c % 8 {
                    0 => DVec3::ZERO,
                    1 => t * 1e-170,
                    2 => n * 0.01 + t * 1e-9,
                    3 => n * 0.01 + t * 3.2e-8,
                    4 => (t + n * 0.3) * 0.01,
                    _ => (t + n * 1e-4 * lcg(&mut seed)) * 0.02 * lcg(&mut seed),
                };
                hist[pair[c]] = SpringHistory { ft, fn_el: 0.0 };
                for (a, v) in n.to_array().into_iter().enumerate() {
                    k.n[a][c] = v;
                }
                k.overlap[c] = 1e-6 * (0.6 + lcg(&mut seed));
                k.vn[c] = 1e-3 * lcg(&mut seed);
                let du = t.cross(n) * (1e-8 * lcg(&mut seed)) + t * (1e-9 * lcg(&mut seed));
                for (a, v) in du.to_array().into_iter().enumerate() {
                    k.du[a][c] = v;
                }
                k.twist[c] = match c % 4 {
                    0 => 0.0,
                    1 => 1e-5 * lcg(&mut seed),
                    2 => 0.05 * lcg(&mut seed),
                    _ => 1.99e-3 * lcg(&mut seed),
                };
            }
            let (mut ha, mut hb) = (hist.clone(), hist);
            let (mut oa, mut ob) = (LaneOut::default(), LaneOut::default());
            force_each(&law, &k, 1e-7, &pair, &consts, &mut ha, &mut oa);
            law.force_lanes(&k, 1e-7, &pair, &consts, &mut hb, &mut ob);
            let bits = |h: &[SpringHistory]| {
                h.iter()
                    .flat_map(|h| h.ft.to_array().map(f64::to_bits))
                    .collect::<Vec<_>>()
            };
            assert_eq!(bits(&ha), bits(&hb), "trial {trial}: histories");
            for c in 0..m {
                let lane = |o: &LaneOut| {
                    [
                        o.fn_total[c],
                        o.ft[0][c],
                        o.ft[1][c],
                        o.ft[2][c],
                        o.friction_work[c],
                        o.viscous_work[c],
                    ]
                    .map(f64::to_bits)
                };
                assert_eq!(lane(&oa), lane(&ob), "trial {trial}, lane {c}");
                assert_eq!(oa.sliding[c], ob.sliding[c], "trial {trial}, lane {c}");
            }
        }
    }
}
