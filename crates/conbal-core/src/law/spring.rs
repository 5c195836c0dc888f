//! The one-yield-surface laws `linear`, `linear-pressure` and `hertz-mindlin`: a normal model, an
//! elastic tangential spring rotated with the contact and capped by Coulomb's |T| ≤ μN, and an
//! optional viscous dashpot on the normal motion (the report's simplified model for
//! `hertz-mindlin`). The lane-by-lane `hertz-mindlin` kernel is in `spring_lanes.rs`.

use super::{
    force_each, rotate_tangent, Kinematics, LaneOut, Lanes, Law, LawOut, PairConst, Stiffness,
    BLOCK,
};
use crate::material::Material;
use glam::DVec3;
use serde::{Deserialize, Serialize};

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

    fn needs_mass(&self) -> bool {
        self.viscous_damping > 0.0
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

    fn tangential_force(&self, _c: &PairConst, h: &SpringHistory, _n: DVec3) -> DVec3 {
        h.ft
    }

    #[inline(always)]
    fn force_lanes(
        &self,
        k: &Lanes,
        dt: f64,
        pair: &[usize; BLOCK],
        hist: &mut [SpringHistory],
        out: &mut LaneOut,
    ) {
        match (self.normal, self.tangential, self.viscous_damping > 0.0) {
            (NormalModel::Hertz { e_star }, TangentialModel::Mindlin { g_star }, false) => {
                self.hertz_mindlin_lanes::<false>(e_star, g_star, k, dt, pair, hist, out)
            }
            (NormalModel::Hertz { e_star }, TangentialModel::Mindlin { g_star }, true) => {
                self.hertz_mindlin_lanes::<true>(e_star, g_star, k, dt, pair, hist, out)
            }
            _ => force_each(self, k, dt, pair, hist, out),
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
