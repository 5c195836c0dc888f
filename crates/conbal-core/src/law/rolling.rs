//! Rolling and twisting resistance (the rolling slot of a law): a moment at each contact that
//! opposes the relative rotation of the two spheres, the standard stand-in for grain angularity.
//!
//! **Rolling** — Ai, Chen, Rotter & Ooi (2011, Powder Technology 206, 269–282), model "type C",
//! elastic–plastic spring–dashpot: the relative rolling rotation increment Δθ_r is the tangential
//! part of (ω_j − ω_i) Δt; the spring moment on j is updated incrementally, M_r ← M_r − k_r Δθ_r
//! (their eq. 13), with k_r = β_r k_n μ_r² R*² (eq. 16, β_r = 2.25 in 3D after Iwashita & Oda
//! 1998) and k_n the normal law's current tangent stiffness, and capped at |M_r| ≤ μ_r R* N
//! (eq. 14); an optional viscous moment −C_r θ̇_r, C_r = 2 η_r √(I_r k_r) with
//! I_r = 1 / (1/(I_i + m_i r_i²) + 1/(I_j + m_j r_j²)) (eqs. 17–19), is switched off while the
//! spring moment is at its cap (their f = 0).
//!
//! **Twisting** — the same elastic–plastic spring about the normal, M_t ← M_t − k_tw Δθ_t,
//! Δθ_t = (ω_j − ω_i)·n Δt, with k_tw = β_t k_t a² (a = √(R* δ) the contact radius, k_t the
//! tangential stiffness; β_t = 0.5 from the torsion of a Mindlin contact, Marshall 2009, as LAMMPS
//! `pair granular` `twisting marshall`), capped at |M_t| ≤ μ_t a N: the twisting moment of a
//! fully sliding Hertzian contact is (3π/16) μ a N (Lubkin 1951), so μ_t ≈ 0.59 μ is that bound.
//!
//! The stored moments turn with the contact (the same rotation as the tangential force, so a
//! rigid rotation of the pair changes nothing), survive rebuilds and checkpoints inside the
//! pair's history, and mirror when the pair's ends swap: the rolling moment changes sign, the
//! twisting moment (about a normal that also reverses) does not.

use super::{rotate_tangent, Kinematics, Law, LawOut, PairConst, Stiffness};
use glam::DVec3;
use serde::{Deserialize, Serialize};

/// Ai et al.'s (2011) rolling-stiffness factor β_r for 3D assemblies (k_r = β_r k_n μ_r² R*²).
pub const ROLLING_STIFFNESS: f64 = 2.25;
/// The twisting-stiffness factor β_t (k_tw = β_t k_t a²): a Mindlin contact's torsion (Marshall
/// 2009), as LAMMPS `twisting marshall`.
pub const TWISTING_STIFFNESS: f64 = 0.5;

/// Parameters of the rolling slot; a zero coefficient switches its part off.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Resistance {
    /// Rolling resistance coefficient μ_r: |M_r| ≤ μ_r R* N (dimensionless).
    pub rolling: f64,
    /// β_r of k_r = β_r k_n μ_r² R*² (dimensionless; [`ROLLING_STIFFNESS`] by default).
    pub rolling_stiffness: f64,
    /// Rolling damping η_r as a fraction of critical, C_r = 2 η_r √(I_r k_r); 0 disables it.
    pub rolling_damping: f64,
    /// Twisting resistance coefficient μ_t: |M_t| ≤ μ_t a N (dimensionless).
    pub twisting: f64,
    /// β_t of k_tw = β_t k_t a² (dimensionless; [`TWISTING_STIFFNESS`] by default).
    pub twisting_stiffness: f64,
}

impl Default for Resistance {
    fn default() -> Resistance {
        Resistance {
            rolling: 0.0,
            rolling_stiffness: ROLLING_STIFFNESS,
            rolling_damping: 0.0,
            twisting: 0.0,
            twisting_stiffness: TWISTING_STIFFNESS,
        }
    }
}

/// The moments a contact holds (on j; the moments on i are their opposites).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Moments {
    /// Rolling spring moment on j (N m), in the tangent plane.
    pub rolling: DVec3,
    /// Twisting spring moment on j about the normal n from i to j (N m).
    pub twisting: f64,
}

