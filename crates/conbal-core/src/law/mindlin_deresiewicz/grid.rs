//! The field of a `mindlin-deresiewicz` contact on M cells (paths that turn in the tangent
//! plane), and on M/2 pairs of cells while the contact slides everywhere (see
//! `docs/contact-law.md`, "Paths that turn" and "Full sliding").

use super::{lazy_allowed, part_limit, MdHistory, MdLaw, FULL_EVERY, GROW, LAZY_MARGIN, SAVED};
use crate::law::{Kinematics, LawOut, PairConst};
use crate::simd::{self, CellPass as Grid, CellSums};

/// Radial return of one cell's trial displacement `v` (m) onto its Coulomb limit `lim` (m):
/// the displacement, and the slip work per unit stiffness and width if it slipped.
#[inline(always)]
fn slip_cell(v: [f64; 2], lim: f64) -> ([f64; 2], Option<f64>) {
    let q = v[0] * v[0] + v[1] * v[1];
    if q > lim * lim {
        let l = q.sqrt();
        let r = lim / l;
        ([v[0] * r, v[1] * r], Some(lim * (l - lim)))
    } else {
        (v, None)
    }
}

impl Grid {
    /// Coulomb limit of cell `idx` (m): λ times the average of δ − x²/R* over
    /// [k dx, (k+1) dx], δ − dx² (3k² + 3k + 1) / (3R*).
    #[inline(always)]
    fn lim(&self, idx: usize) -> f64 {
        let kf = idx as f64;
        (self.lambda * (self.d - self.c3 * (3.0 * kf * (kf + 1.0) + 1.0))).max(0.0)
    }

    /// Updates cells `idx..full` in pairs, a last odd cell on its own (it counts as even). With
    /// AVX2 four cells at a time, the last one to three under a mask; both paths give the same
    /// numbers bit for bit (the same operations in the same order, and IEEE roots and quotients
    /// are exact in every width).
    #[inline(always)]
    fn pass(&self, u: &mut [[f64; 2]], idx: usize, full: usize, s: &mut CellSums) {
        if !self.pass_x4(u, idx, full, s) {
            self.pass_portable(u, idx, full, s)
        }
    }

    /// [`Grid::pass`] without AVX2: the pairs, then a last odd cell.
    #[inline(always)]
    pub(super) fn pass_portable(
        &self,
        u: &mut [[f64; 2]],
        idx: usize,
        full: usize,
        s: &mut CellSums,
    ) {
        let idx = self.pass_pairs(u, idx, full, s);
        if idx < full {
            let c = &mut u[idx];
            let (v, work) = slip_cell([c[0] + self.du[0], c[1] + self.du[1]], self.lim(idx));
            *c = v;
            s.even = [s.even[0] + v[0], s.even[1] + v[1]];
            match work {
                Some(w) => s.we += w,
                None => s.stuck += 1,
            }
        }
    }

    /// The pairs of [`Grid::pass`]; returns the next cell (a last odd cell is left).
    #[inline(always)]
    fn pass_pairs(
        &self,
        u: &mut [[f64; 2]],
        mut idx: usize,
        full: usize,
        s: &mut CellSums,
    ) -> usize {
        let du = self.du;
        while idx + 1 < full {
            let (lim0, lim1) = (self.lim(idx), self.lim(idx + 1));
            let (u0, u1) = (u[idx], u[idx + 1]);
            let mut v0 = [u0[0] + du[0], u0[1] + du[1]];
            let mut v1 = [u1[0] + du[0], u1[1] + du[1]];
            let q0 = v0[0] * v0[0] + v0[1] * v0[1];
            let q1 = v1[0] * v1[0] + v1[1] * v1[1];
            let (s0, s1) = (q0 > lim0 * lim0, q1 > lim1 * lim1);
            if s0 || s1 {
                let l = simd::sqrt2([q0, q1]);
                let r = simd::div2([lim0, lim1], l);
                if s0 {
                    v0 = [v0[0] * r[0], v0[1] * r[0]];
                    s.we += lim0 * (l[0] - lim0);
                }
                if s1 {
                    v1 = [v1[0] * r[1], v1[1] * r[1]];
                    s.wo += lim1 * (l[1] - lim1);
                }
            }
            s.stuck += (!s0) as usize + (!s1) as usize;
            u[idx] = v0;
            u[idx + 1] = v1;
            s.even = [s.even[0] + v0[0], s.even[1] + v0[1]];
            s.odd = [s.odd[0] + v1[0], s.odd[1] + v1[1]];
            idx += 2;
        }
        idx
    }
}

