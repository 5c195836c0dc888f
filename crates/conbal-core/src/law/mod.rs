//! Contact laws (step 5 of the flow): pure kernels that map a contact's kinematics and its own
//! typed history to a force.
//!
//! A law is composed of one model per slot — normal, tangential, damping, and the rolling slot of
//! [`rolling`] — chosen by enums, so the enums are the registry (the names users see are in
//! [`LawName`]). Every kernel also reports the
//! energy it stores and dissipates, so runs can check work in = stored + dissipated.
//!
//! Sign conventions: `n` is the unit normal from particle i to particle j; the kernel returns the
//! force **on j** (the force on i is its opposite); a positive normal force is compressive.
//!
//! A world holds its law and the histories of its listed pairs as one value, [`ContactLaw`], so a
//! law can never be paired with another law's histories; [`with_law!`] is the one place that
//! dispatches on it.

pub mod mindlin_deresiewicz;
pub mod rolling;
pub mod spring;
mod spring_lanes;
#[cfg(test)]
mod tests;

pub use mindlin_deresiewicz::{MdHistory, MdLaw};
pub use rolling::{Moments, Resistance, Rolled, Rolling};
pub use spring::{hertz_mindlin, NormalModel, SpringHistory, SpringLaw, TangentialModel};

use crate::material::r_star;
use crate::simd::prefetch_value;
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
    /// Rolling inertia I_r = 1 / (1/(I_1 + m_1 r_1²) + 1/(I_2 + m_2 r_2²)) of two solid spheres
    /// (kg m²), for rolling damping (Ai et al. 2011, eq. 19).
    pub i_roll: f64,
}

impl PairConst {
    /// Constants of a pair from radii and masses.
    pub fn new(r1: f64, r2: f64, m1: f64, m2: f64) -> PairConst {
        let r_star = r_star(r1, r2);
        PairConst {
            r_star,
            m_star: m1 * m2 / (m1 + m2),
            inv_r_star: 1.0 / r_star,
            i_roll: rolling_inertia(r1, r2, m1, m2),
        }
    }
}

/// Rolling inertia of two solid spheres of radii `r1`, `r2` (m) and masses `m1`, `m2` (kg), each
/// turning about the contact point: I + m r² = 1.4 m r² (kg m²).
#[inline(always)]
pub fn rolling_inertia(r1: f64, r2: f64, m1: f64, m2: f64) -> f64 {
    let (a, b) = (1.4 * m1 * r1 * r1, 1.4 * m2 * r2 * r2);
    a * b / (a + b)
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
    /// Relative rotation of j from i in the step, (ω_j − ω_i) dt (rad); zero unless the law has
    /// moments ([`Law::MOMENTS`]) and particles rotate.
    pub dw: DVec3,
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
    /// Energy dissipated by viscous contact damping this step (J), rolling dashpot included.
    pub viscous_work: f64,
    /// Moment on j from rolling and twisting resistance (N m); zero for laws without moments.
    pub moment: DVec3,
    /// Energy dissipated by rolling and twisting slip this step (J).
    pub rolling_work: f64,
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
    /// Relative rotation of j from i in this step (rad), by component; only for laws with
    /// moments.
    pub dw: [[f64; BLOCK]; 3],
    /// Rolling inertia (kg m², [`rolling_inertia`]); 0 unless the law asks for masses.
    pub i_roll: [f64; BLOCK],
    /// Effective radius R* = r_i r_j / (r_i + r_j) (m), from the radii the force loop reads
    /// anyway (recomputed each step rather than streamed from a per-pair array).
    pub r_star: [f64; BLOCK],
    /// Effective mass m* = m_i m_j / (m_i + m_j) (kg); 0 unless the law asks for it
    /// ([`Law::needs_mass`]).
    pub m_star: [f64; BLOCK],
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
            dw: [[0.0; BLOCK]; 3],
            i_roll: [0.0; BLOCK],
            r_star: [0.0; BLOCK],
            m_star: [0.0; BLOCK],
        }
    }
}