impl Moments {
    /// The spring moment on j as a vector (N m), for the current normal `n` from i to j.
    pub fn on_j(&self, n: DVec3) -> DVec3 {
        self.rolling + n * self.twisting
    }
}

/// A law with rolling and twisting resistance: the base law's force and the [`Resistance`]
/// moments.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rolling<L> {
    /// The law of the force.
    pub base: L,
    /// The rolling slot.
    pub resistance: Resistance,
}

/// History of a contact under a [`Rolling`] law: the base law's and the stored moments.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Rolled<H> {
    /// The base law's history.
    pub base: H,
    /// The spring moments.
    pub moments: Moments,
}

/// What the rolling slot adds to a contact's step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MomentOut {
    /// Moment on j (N m): spring and viscous rolling moment plus the twisting moment along n.
    pub moment: DVec3,
    /// Energy dissipated by rolling and twisting slip this step (J).
    pub slip_work: f64,
    /// Energy dissipated by the rolling dashpot this step (J).
    pub viscous_work: f64,
}

/// Moment increment of one elastic–plastic spring: the trial m − k Δθ, capped at `cap` in length
/// (a zero `cap` gives zero, no work); returns the moment and the slip work cap (|trial| − cap)/k
/// (the elastic energy the cap releases less what it keeps, as for Coulomb slip).
#[inline]
fn spring(m: DVec3, k: f64, dtheta: DVec3, cap: f64) -> (DVec3, f64, bool) {
    let trial = m - dtheta * k;
    let t2 = trial.length_squared();
    if t2 > cap * cap {
        let t = t2.sqrt();
        let work = if k > 0.0 { cap * (t - cap) / k } else { 0.0 };
        let scaled = if t > 0.0 {
            trial * (cap / t)
        } else {
            DVec3::ZERO
        };
        (scaled, work, true)
    } else {
        (trial, 0.0, false)
    }
}

impl Resistance {
    /// Whether any part of the slot is on.
    pub fn is_on(&self) -> bool {
        self.rolling > 0.0 || self.twisting > 0.0
    }

    /// Rolling stiffness k_r (N m/rad) for normal stiffness `kn` (N/m).
    #[inline]
    pub fn k_rolling(&self, c: &PairConst, kn: f64) -> f64 {
        self.rolling_stiffness * kn * self.rolling * self.rolling * c.r_star * c.r_star
    }

    /// Twisting stiffness k_tw (N m/rad) for tangential stiffness `kt` (N/m) at overlap `overlap`.
    #[inline]
    pub fn k_twisting(&self, c: &PairConst, kt: f64, overlap: f64) -> f64 {
        self.twisting_stiffness * kt * c.r_star * overlap.max(0.0)
    }

    /// One step of the slot: updates the stored moments `m` for the relative rotation `k.dw` of
    /// the step, at stiffnesses `s` and elastic normal force `fn_el` (N).
    #[inline]
    pub fn step(
        &self,
        c: &PairConst,
        k: &Kinematics,
        s: Stiffness,
        fn_el: f64,
        m: &mut Moments,
    ) -> MomentOut {
        let n = k.normal;
        let dwn = k.dw.dot(n);
        let dwr = k.dw - n * dwn;
        let mut out = MomentOut::default();
        if self.rolling > 0.0 {
            let kr = self.k_rolling(c, s.kn);
            let cap = self.rolling * c.r_star * fn_el.max(0.0);
            let (mr, work, full) = spring(m.rolling, kr, dwr, cap);
            m.rolling = mr;
            out.slip_work += work;
            out.moment = mr;
            if self.rolling_damping > 0.0 && !full && k.dt > 0.0 {
                let cr = 2.0 * self.rolling_damping * (c.i_roll * kr).sqrt();
                let md = dwr * (-cr / k.dt);
                out.moment += md;
                out.viscous_work = -md.dot(dwr);
            }
        }
        if self.twisting > 0.0 {
            let ktw = self.k_twisting(c, s.kt, k.overlap);
            let cap = self.twisting * (c.r_star * k.overlap.max(0.0)).sqrt() * fn_el.max(0.0);
            let trial = m.twisting - ktw * dwn;
            m.twisting = if trial.abs() > cap {
                out.slip_work += if ktw > 0.0 {
                    cap * (trial.abs() - cap) / ktw
                } else {
                    0.0
                };
                cap.copysign(trial)
            } else {
                trial
            };
            out.moment += n * m.twisting;
        }
        out
    }