impl MdLaw {
    /// Re-grids so that a_new ∈ (X/2, X]: merge pairs when it grows past X, split when it falls to
    /// X/2. Widths of the old state are those at `h.a`. Called only when a_new is outside.
    pub(super) fn regrid(&self, h: &mut MdHistory, a_new: f64) {
        let m = h.u.len();
        h.flush();
        // An unloaded history can be re-gridded exactly: fit the grid to the contact.
        if h.u.iter().all(|u| *u == [0.0; 2]) {
            h.extent = a_new;
            h.a = h.a.min(a_new);
            return;
        }
        let half = m / 2;
        let mut guard = 0;
        while a_new > h.extent * GROW && guard < 200 {
            guard += 1;
            h.merge_pairs();
            for u in h.u[half..].iter_mut() {
                *u = [0.0; 2];
            }
            h.extent *= 2.0;
        }
        while a_new <= 0.5 * h.extent && guard < 200 {
            guard += 1;
            for k in (0..half).rev() {
                let u = h.u[k];
                h.u[2 * k] = u;
                h.u[2 * k + 1] = u;
            }
            h.extent *= 0.5;
            // Material beyond the new grid leaves contact in this increment anyway.
            h.a = h.a.min(h.extent);
        }
    }

    /// One step of a history on the cell grid, the fine one or (`COARSE`) the grid of pairs of
    /// cells that a history in full sliding is held on; `a` is the contact radius √(R*δ) (m),
    /// `n_el` the Hertz force (N). `None` when a coarse step does not slip everywhere: the
    /// history is then back on the fine grid as before the step, which is to be redone there.
    #[inline(always)]
    pub(super) fn grid_step<const COARSE: bool>(
        &self,
        c: &PairConst,
        k: &Kinematics,
        h: &mut MdHistory,
        a: f64,
        n_el: f64,
    ) -> Option<LawOut> {
        let mut out = LawOut::default();
        let d = k.overlap;
        let m = if COARSE { h.u.len() / 2 } else { h.u.len() };
        let d_old = h.a * h.a * c.inv_r_star;
        if !COARSE && (a > h.extent * GROW || a <= 0.5 * h.extent) {
            self.regrid(h, a);
        }
        let a = a.min(h.extent);
        let n = k.normal;
        let t2 = n.cross(h.t1);
        let du = [k.du_t.dot(h.t1), k.du_t.dot(t2)];
        let dx = h.extent / m as f64;
        let inv_dx = m as f64 / h.extent;
        // Coulomb limit of a spring, in displacement: λ (δ − x²/R*), λ = μE*/(4G*).
        let lambda = self.friction * self.e_star / (4.0 * self.g_star);
        let inv3r = c.inv_r_star * (1.0 / 3.0);
        let kcell = 8.0 * self.g_star;
        let mut t = [0.0; 2];
        let mut slip_work = 0.0;
        let mut stuck = 0usize;
        // Cells fully in contact before and after the increment: the fast path.
        let full = ((h.a.min(a) * inv_dx) as usize).min(m);
        let c3 = dx * dx * inv3r;
        // The lazy prefix holds while its cells stay fully in contact and the contact has not
        // moved farther than their margin plus the rise of their limits, λ (δ − δ_ref).
        let lazy_ok =
            h.lazy > 0 && h.age < FULL_EVERY && (h.lazy as usize) <= full && lazy_allowed() && {
                let p = [h.pending[0] + du[0], h.pending[1] + du[1]];
                let room = lambda * (LAZY_MARGIN * h.d_ref + (d - h.d_ref));
                room > 0.0 && p[0] * p[0] + p[1] * p[1] <= room * room
            };
        let first = if COARSE {
            0
        } else if lazy_ok {
            h.pending = [h.pending[0] + du[0], h.pending[1] + du[1]];
            h.age += 1;
            let nl = h.lazy as f64;
            t = [
                h.lazy_sum[0] + h.pending[0] * nl,
                h.lazy_sum[1] + h.pending[1] * nl,
            ];
            stuck += h.lazy as usize;
            h.lazy as usize
        } else {
            h.flush();
            h.age = 0;
            h.d_ref = d;
            0
        };
        // Re-evaluate the prefix on a full pass: it extends while cells keep their margin.
        let floor = LAZY_MARGIN * lambda * d;
        let grid = Grid { du, lambda, d, c3 };
        let mut idx = first;
        if !COARSE && !lazy_ok {
            idx = grid.prefix(h, idx, full, floor, &mut t, &mut slip_work, &mut stuck);
        }
        let a_old = h.a;
        let last = (((h.a.max(a) * inv_dx) as usize) + 1).min(m);
        // Coarse: the cells before the step are kept (in cache, not in the history), so that a
        // step that does not slip everywhere can be redone on the fine grid from that state.
        if COARSE {
            SAVED.with_borrow_mut(|v| {
                v.clear();
                v.extend_from_slice(&h.u[..last]);
            });
        }
        // The cells two at a time (four with AVX2), with separate sums for even and odd cells
        // (a single running sum would chain every cell's addition to the previous one), and the
        // square roots and divisions of the slipping cells in one vector operation.
        let mut sums = CellSums::default();
        grid.pass(&mut h.u, idx, full, &mut sums);
        let (te, to, we, wo) = (sums.even, sums.odd, sums.we, sums.wo);
        stuck += sums.stuck;
        t = [t[0] + (te[0] + to[0]), t[1] + (te[1] + to[1])];
        slip_work += we + wo;
        t = [t[0] * dx, t[1] * dx];
        slip_work *= kcell * dx;
        let rim = Rim {
            dx,
            a_old,
            a,
            du,
            d,
            d_old,
            inv3r,
            lambda,
            kcell,
        };
        rim.pass(
            &mut h.u[full..last],
            full,
            &mut t,
            &mut slip_work,
            &mut stuck,
        );
        if COARSE && stuck > 0 {
            SAVED.with_borrow(|v| h.u[..last].copy_from_slice(v));
            self.refine(h, c);
            return None;
        }
        h.a = a;
        let t = [kcell * t[0], kcell * t[1]];
        let cap = self.friction * n_el;
        let cap_slide = cap * (1.0 - 1e-9);
        out.sliding = stuck == 0 || t[0] * t[0] + t[1] * t[1] >= cap_slide * cap_slide;
        out.friction_work = slip_work;
        // The contact force on j opposes the load that displaces j.
        out.ft = -(h.t1 * t[0] + t2 * t[1]);
        self.normal_out(c, k, a, n_el, &mut out);
        if !COARSE && stuck == 0 && self.sliding_pairs {
            h.coarsen();
        }
        Some(out)
    }

