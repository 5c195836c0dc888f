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
}