    /// Elastic energy of the stored moments (J): |M_r|²/(2 k_r) + M_t²/(2 k_tw).
    pub fn elastic_energy(&self, c: &PairConst, s: Stiffness, overlap: f64, m: &Moments) -> f64 {
        let kr = self.k_rolling(c, s.kn);
        let ktw = self.k_twisting(c, s.kt, overlap);
        let er = if kr > 0.0 {
            0.5 * m.rolling.length_squared() / kr
        } else {
            0.0
        };
        let et = if ktw > 0.0 {
            0.5 * m.twisting * m.twisting / ktw
        } else {
            0.0
        };
        er + et
    }
}

impl<L: Law> Law for Rolling<L> {
    type History = Rolled<L::History>;
    const MOMENTS: bool = true;

    #[inline(always)]
    fn rotate(&self, h: &mut Self::History, n: DVec3, twist: f64) {
        self.base.rotate(&mut h.base, n, twist);
        h.moments.rolling = rotate_tangent(h.moments.rolling, n, twist);
    }

    #[inline(always)]
    fn force(&self, c: &PairConst, k: &Kinematics, h: &mut Self::History) -> LawOut {
        let mut out = self.base.force(c, k, &mut h.base);
        let s = self.base.stiffness(c, k.overlap, &h.base);
        let fn_el = self.base.normal_force(c, k.overlap, &h.base);
        let m = self.resistance.step(c, k, s, fn_el, &mut h.moments);
        out.moment = m.moment;
        out.rolling_work = m.slip_work;
        out.viscous_work += m.viscous_work;
        out
    }

    fn normal_force(&self, c: &PairConst, overlap: f64, h: &Self::History) -> f64 {
        self.base.normal_force(c, overlap, &h.base)
    }

    fn friction(&self) -> f64 {
        self.base.friction()
    }

    fn mirror(&self, h: &mut Self::History) {
        self.base.mirror(&mut h.base);
        h.moments.rolling = -h.moments.rolling;
    }

    fn stiffness(&self, c: &PairConst, overlap: f64, h: &Self::History) -> Stiffness {
        self.base.stiffness(c, overlap, &h.base)
    }

    fn elastic_energy(&self, c: &PairConst, overlap: f64, h: &Self::History) -> f64 {
        let s = self.base.stiffness(c, overlap, &h.base);
        self.base.elastic_energy(c, overlap, &h.base)
            + self.resistance.elastic_energy(c, s, overlap, &h.moments)
    }

    fn needs_mass(&self) -> bool {
        self.base.needs_mass() || self.resistance.rolling_damping > 0.0
    }

    #[inline]
    fn prefetch(&self, h: &Self::History) {
        self.base.prefetch(&h.base);
    }