    /// Back from the grid of pairs to the fine grid, at the state of the last step: each cell
    /// takes its pair's direction, at its own share of the pair's Coulomb limit (every pair was
    /// slipping, so each cell is on its own limit), which keeps ∫u dx of every pair exactly.
    pub(super) fn refine(&self, h: &mut MdHistory, c: &PairConst) {
        let m = h.u.len();
        let half = m / 2;
        let dx = h.extent / m as f64;
        let d = h.a * h.a * c.inv_r_star;
        let lambda = self.friction * self.e_star / (4.0 * self.g_star);
        let inv3r = c.inv_r_star * (1.0 / 3.0);
        // Width in contact and Coulomb limit of fine cell k.
        let cell = |k: usize| {
            let xl = k as f64 * dx;
            let w = (h.a - xl).clamp(0.0, dx);
            let lim = part_limit(lambda, d, xl, xl + w, inv3r);
            (w, if w > 0.0 { lim } else { 0.0 })
        };
        let split = |uc: [f64; 2], j: usize| {
            let ((w0, l0), (w1, l1)) = (cell(2 * j), cell(2 * j + 1));
            let wl = w0 * l0 + w1 * l1;
            if wl > 0.0 {
                let f = (w0 + w1) / wl;
                let (f0, f1) = (l0 * f, l1 * f);
                ([uc[0] * f0, uc[1] * f0], [uc[0] * f1, uc[1] * f1])
            } else {
                ([0.0; 2], [0.0; 2])
            }
        };
        // In place, backwards: pair j moves to cells 2j and 2j + 1, after every pair above it.
        let mut u = std::mem::take(&mut h.u);
        for j in (0..half).rev() {
            (u[2 * j], u[2 * j + 1]) = split(u[j], j);
        }
        h.u = u;
        h.coarse = false;
    }
}