impl Lanes {
    /// The unit normal of lane `c`.
    #[inline(always)]
    pub fn normal(&self, c: usize) -> DVec3 {
        DVec3::new(self.n[0][c], self.n[1][c], self.n[2][c])
    }
    /// The [`PairConst`] of lane `c`: the numbers of [`PairConst::new`], bit for bit.
    #[inline(always)]
    pub fn consts(&self, c: usize) -> PairConst {
        PairConst {
            r_star: self.r_star[c],
            m_star: self.m_star[c],
            inv_r_star: 1.0 / self.r_star[c],
            i_roll: self.i_roll[c],
        }
    }
    /// The [`Kinematics`] of lane `c` with time step `dt` (s).
    #[inline(always)]
    pub fn kinematics(&self, c: usize, dt: f64) -> Kinematics {
        Kinematics {
            overlap: self.overlap[c],
            overlap_rate: -self.vn[c],
            du_t: DVec3::new(self.du[0][c], self.du[1][c], self.du[2][c]),
            normal: self.normal(c),
            dw: DVec3::new(self.dw[0][c], self.dw[1][c], self.dw[2][c]),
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
    /// Moment on j (N m), by component; written only by laws with moments.
    pub moment: [[f64; BLOCK]; 3],
    /// Energy dissipated by rolling and twisting slip this step (J); laws with moments only.
    pub rolling_work: [f64; BLOCK],
}

impl Default for LaneOut {
    fn default() -> LaneOut {
        LaneOut {
            fn_total: [0.0; BLOCK],
            ft: [[0.0; BLOCK]; 3],
            sliding: [false; BLOCK],
            friction_work: [0.0; BLOCK],
            viscous_work: [0.0; BLOCK],
            moment: [[0.0; BLOCK]; 3],
            rolling_work: [0.0; BLOCK],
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
        self.moment[0][c] = r.moment.x;
        self.moment[1][c] = r.moment.y;
        self.moment[2][c] = r.moment.z;
        self.rolling_work[c] = r.rolling_work;
    }
}

/// Rotates and updates the contacts of a block one at a time ([`Law::rotate`], then
/// [`Law::force`]), prefetching the history four contacts ahead: the default of
/// [`Law::force_lanes`]. Lane c is the pair `pair[c]` of `hist`.
#[inline(always)]
pub fn force_each<L: Law + ?Sized>(
    law: &L,
    k: &Lanes,
    dt: f64,
    pair: &[usize; BLOCK],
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
        let r = law.force(&k.consts(c), &k.kinematics(c, dt), h);
        out.set(c, &r);
    }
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
    /// Whether the law puts moments on the spheres (rolling resistance): the force loop then
    /// gathers the relative rotation and keeps a moment per pair.
    const MOMENTS: bool = false;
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
    /// Whether [`Law::force`] reads the effective mass m* (viscous damping): the force loop
    /// gathers the particles' masses only then, which spares a random read per contact.
    fn needs_mass(&self) -> bool;
    /// Hints the processor to load the parts of `h` the next `force` call will read (a history
    /// that lives outside the history array); a no-op unless a law overrides it.
    #[inline]
    fn prefetch(&self, _h: &Self::History) {}
    /// Tangential force on j currently stored (N), for statistics; `n` is the current normal.
    fn tangential_force(&self, c: &PairConst, h: &Self::History, n: DVec3) -> DVec3;
    /// [`Law::rotate`] and [`Law::force`] for the contacts of a block (lane c is the pair
    /// `pair[c]` of `hist`). A law may override it to work on several contacts per
    /// instruction, but must give the numbers of the contact-by-contact default bit for bit.
    #[inline(always)]
    fn force_lanes(
        &self,
        k: &Lanes,
        dt: f64,
        pair: &[usize; BLOCK],
        hist: &mut [Self::History],
        out: &mut LaneOut,
    ) {
        force_each(self, k, dt, pair, hist, out);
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

/// The law names users write in scenarios (docs/physics.md, "The contact laws").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LawName {
    /// TRUBAL's original: constant k_n, k_t, Coulomb slip.
    Linear,
    /// Zhang & Cundall 1986: linear stiffnesses that grow with the normal force.
    LinearPressure,
    /// The report's simplified model: Hertz normal, incremental Mindlin 8G*a, one yield surface.
    HertzMindlin,
    /// The report's CONTACT: full Mindlin–Deresiewicz history (see [`mindlin_deresiewicz`]).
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

/// The contact law of a world, as configured: one enum, the registry of laws.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum LawSpec {
    /// `linear`, `linear-pressure`, `hertz-mindlin`.
    Spring(SpringLaw),
    /// `mindlin-deresiewicz`.
    Md(MdLaw),
    /// A spring law with rolling and twisting resistance.
    SpringRolling(Rolling<SpringLaw>),
    /// `mindlin-deresiewicz` with rolling and twisting resistance.
    MdRolling(Rolling<MdLaw>),
}

impl LawSpec {
    /// Friction coefficient of the law.
    pub fn friction(&self) -> f64 {
        match self {
            LawSpec::Spring(l) => l.friction,
            LawSpec::Md(l) => l.friction,
            LawSpec::SpringRolling(l) => l.base.friction,
            LawSpec::MdRolling(l) => l.base.friction,
        }
    }
    /// Sets the friction coefficient.
    pub fn set_friction(&mut self, mu: f64) {
        match self {
            LawSpec::Spring(l) => l.friction = mu,
            LawSpec::Md(l) => l.friction = mu,
            LawSpec::SpringRolling(l) => l.base.friction = mu,
            LawSpec::MdRolling(l) => l.base.friction = mu,
        }
    }
    /// The rolling slot, if the law has one.
    pub fn resistance(&self) -> Option<Resistance> {
        match self {
            LawSpec::Spring(_) | LawSpec::Md(_) => None,
            LawSpec::SpringRolling(l) => Some(l.resistance),
            LawSpec::MdRolling(l) => Some(l.resistance),
        }
    }
    /// The same law with rolling slot `r` (`None`, or a slot that is off, removes it).
    pub fn with_resistance(self, r: Option<Resistance>) -> LawSpec {
        ContactLaw::new(self).with_resistance(r).spec()
    }
}

/// A contact law with the histories of the listed pairs (parallel to the pair list), typed per
/// law: the pairing of a law with its own history type is the only one that can be written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum ContactLaw {
    /// A spring law and its histories.
    Spring {
        /// The law.
        law: SpringLaw,
        /// One history per listed pair.
        hist: Vec<SpringHistory>,
    },
    /// The `mindlin-deresiewicz` law and its histories.
    Md {
        /// The law.
        law: MdLaw,
        /// One history per listed pair.
        hist: Vec<MdHistory>,
    },
    /// A spring law with rolling resistance and its histories.
    SpringRolling {
        /// The law.
        law: Rolling<SpringLaw>,
        /// One history per listed pair.
        hist: Vec<Rolled<SpringHistory>>,
    },
    /// The `mindlin-deresiewicz` law with rolling resistance and its histories.
    MdRolling {
        /// The law.
        law: Rolling<MdLaw>,
        /// One history per listed pair.
        hist: Vec<Rolled<MdHistory>>,
    },
}

/// Evaluates `$body` with `$law` bound to the law (`&L` or `&mut L`, as `$model` is borrowed) and
/// `$hist` to its histories, whichever law `$model` (a [`ContactLaw`]) holds; `$body` is compiled
/// once per law, so it may call generic code over [`Law`].
macro_rules! with_law {
    ($model:expr, |$law:ident, $hist:ident| $body:expr) => {
        match $model {
            $crate::law::ContactLaw::Spring {
                law: $law,
                hist: $hist,
            } => $body,
            $crate::law::ContactLaw::Md {
                law: $law,
                hist: $hist,
            } => $body,
            $crate::law::ContactLaw::SpringRolling {
                law: $law,
                hist: $hist,
            } => $body,
            $crate::law::ContactLaw::MdRolling {
                law: $law,
                hist: $hist,
            } => $body,
        }
    };
}
pub(crate) use with_law;

impl ContactLaw {
    /// The law of `spec` with no pairs.
    pub fn new(spec: LawSpec) -> ContactLaw {
        match spec {
            LawSpec::Spring(law) => ContactLaw::Spring {
                law,
                hist: Vec::new(),
            },
            LawSpec::Md(law) => ContactLaw::Md {
                law,
                hist: Vec::new(),
            },
            LawSpec::SpringRolling(law) => ContactLaw::SpringRolling {
                law,
                hist: Vec::new(),
            },
            LawSpec::MdRolling(law) => ContactLaw::MdRolling {
                law,
                hist: Vec::new(),
            },
        }
    }

    /// The law, without its histories.
    pub fn spec(&self) -> LawSpec {
        match self {
            ContactLaw::Spring { law, .. } => LawSpec::Spring(*law),
            ContactLaw::Md { law, .. } => LawSpec::Md(*law),
            ContactLaw::SpringRolling { law, .. } => LawSpec::SpringRolling(*law),
            ContactLaw::MdRolling { law, .. } => LawSpec::MdRolling(*law),
        }
    }

    /// Friction coefficient of the law.
    pub fn friction(&self) -> f64 {
        with_law!(self, |law, _h| law.friction())
    }

    /// Sets the friction coefficient (compaction lowers it, and restores it after).
    pub fn set_friction(&mut self, mu: f64) {
        match self {
            ContactLaw::Spring { law, .. } => law.friction = mu,
            ContactLaw::Md { law, .. } => law.friction = mu,
            ContactLaw::SpringRolling { law, .. } => law.base.friction = mu,
            ContactLaw::MdRolling { law, .. } => law.base.friction = mu,
        }
    }

    /// The law with copies of the histories at `keep` (in that order): the histories of a part
    /// of the pair list.
    pub fn pick(&self, keep: &[usize]) -> ContactLaw {
        match self {
            ContactLaw::Spring { law, hist } => ContactLaw::Spring {
                law: *law,
                hist: keep.iter().map(|&q| hist[q]).collect(),
            },
            ContactLaw::Md { law, hist } => ContactLaw::Md {
                law: *law,
                hist: keep.iter().map(|&q| hist[q].clone()).collect(),
            },
            ContactLaw::SpringRolling { law, hist } => ContactLaw::SpringRolling {
                law: *law,
                hist: keep.iter().map(|&q| hist[q]).collect(),
            },
            ContactLaw::MdRolling { law, hist } => ContactLaw::MdRolling {
                law: *law,
                hist: keep.iter().map(|&q| hist[q].clone()).collect(),
            },
        }
    }

    /// The same law and histories with rolling slot `r` (`None`, or a slot that is off, removes
    /// it): a history gains zero moments, or loses its moments, so that a prepared packing can be
    /// loaded with or without rolling resistance.
    pub fn with_resistance(self, r: Option<Resistance>) -> ContactLaw {
        fn add<H>(h: H) -> Rolled<H> {
            Rolled {
                base: h,
                moments: Moments::default(),
            }
        }
        match (self, r.filter(Resistance::is_on)) {
            (ContactLaw::Spring { law, hist }, Some(resistance)) => ContactLaw::SpringRolling {
                law: Rolling {
                    base: law,
                    resistance,
                },
                hist: hist.into_iter().map(add).collect(),
            },
            (ContactLaw::Md { law, hist }, Some(resistance)) => ContactLaw::MdRolling {
                law: Rolling {
                    base: law,
                    resistance,
                },
                hist: hist.into_iter().map(add).collect(),
            },
            (ContactLaw::SpringRolling { law, hist }, Some(resistance)) => {
                ContactLaw::SpringRolling {
                    law: Rolling { resistance, ..law },
                    hist,
                }
            }
            (ContactLaw::MdRolling { law, hist }, Some(resistance)) => ContactLaw::MdRolling {
                law: Rolling { resistance, ..law },
                hist,
            },
            (ContactLaw::SpringRolling { law, hist }, None) => ContactLaw::Spring {
                law: law.base,
                hist: hist.into_iter().map(|h| h.base).collect(),
            },
            (ContactLaw::MdRolling { law, hist }, None) => ContactLaw::Md {
                law: law.base,
                hist: hist.into_iter().map(|h| h.base).collect(),
            },
            (other, None) => other,
        }
    }

    /// Number of histories (one per listed pair).
    pub fn len(&self) -> usize {
        with_law!(self, |_l, hist| hist.len())
    }

    /// Whether there are no histories.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}
