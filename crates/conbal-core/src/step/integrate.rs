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
    /// A leaf's particles lane by lane, for the integration on one thread.
    lanes: Box<LeafLanes>,
}

/// One leaf's particles as structures of arrays (x, y, z rows): the inputs of the integration,
/// its new state, and each particle's terms of the sums, so that the update runs on several
/// particles per instruction while each sees the operations of [`Update::particle`] in its order.
struct LeafLanes {
    f: [[f64; LEAF]; 3],
    t: [[f64; LEAF]; 3],
    v: [[f64; LEAF]; 3],
    w: [[f64; LEAF]; 3],
    x: [[f64; LEAF]; 3],
    d: [[f64; LEAF]; 3],
    /// |F| (N), the damping powers of the motion and the spin (W), the kinetic energies of each
    /// at mid-step (J), the squared displacement since the rebuild and in this step (m²).
    flen: [f64; LEAF],
    power_v: [f64; LEAF],
    power_w: [f64; LEAF],
    ke_v: [f64; LEAF],
    ke_w: [f64; LEAF],
    disp2: [f64; LEAF],
    step2: [f64; LEAF],
}

impl Default for LeafLanes {
    fn default() -> LeafLanes {
        let z = [[0.0; LEAF]; 3];
        LeafLanes {
            f: z,
            t: z,
            v: z,
            w: z,
            x: z,
            d: z,
            flen: [0.0; LEAF],
            power_v: [0.0; LEAF],
            power_w: [0.0; LEAF],
            ke_v: [0.0; LEAF],
            ke_w: [0.0; LEAF],
            disp2: [0.0; LEAF],
            step2: [0.0; LEAF],
        }
    }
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
        if out.is_empty() && !acc.is_empty() {
            // The sums the force loop made: take them, and leave every particle's zero (the
            // ghosts' too) for the next step's.
            let (before, rest) = acc.split_at_mut(own.start);
            let (mine, after) = rest.split_at_mut(own.len());
            before.fill(Acc::default());
            after.fill(Acc::default());
            // One thread: leaf by leaf, lane by lane.
            self.sums.clear();
            let ll = &mut self.lanes;
            let chunks = p.pos[own.clone()]
                .chunks_mut(LEAF)
                .zip(p.vel[own.clone()].chunks_mut(LEAF))
                .zip(p.spin[own.clone()].chunks_mut(LEAF))
                .zip(disp.chunks_mut(LEAF))
                .zip(mine.chunks_mut(LEAF));
            for (ci, ((((pos, vel), spin), disp), acc)) in chunks.enumerate() {
                let i0 = first + ci * LEAF;
                self.sums.push(up.leaf(ll, i0, pos, vel, spin, disp, acc));
            }
        } else {
            p.pos[own.clone()]
                .par_chunks_mut(LEAF)
                .zip(p.vel[own.clone()].par_chunks_mut(LEAF))
                .zip(p.spin[own.clone()].par_chunks_mut(LEAF))
                .zip(disp.par_chunks_mut(LEAF))
                .enumerate()
                // Each worker gathers a leaf's sums into its own buffer, then integrates the leaf
                // lane by lane as on one thread.
                .map_init(
                    || (LeafLanes::default(), [Acc::default(); LEAF]),
                    |(ll, sums), (ci, (((pos, vel), spin), disp))| {
                        let n = pos.len();
                        for (k, sum) in sums[..n].iter_mut().enumerate() {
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
                            *sum = Acc { f, t };
                        }
                        let i0 = first + ci * LEAF;
                        up.leaf(ll, i0, pos, vel, spin, disp, &mut sums[..n])
                    },
                )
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
    /// [`Update::particle`] for the particles of one leaf (first index `i0`) under the sums of
    /// `acc`, which it leaves zero, lane by lane; returns the leaf's sums, taken in particle
    /// order.
    #[allow(clippy::too_many_arguments)]
    fn leaf(
        &self,
        ll: &mut LeafLanes,
        i0: usize,
        pos: &mut [DVec3],
        vel: &mut [DVec3],
        spin: &mut [DVec3],
        disp: &mut [DVec3],
        acc: &mut [Acc],
    ) -> BodySums {
        let n = pos.len().min(LEAF);
        let (dt, kick, alpha, l) = (self.dt, self.kick, self.alpha, self.l);
        for k in 0..n {
            let a = std::mem::take(&mut acc[k]);
            let (f, t) = (a.f, a.t);
            for c in 0..3 {
                ll.f[c][k] = f[c];
                ll.t[c][k] = t[c];
                ll.v[c][k] = vel[k][c];
                ll.w[c][k] = spin[k][c];
                ll.x[c][k] = pos[k][c];
                ll.d[c][k] = disp[k][c];
            }
        }
        if self.two_d {
            for k in 0..n {
                ll.f[2][k] = 0.0;
                ll.t[0][k] = 0.0;
                ll.t[1][k] = 0.0;
            }
        }
        let (inv_m, mass) = (&self.inv_mass[i0..i0 + n], &self.mass[i0..i0 + n]);
        let (gx, gy, gz) = (l.x_axis, l.y_axis, l.z_axis);
        for k in 0..n {
            let (fx, fy, fz) = (ll.f[0][k], ll.f[1][k], ll.f[2][k]);
            ll.flen[k] = (fx * fx + fy * fy + fz * fz).sqrt();
            let (vx, vy, vz) = (ll.v[0][k], ll.v[1][k], ll.v[2][k]);
            let ([nx, ny, nz], power) =
                damped_lanes([vx, vy, vz], [fx, fy, fz], alpha, kick * inv_m[k]);
            ll.power_v[k] = power;
            let (mx, my, mz) = (0.5 * (vx + nx), 0.5 * (vy + ny), 0.5 * (vz + nz));
            ll.ke_v[k] = 0.5 * mass[k] * (mx * mx + my * my + mz * mz);
            ll.v[0][k] = nx;
            ll.v[1][k] = ny;
            ll.v[2][k] = nz;
            let (px, py, pz) = (ll.x[0][k], ll.x[1][k], ll.x[2][k]);
            // (v + L x) dt, L x summed column by column as glam does.
            let dxx = (nx + (gx.x * px + gy.x * py + gz.x * pz)) * dt;
            let dxy = (ny + (gx.y * px + gy.y * py + gz.y * pz)) * dt;
            let dxz = if self.two_d {
                0.0
            } else {
                (nz + (gx.z * px + gy.z * py + gz.z * pz)) * dt
            };
            ll.x[0][k] = px + dxx;
            ll.x[1][k] = py + dxy;
            ll.x[2][k] = pz + dxz;
            let (sx, sy, sz) = (nx * dt, ny * dt, nz * dt);
            let (dx, dy, dz) = (ll.d[0][k] + sx, ll.d[1][k] + sy, ll.d[2][k] + sz);
            ll.d[0][k] = dx;
            ll.d[1][k] = dy;
            ll.d[2][k] = dz;
            ll.disp2[k] = dx * dx + dy * dy + dz * dz;
            ll.step2[k] = sx * sx + sy * sy + sz * sz;
        }
        if self.rotation {
            let inv_i = &self.inv_inertia[i0..i0 + n];
            let inertia = &self.inertia[i0..i0 + n];
            for k in 0..n {
                let (wx, wy, wz) = (ll.w[0][k], ll.w[1][k], ll.w[2][k]);
                let t = [ll.t[0][k], ll.t[1][k], ll.t[2][k]];
                let ([nx, ny, nz], power) = damped_lanes([wx, wy, wz], t, alpha, kick * inv_i[k]);
                ll.power_w[k] = power;
                let (mx, my, mz) = (0.5 * (wx + nx), 0.5 * (wy + ny), 0.5 * (wz + nz));
                ll.ke_w[k] = 0.5 * inertia[k] * (mx * mx + my * my + mz * mz);
                ll.w[0][k] = nx;
                ll.w[1][k] = ny;
                ll.w[2][k] = nz;
            }
        }
        let mut s = BodySums::default();
        for k in 0..n {
            s.unbalanced += ll.flen[k];
            s.damping += ll.power_v[k] * kick;
            s.kinetic += ll.ke_v[k];
            s.max_disp2 = s.max_disp2.max(ll.disp2[k]);
            let step2 = ll.step2[k];
            if !s.fastest.0.is_nan() && (step2.is_nan() || step2 > s.fastest.0) {
                s.fastest = (step2, self.id[i0 + k]);
            }
            if self.rotation {
                s.damping += ll.power_w[k] * kick;
                s.kinetic += ll.ke_w[k];
            }
            vel[k] = DVec3::new(ll.v[0][k], ll.v[1][k], ll.v[2][k]);
            pos[k] = DVec3::new(ll.x[0][k], ll.x[1][k], ll.x[2][k]);
            disp[k] = DVec3::new(ll.d[0][k], ll.d[1][k], ll.d[2][k]);
            if self.rotation {
                spin[k] = DVec3::new(ll.w[0][k], ll.w[1][k], ll.w[2][k]);
            }
        }
        s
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

/// [`damped_update`] on components, with the same operations in the same order (for lanes).
#[inline(always)]
fn damped_lanes(v: [f64; 3], f: [f64; 3], alpha: f64, dt_over_m: f64) -> ([f64; 3], f64) {
    let h = 0.5 * dt_over_m;
    let fd = std::array::from_fn::<f64, 3, _>(|c| {
        let est = v[c] + f[c] * h;
        -alpha * f[c].abs() * est.signum() * (est != 0.0) as i32 as f64
    });
    let n: [f64; 3] = std::array::from_fn(|c| v[c] + (f[c] + fd[c]) * dt_over_m);
    let m: [f64; 3] = std::array::from_fn(|c| 0.5 * (v[c] + n[c]));
    let power = -(fd[0] * m[0] + fd[1] * m[1] + fd[2] * m[2]);
    (n, power)
}

/// Central-difference velocity update with Cundall's local damping: each component of the force is
/// reduced by α|F| against the sign of the velocity at t (estimated as v(t−dt/2) + ½ a dt).
/// Returns the new velocity and the damping power (W, ≥ 0) at mid-step velocity.
#[cfg(test)]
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

#[cfg(test)]
impl Update<'_> {
    /// The update of one particle with vector arithmetic: the reference that [`Update::leaf`]'s
    /// lanes must equal bit for bit.
    /// Advances particle `i` (entry `k` of its leaf's slices) under the force `f` and torque `t`
    /// on it, and adds it to the leaf's sums `s`.
    #[allow(clippy::too_many_arguments)]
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::lcg;

    /// A leaf integrated lane by lane equals the particles integrated one by one with vector
    /// arithmetic, bit for bit: positions, velocities, spins, displacements and every sum, in
    /// 2D and 3D, with and without rotation and damping, on a full leaf and a short one.
    #[test]
    fn lanes_equal_the_particle_by_particle_update() {
        let mut seed = 7u64;
        let mut rnd = move || lcg(&mut seed) - 0.5;
        for case in 0..16 {
            let n = if case % 2 == 0 { LEAF } else { 37 };
            let mut v3 = |s: f64| DVec3::new(s * rnd(), s * rnd(), s * rnd());
            let pos: Vec<DVec3> = (0..n).map(|_| v3(1e-2)).collect();
            let vel: Vec<DVec3> = (0..n).map(|_| v3(1e-3)).collect();
            let spin: Vec<DVec3> = (0..n).map(|_| v3(1.0)).collect();
            let disp: Vec<DVec3> = (0..n).map(|_| v3(1e-6)).collect();
            let mut acc: Vec<Acc> = (0..n)
                .map(|_| Acc {
                    f: v3(1e-2),
                    t: v3(1e-5),
                })
                .collect();
            // A few exact zeros: the damping's sign of a zero component.
            acc[3].f.y = 0.0;
            let mut vel = vel;
            vel[5] = DVec3::ZERO;
            let mass: Vec<f64> = (0..n).map(|_| 1e-6 * (1.5 + rnd())).collect();
            let inertia: Vec<f64> = mass.iter().map(|m| 1e-7 * m).collect();
            let inv_mass: Vec<f64> = mass.iter().map(|m| 1.0 / m).collect();
            let inv_inertia: Vec<f64> = inertia.iter().map(|m| 1.0 / m).collect();
            let id: Vec<u32> = (0..n as u32).rev().collect();
            let up = Update {
                dt: 1e-7,
                kick: 1.1e-7,
                alpha: [0.0, 0.7][case / 2 % 2],
                rotation: case / 4 % 2 == 0,
                two_d: case / 8 % 2 == 0,
                l: glam::DMat3::from_cols_array(&std::array::from_fn(|_| 1e-2 * rnd())),
                mass: &mass,
                inertia: &inertia,
                inv_mass: &inv_mass,
                inv_inertia: &inv_inertia,
                id: &id,
            };
            let (mut p1, mut v1, mut w1, mut d1) =
                (pos.clone(), vel.clone(), spin.clone(), disp.clone());
            let mut one = BodySums::default();
            for (k, a) in acc.iter().enumerate() {
                up.particle(&mut one, k, a.f, a.t, &mut p1, &mut v1, &mut w1, &mut d1, k);
            }
            let (mut p2, mut v2, mut w2, mut d2) = (pos, vel, spin, disp);
            let mut ll = Box::<LeafLanes>::default();
            let lanes = up.leaf(&mut ll, 0, &mut p2, &mut v2, &mut w2, &mut d2, &mut acc);
            let bits = |v: &[DVec3]| {
                v.iter()
                    .flat_map(|x| x.to_array().map(f64::to_bits))
                    .collect::<Vec<_>>()
            };
            assert_eq!(bits(&p1), bits(&p2), "case {case}: positions");
            assert_eq!(bits(&v1), bits(&v2), "case {case}: velocities");
            assert_eq!(bits(&w1), bits(&w2), "case {case}: spins");
            assert_eq!(bits(&d1), bits(&d2), "case {case}: displacements");
            let sums = |s: &BodySums| {
                [s.unbalanced, s.damping, s.kinetic, s.max_disp2, s.fastest.0]
                    .map(f64::to_bits)
                    .to_vec()
            };
            assert_eq!(sums(&one), sums(&lanes), "case {case}: sums");
            assert_eq!(one.fastest.1, lanes.fastest.1, "case {case}: fastest");
            assert!(acc.iter().all(|a| a.f == DVec3::ZERO && a.t == DVec3::ZERO));
        }
    }
}