impl Grid {
    /// The full pass's walk over the cells fully in contact from `idx` to `full`: each cell
    /// moved and slipped, its displacement added to `t`, until one slips (its work added) or
    /// keeps less than the margin `floor` (m) to its limit; the cells that keep it extend the
    /// lazy prefix of `h`. Returns the cell where the walk stopped.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn prefix(
        &self,
        h: &mut MdHistory,
        mut idx: usize,
        full: usize,
        floor: f64,
        t: &mut [f64; 2],
        slip_work: &mut f64,
        stuck: &mut usize,
    ) -> usize {
        let du = self.du;
        while idx < full {
            let lim = self.lim(idx);
            let u = &mut h.u[idx];
            let (v, work) = slip_cell([u[0] + du[0], u[1] + du[1]], lim);
            *u = v;
            *t = [t[0] + v[0], t[1] + v[1]];
            idx += 1;
            if let Some(w) = work {
                *slip_work += w;
                break;
            }
            *stuck += 1;
            let room = lim - floor;
            if room > 0.0 && v[0] * v[0] + v[1] * v[1] <= room * room {
                h.lazy = idx as u32;
                h.lazy_sum = [h.lazy_sum[0] + v[0], h.lazy_sum[1] + v[1]];
            } else {
                break;
            }
        }
        idx
    }
}

/// What the cells at the rim of the contact (partly in contact before or after the increment)
/// need: the cell width and the radii before and after (m), the increment (m), the overlaps
/// before and after (m), 1/(3R*) (1/m), λ = μE*/(4G*) and the stiffness 8G* (Pa).
struct Rim {
    dx: f64,
    a_old: f64,
    a: f64,
    du: [f64; 2],
    d: f64,
    d_old: f64,
    inv3r: f64,
    lambda: f64,
    kcell: f64,
}

impl Rim {
    /// Steps the cells `u`, the first of index `first`: material entering or leaving contact,
    /// each cell's limit over its part in contact; their load added to `t`, their slip work to
    /// `slip_work` (J), the cells that stick counted in `stuck`.
    #[inline(always)]
    fn pass(
        &self,
        u: &mut [[f64; 2]],
        first: usize,
        t: &mut [f64; 2],
        slip_work: &mut f64,
        stuck: &mut usize,
    ) {
        let Rim {
            dx,
            a_old,
            a,
            du,
            d,
            d_old,
            inv3r,
            lambda,
            kcell,
        } = *self;
        // (An index loop: the iterator adaptors' skip cost about 40 instructions per call.)
        for k in 0..u.len() {
            let idx = first + k;
            let u = &mut u[k];
            let xl = idx as f64 * dx;
            let w_old = (a_old - xl).clamp(0.0, dx);
            let w_new = (a - xl).clamp(0.0, dx);
            if w_new <= 0.0 {
                // Out of contact: forget.
                *u = [0.0; 2];
                continue;
            }
            // Both outcomes of each test are computed and one is selected: whether a cell enters
            // and whether it slips differ from contact to contact, and mispredicted branches
            // here cost more than the arithmetic.
            let select = std::hint::select_unpredictable::<f64>;
            let plain = [u[0] + du[0], u[1] + du[1]];
            // New material enters with zero displacement when the overlap reaches x²/R*; with δ
            // and the displacement linear over the increment it then carries the fraction
            // (δ − x²/R*)/(δ − δ_old) of the increment, averaged here over the part [x1, x2] of
            // the cell that entered.
            let entering = w_new > w_old;
            let f_old = w_old / w_new;
            let f_new = 1.0 - f_old;
            let (x1, x2) = (xl + w_old, xl + w_new);
            let rise = d - d_old;
            let share = ((d - (x1 * x1 + x1 * x2 + x2 * x2) * inv3r) / rise).clamp(0.0, 1.0);
            let phi = select(rise > 0.0, share, 0.5);
            let mut v = [
                select(entering, plain[0] * f_old + phi * du[0] * f_new, plain[0]),
                select(entering, plain[1] * f_old + phi * du[1] * f_new, plain[1]),
            ];
            let lim = part_limit(lambda, d, xl, xl + w_new, inv3r);
            let v2 = v[0] * v[0] + v[1] * v[1];
            let slip = v2 > lim * lim;
            let vl = v2.sqrt();
            let sc = lim / vl;
            v = [select(slip, v[0] * sc, v[0]), select(slip, v[1] * sc, v[1])];
            *slip_work += select(slip, kcell * w_new * lim * (vl - lim), 0.0);
            *stuck += !slip as usize;
            *u = v;
            t[0] += w_new * v[0];
            t[1] += w_new * v[1];
        }
    }
}
