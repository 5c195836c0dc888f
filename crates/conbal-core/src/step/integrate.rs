//! Per-particle force sums in the fixed order of the [`Csr`] views (step 6 of the flow) and
//! explicit central-difference integration with Cundall's local non-viscous damping (step 7).

use super::accumulate::Csr;
use super::forces::{Acc, PairOut};
use crate::math::Dim;
use crate::state::World;
use crate::LEAF;
use glam::DVec3;
use rayon::prelude::*;

/// Particles ahead whose pair outputs are prefetched.
const AHEAD: usize = 8;

/// Sums over the particles of one step.
#[derive(Clone, Copy, Default, serde::Serialize, serde::Deserialize)]
pub(super) struct BodySums {
    /// Σ |ΣF| over particles (N).
    pub(super) unbalanced: f64,
    /// Energy dissipated by local damping (J).
    pub(super) damping: f64,
    /// Kinetic energy of the fluctuations at mid-step velocities (J).
    pub(super) kinetic: f64,
    /// Largest squared displacement since the last rebuild (m²).
    pub(super) max_disp2: f64,
    /// Largest squared fluctuating displacement in this step (m²) and its particle's label (NaN
    /// wins).
    pub(super) fastest: (f64, u32),
}

/// Scratch of the integration: inverse masses and inertias (rebuilt with the pair list, in the
/// particles' current order) and the per-chunk sums.
#[derive(Default)]
pub(super) struct Integrator {
    pub(super) inv_mass: Vec<f64>,
    pub(super) inv_inertia: Vec<f64>,
    sums: Vec<BodySums>,
}

impl Integrator {
    /// Refreshes the inverse masses and inertias after the particles were renumbered.
    pub(super) fn refresh(&mut self, w: &World) {
        self.inv_mass.clear();
        self.inv_mass.extend(w.mass.iter().map(|m| 1.0 / m));
        self.inv_inertia.clear();
        self.inv_inertia.extend(w.inertia.iter().map(|m| 1.0 / m));
    }

    /// Sums the pair outputs `out` on every owned particle (or takes the sums the force loop made
    /// in `acc`, leaving it zero, when `out` is empty) and advances their velocities, spins and
    /// positions by one step of `w.dt` under the velocity gradient `w.cell.l` (a part's ghosts
    /// are moved by their owners). Collective for a part. `moments` holds each pair's rolling
    /// and twisting moment on j (empty for laws without).
    pub(super) fn run(
        &mut self,
        w: &mut World,
        csr: &Csr,
        out: &[PairOut],
        acc: &mut [Acc],
        moments: &[DVec3],
    ) -> BodySums {
        let dt = w.dt;
        // Kick of the velocity at t: from t − dt_prev/2 to t + dt/2.
        let kick = if w.dt_prev > 0.0 {
            0.5 * (w.dt_prev + dt)
        } else {
            dt
        };
        let own = w.ranks.own(w.particles.len());
        let two_d = w.dim() == Dim::Two;
        let p = &mut w.particles;
        let up = Update {
            dt,
            kick,
            alpha: w.params.dynamics.local_damping,
            rotation: w.params.dynamics.rotation,
            two_d,
            l: w.cell.l,
            mass: &w.mass,
            inertia: &w.inertia,
            inv_mass: &self.inv_mass,
            inv_inertia: &self.inv_inertia,
            id: &p.id,
        };
        let rolls = !moments.is_empty();
        let (i_start, j_start, j_pairs) = (&csr.i_start, &csr.j_start, &csr.j_pairs);
        let (self_pairs, pairs) = (csr.self_pairs, &w.nb.pairs);
        let first = own.start;
        let radius = &p.radius;
        let disp = &mut w.nb.disp[own.clone()];
        let leaves = p.pos[own.clone()]
            .par_chunks_mut(LEAF)
            .zip(p.vel[own.clone()].par_chunks_mut(LEAF))
            .zip(p.spin[own.clone()].par_chunks_mut(LEAF))
            .zip(disp.par_chunks_mut(LEAF));
        if out.is_empty() && !acc.is_empty() {
            // The sums the force loop made: take them, and leave every particle's zero (the
            // ghosts' too) for the next step's.
            let (before, rest) = acc.split_at_mut(own.start);
            let (mine, after) = rest.split_at_mut(own.len());
            before.fill(Acc::default());
            after.fill(Acc::default());
            leaves
                .zip(mine.par_chunks_mut(LEAF))
                .enumerate()
                .map(|(ci, ((((pos, vel), spin), disp), acc))| {
                    let mut s = BodySums::default();
                    for (k, a) in acc.iter_mut().enumerate() {
                        let a = std::mem::take(a);
                        let i = first + ci * LEAF + k;
                        up.particle(&mut s, i, a.f, a.t, pos, vel, spin, disp, k);
                    }
                    s
                })
                .collect_into_vec(&mut self.sums);
        } else {
            leaves
                .enumerate()
                .map(|(ci, (((pos, vel), spin), disp))| {
                    let mut s = BodySums::default();
                    for k in 0..pos.len() {
                        let i = first + ci * LEAF + k;
                        // The outputs of the pairs where a particle further on is j lie
                        // elsewhere in the list: ask for the first two of them ahead (a hint).
                        if let Some(&s0) = j_start.get(i + AHEAD) {
                            for e in [s0 as usize, s0 as usize + 1] {
                                if let Some(&q) = j_pairs.get(e) {
                                    crate::simd::prefetch_value(&out[q as usize]);
                                }
                            }
                        }
                        // In pair order: first the pairs where i is j (their i is smaller), +f;
                        // then those where it is i, −f (and +f too for a pair with its own
                        // image).
                        let mut f = DVec3::ZERO;
                        let mut t = DVec3::ZERO;
                        for &e in &j_pairs[j_start[i] as usize..j_start[i + 1] as usize] {
                            let o = &out[e as usize];
                            f += o.f;
                            t += o.m * (radius[i] - o.half_overlap);
                            if rolls {
                                t += moments[e as usize];
                            }
                        }
                        let own = i_start[i] as usize..i_start[i + 1] as usize;
                        if rolls {
                            // −M on i, +M on j: a pair with its own image puts none on its
                            // particle.
                            for (m, q) in moments[own.clone()].iter().zip(&pairs[own.clone()]) {
                                if q.j as usize != i {
                                    t -= *m;
                                }
                            }
                        }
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
                        up.particle(&mut s, i, f, t, pos, vel, spin, disp, k);
                    }
                    s
                })
                .collect_into_vec(&mut self.sums);
        }
        w.ranks
            .fold(&self.sums, LEAF, BodySums::add)
            .unwrap_or_default()
    }
}