    fn tangential_force(&self, c: &PairConst, h: &Self::History, n: DVec3) -> DVec3 {
        self.base.tangential_force(c, &h.base, n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::law::{hertz_mindlin, SpringHistory, SpringLaw};
    use crate::material::Material;

    fn law() -> Rolling<SpringLaw> {
        Rolling {
            base: hertz_mindlin(&Material::GLASS_BEADS, 0.3, 0.0),
            resistance: Resistance {
                rolling: 0.2,
                twisting: 0.3,
                ..Resistance::default()
            },
        }
    }

    fn kin(n: DVec3, dw: DVec3) -> Kinematics {
        Kinematics {
            overlap: 1e-6,
            overlap_rate: 0.0,
            du_t: DVec3::ZERO,
            normal: n,
            dw,
            dt: 1e-7,
        }
    }

    /// Rolling and twisting a contact by a small angle: the moments are k_r θ and k_tw θ
    /// (their closed forms from the Hertz stiffnesses: k_n = 2 E* a, k_t = 8 G* a, a = √(R* δ)),
    /// against the rotation, about the right axes.
    #[test]
    fn elastic_moments_are_the_stiffness_times_the_rotation() {
        let l = law();
        let m = Material::GLASS_BEADS;
        let c = PairConst::new(1e-3, 0.5e-3, 1.0, 1.0);
        let a = (c.r_star * 1e-6f64).sqrt();
        let kr = 2.25 * 2.0 * m.e_star() * a * 0.04 * c.r_star * c.r_star;
        let ktw = 0.5 * 8.0 * m.g_star() * a * a * a;
        let mut h = Rolled::<SpringHistory>::default();
        let o = l.force(&c, &kin(DVec3::Z, DVec3::new(1e-6, 0.0, 2e-6)), &mut h);
        assert!((o.moment.x / (-kr * 1e-6) - 1.0).abs() < 1e-12, "{o:?}");
        assert!((o.moment.z / (-ktw * 2e-6) - 1.0).abs() < 1e-12, "{o:?}");
        assert_eq!(o.moment.y, 0.0);
        assert_eq!(o.rolling_work, 0.0);
    }

    /// A rigid rotation of the pair (both spins equal, the normal turning with them) leaves the
    /// moments' magnitudes unchanged and turns the rolling moment with the pair: to 1e-4 of its
    /// size after 0.3 rad in 3000 steps (the projection of [`rotate_tangent`] is first order in
    /// each step's turn θ, an error of about ½ θ per unit angle, 1.5e-5 here).
    #[test]
    fn moments_are_objective_under_rigid_rotations() {
        let l = law();
        let c = PairConst::new(1e-3, 1e-3, 1.0, 1.0);
        let mut h = Rolled::<SpringHistory>::default();
        l.force(&c, &kin(DVec3::Z, DVec3::new(2e-6, 1e-6, 3e-6)), &mut h);
        let (mr, mt) = (h.moments.rolling, h.moments.twisting);
        // Turn the pair by 0.3 rad about x in 3000 steps: the normal turns, no relative spin.
        let steps = 3000;
        let dtheta = 0.3 / steps as f64;
        let mut n = DVec3::Z;
        for _ in 0..steps {
            let q = glam::DQuat::from_axis_angle(DVec3::X, dtheta);
            n = (q * n).normalize();
            l.rotate(&mut h, n, 0.0);
            l.force(&c, &kin(n, DVec3::ZERO), &mut h);
        }
        let want = glam::DQuat::from_axis_angle(DVec3::X, 0.3) * mr;
        let err = (h.moments.rolling - want).length() / mr.length();
        assert!(err < 1e-4, "{err}");
        assert!((h.moments.rolling.length() / mr.length() - 1.0).abs() < 1e-12);
        assert_eq!(h.moments.twisting, mt);
        assert!(h.moments.rolling.dot(n).abs() < 1e-12 * mr.length());
    }

    /// Past the caps the moments stay at μ_r R* N and μ_t a N, and the slip work is the cap
    /// times the rotation past it.
    #[test]
    fn moments_are_capped_and_slip_dissipates() {
        let l = law();
        let c = PairConst::new(1e-3, 1e-3, 1.0, 1.0);
        let mut h = Rolled::<SpringHistory>::default();
        let fn_el = l.normal_force(&c, 1e-6, &h);
        let cap = 0.2 * c.r_star * fn_el;
        let kr = l.resistance.k_rolling(&c, l.stiffness(&c, 1e-6, &h).kn);
        let mut work = 0.0;
        let dtheta = 0.1 * cap / kr;
        for _ in 0..30 {
            work += l
                .force(&c, &kin(DVec3::Z, DVec3::Y * dtheta), &mut h)
                .rolling_work;
        }
        assert!((h.moments.rolling.y / -cap - 1.0).abs() < 1e-12);
        // 3 θ_y of rotation past the yield rotation θ_y = cap / k_r.
        let want = cap * (30.0 * dtheta - cap / kr);
        assert!((work / want - 1.0).abs() < 1e-9, "{work} vs {want}");
    }

    /// Seen from the other particle the rolling moment changes sign, the twisting moment not.
    #[test]
    fn mirror_reverses_the_rolling_moment_only() {
        let l = law();
        let mut h = Rolled::<SpringHistory> {
            base: SpringHistory::default(),
            moments: Moments {
                rolling: DVec3::new(1.0, 2.0, 0.0),
                twisting: 3.0,
            },
        };
        let n = DVec3::Z;
        let before = h.moments.on_j(n);
        l.mirror(&mut h);
        // The moment on the new j (the old i) is the opposite of the old moment on j.
        assert_eq!(h.moments.on_j(-n), -before);
    }
}