/// The step's constants of the integration of one particle.
struct Update<'a> {
    dt: f64,
    /// Time over which the force acts on the velocity (s).
    kick: f64,
    alpha: f64,
    rotation: bool,
    two_d: bool,
    l: glam::DMat3,
    mass: &'a [f64],
    inertia: &'a [f64],
    inv_mass: &'a [f64],
    inv_inertia: &'a [f64],
    id: &'a [u32],
}

impl Update<'_> {
    /// Advances particle `i` (entry `k` of its leaf's slices) under the force `f` and torque `t`
    /// on it, and adds it to the leaf's sums `s`.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn particle(
        &self,
        s: &mut BodySums,
        i: usize,
        mut f: DVec3,
        mut t: DVec3,
        pos: &mut [DVec3],
        vel: &mut [DVec3],
        spin: &mut [DVec3],
        disp: &mut [DVec3],
        k: usize,
    ) {
        let (dt, kick, alpha) = (self.dt, self.kick, self.alpha);
        if self.two_d {
            f.z = 0.0;
            t.x = 0.0;
            t.y = 0.0;
        }
        s.unbalanced += f.length();
        let (v_new, wd) = damped_update(vel[k], f, alpha, kick * self.inv_mass[i]);
        s.damping += wd * kick;
        let v_mid = 0.5 * (vel[k] + v_new);
        s.kinetic += 0.5 * self.mass[i] * v_mid.length_squared();
        vel[k] = v_new;
        let mut dx = (v_new + self.l * pos[k]) * dt;
        if self.two_d {
            dx.z = 0.0;
        }
        pos[k] += dx;
        let step = v_new * dt;
        disp[k] += step;
        s.max_disp2 = s.max_disp2.max(disp[k].length_squared());
        let step2 = step.length_squared();
        if !s.fastest.0.is_nan() && (step2.is_nan() || step2 > s.fastest.0) {
            s.fastest = (step2, self.id[i]);
        }
        if self.rotation {
            let (w_new, wr) = damped_update(spin[k], t, alpha, kick * self.inv_inertia[i]);
            s.damping += wr * kick;
            let w_mid = 0.5 * (spin[k] + w_new);
            s.kinetic += 0.5 * self.inertia[i] * w_mid.length_squared();
            spin[k] = w_new;
        }
    }
}

impl BodySums {
    /// The sums of two runs of particles (the fastest of the first wins a tie; NaN wins).
    pub(super) fn add(a: BodySums, b: BodySums) -> BodySums {
        BodySums {
            unbalanced: a.unbalanced + b.unbalanced,
            damping: a.damping + b.damping,
            kinetic: a.kinetic + b.kinetic,
            max_disp2: a.max_disp2.max(b.max_disp2),
            fastest: if !a.fastest.0.is_nan() && (b.fastest.0.is_nan() || b.fastest.0 > a.fastest.0)
            {
                b.fastest
            } else {
                a.fastest
            },
        }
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
