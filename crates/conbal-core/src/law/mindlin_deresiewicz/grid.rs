//! The field of a `mindlin-deresiewicz` contact on M cells (paths that turn in the tangent
//! plane), and on M/2 pairs of cells while the contact slides everywhere (see
//! `docs/contact-law.md`, "Paths that turn" and "Full sliding"). Each cell is one 32-bit word
//! (`store`): fixed, relative to the contact's common shift, or on its Coulomb limit.

use super::store::{GridHead, GridMut, GridRef, MdHistory, COARSE};
use super::{lazy_allowed, part_limit, MdLaw, FULL_EVERY, GROW, LAZY_MARGIN};
use crate::law::{Kinematics, LawOut, PairConst};
use crate::simd::{fixed, on_limit, to_direction, to_fixed, CellStep, WordPass, WordSums, FIX};

/// The quantum of the fixed cells is this times λX²/R*, the largest Coulomb limit of the grid:
/// a fixed cell holds up to 1.5 times it relative to the shift, which is kept within half of it.
const QUANTUM: f64 = 1.5 * (1.0 + 1e-5) / FIX;

/// What a grid's words mean at its last step: the cell width (m), radius a and overlap δ (m),
/// c3 = dx²/(3R*) and 1/(3R*) (1/m), λ, the quantum (m) and the shift (m).
pub(super) struct Scale {
    m: usize,
    dx: f64,
    a: f64,
    d: f64,
    c3: f64,
    inv3r: f64,
    lambda: f64,
    q: f64,
    shift: [f64; 2],
}

impl Scale {
    /// The scale of `h`'s grid (its M/2 pairs when coarse).
    pub(super) fn of(law: &MdLaw, c: &PairConst, h: &GridHead) -> Scale {
        let m_all = h.meta.m as usize;
        let m = if h.meta.flags & COARSE != 0 {
            m_all / 2
        } else {
            m_all
        };
        let dx = h.extent / m as f64;
        let inv3r = c.inv_r_star * (1.0 / 3.0);
        Scale {
            m,
            dx,
            a: h.radius(c),
            d: h.d,
            c3: dx * dx * inv3r,
            inv3r,
            lambda: law.lambda(),
            q: law.quantum(c, h.extent),
            shift: h.shift,
        }
    }

    /// Width (m) of cell `k` in contact.
    #[inline(always)]
    pub(super) fn width(&self, k: usize) -> f64 {
        (self.a - k as f64 * self.dx).clamp(0.0, self.dx)
    }

    /// Coulomb limit (m) of cell `k` at the last step: the cells fully in contact by the grid's
    /// formula, the one at the rim over its part in contact.
    #[inline(always)]
    fn lim(&self, k: usize) -> f64 {
        let full = (self.a / self.dx) as usize;
        if k < full {
            let kf = k as f64;
            (self.lambda * (self.d - self.c3 * (3.0 * kf * (kf + 1.0) + 1.0))).max(0.0)
        } else {
            let w = self.width(k);
            if w > 0.0 {
                let xl = k as f64 * self.dx;
                part_limit(self.lambda, self.d, xl, xl + w, self.inv3r)
            } else {
                0.0
            }
        }
    }

    /// Displacement of cell `k` (m); zero out of contact.
    #[inline(always)]
    pub(super) fn value(&self, g: &GridRef, k: usize) -> [f64; 2] {
        self.val(g, k).u
    }

    /// Cell `k` decoded; zero out of contact.
    #[inline(always)]
    fn val(&self, g: &GridRef, k: usize) -> Val {
        if self.width(k) <= 0.0 || k >= g.cells.len() {
            return Val::default();
        }
        let w = g.cells[k];
        if g.on_limit(k) {
            Val {
                u: on_limit(w, self.lim(k)),
                on: true,
            }
        } else {
            let s = fixed(w);
            Val {
                u: [s[0] * self.q + self.shift[0], s[1] * self.q + self.shift[1]],
                on: false,
            }
        }
    }
}

thread_local! {
    /// Cells decoded to be re-gridded, merged or split (reused: no allocation per step).
    static FIELD: std::cell::RefCell<Vec<Val>> = const { std::cell::RefCell::new(Vec::new()) };
    /// The fine cells a grid of pairs is split into (reused).
    static FINE: std::cell::RefCell<Vec<Val>> = const { std::cell::RefCell::new(Vec::new()) };
    /// The words and mask of the grid of pairs before a step (reused).
    static SAVED: std::cell::RefCell<(Vec<u32>, Vec<u64>)> =
        const { std::cell::RefCell::new((Vec::new(), Vec::new())) };
}

/// A decoded cell: its displacement (m) and whether it is on its Coulomb limit.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(super) struct Val {
    u: [f64; 2],
    on: bool,
}

/// Steps cell `k` of `g`, fully in contact before and after, by the scalar pass: moves it,
/// slips it onto its limit (writing its direction) or leaves it sticking (rewritten as fixed
/// only if it was on its limit or the shift is folded).
#[inline(always)]
fn step_cell(p: &WordPass, g: &mut GridMut, k: usize) -> CellStep {
    let st = p.cell(k, g.cells[k], g.on_limit(k));
    g.cells[k] = st.word;
    g.set_on_limit(k, st.on);
    st
}

impl MdLaw {
    /// λ = μE*/(4G*): the Coulomb limit of a spring per unit of δ − x²/R*.
    #[inline(always)]
    pub(super) fn lambda(&self) -> f64 {
        self.friction * self.e_star / (4.0 * self.g_star)
    }

    /// The quantum (m) of the fixed cells of a grid of extent `x` (m).
    #[inline(always)]
    pub(super) fn quantum(&self, c: &PairConst, x: f64) -> f64 {
        QUANTUM * self.lambda() * x * x * c.inv_r_star
    }

    /// The active cells of `h` decoded (m), in the thread's buffer (to be given back with
    /// [`give_back`]), and their scale.
    fn decoded(&self, c: &PairConst, h: &MdHistory) -> (Vec<Val>, Scale) {
        let g = h.grid();
        let sc = Scale::of(self, c, g.head);
        let mut u = FIELD.with_borrow_mut(std::mem::take);
        u.clear();
        u.extend((0..sc.m).map(|k| sc.val(&g, k)));
        (u, sc)
    }

    /// Writes `u` into the first cells of `h`: those on their limit so, the others as fixed
    /// cells with shift `shift`, the rest fixed at zero; the room is set to the cells in contact
    /// and two.
    fn store(&self, c: &PairConst, h: &mut MdHistory, u: &[Val], shift: [f64; 2]) {
        let (m, extent, a) = {
            let hd = h.grid().head;
            (hd.meta.m as usize, hd.extent, hd.radius(c))
        };
        let need = if extent > 0.0 {
            ((a * m as f64 / extent) as usize + 2).next_multiple_of(2)
        } else {
            m
        };
        let used = u.iter().rposition(|x| x.u != [0.0; 2]).map_or(0, |i| i + 1);
        h.set_cap(need.max(used));
        let q = self.quantum(c, extent);
        let inv_q = if q > 0.0 { 1.0 / q } else { 0.0 };
        let mut g = h.grid_mut();
        g.head.shift = shift;
        g.mask.fill(0);
        for k in 0..g.cells.len() {
            let x = u.get(k).copied().unwrap_or_default();
            let l = (x.u[0] * x.u[0] + x.u[1] * x.u[1]).sqrt();
            if x.on && l > 0.0 {
                g.cells[k] = to_direction(x.u, l);
                g.set_on_limit(k, true);
            } else {
                g.cells[k] = to_fixed([(x.u[0] - shift[0]) * inv_q, (x.u[1] - shift[1]) * inv_q]);
            }
        }
    }

    /// Re-grids so that a_new ∈ (X/2, X]: merge pairs when it grows past X, split when it falls to
    /// X/2. Widths of the old state are those at the last step. Called only when a_new is
    /// outside.
    pub(super) fn regrid(&self, c: &PairConst, h: &mut MdHistory, a_new: f64) {
        {
            let hd = h.grid_mut().head;
            (hd.meta.lazy, hd.lazy_sum) = (0, [0.0; 2]);
        }
        let shift = h.grid().head.shift;
        let (mut u, _) = self.decoded(c, h);
        let g = h.grid();
        let (mut extent, mut a) = (g.head.extent, g.head.radius(c));
        let m = u.len();
        // An unloaded history can be re-gridded exactly: fit the grid to the contact.
        if u.iter().all(|x| x.u == [0.0; 2]) && shift == [0.0; 2] {
            extent = a_new;
        } else {
            let half = m / 2;
            let mut guard = 0;
            while a_new > extent * GROW && guard < 200 {
                guard += 1;
                merge_pairs(&mut u, extent, a);
                u[half..].fill(Val::default());
                extent *= 2.0;
            }
            while a_new <= 0.5 * extent && guard < 200 {
                guard += 1;
                for k in (0..half).rev() {
                    // The halves of a cell have limits of their own: neither is on it.
                    let x = Val { on: false, ..u[k] };
                    u[2 * k] = x;
                    u[2 * k + 1] = x;
                }
                extent *= 0.5;
                // Material beyond the new grid leaves contact in this increment anyway.
                a = a.min(extent);
            }
        }
        // The radius at the last step, min(√(R*δ), X), is `a` with the new extent.
        h.grid_mut().head.extent = extent;
        self.store(c, h, &u, [0.0; 2]);
        give_back(u);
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
        let d = k.overlap;
        if !COARSE {
            let x = h.grid().head.extent;
            if a > x * GROW || a <= 0.5 * x {
                self.regrid(c, h, a);
            }
        }
        let (m, extent, a_old, cap) = {
            let hd = h.grid().head;
            let m_all = hd.meta.m as usize;
            let m = if COARSE { m_all / 2 } else { m_all };
            (m, hd.extent, hd.radius(c), hd.meta.cap as usize)
        };
        let a = a.min(extent);
        let dx = extent / m as f64;
        let inv_dx = m as f64 / extent;
        let last = (((a_old.max(a) * inv_dx) as usize) + 1).min(m);
        if last > cap {
            h.set_cap(last.next_multiple_of(2));
        }
        let lambda = self.lambda();
        let inv3r = c.inv_r_star * (1.0 / 3.0);
        let kcell = 8.0 * self.g_star;
        let q = self.quantum(c, extent);
        let big_l = q * (FIX / (1.5 * (1.0 + 1e-5)));
        let mut g = h.grid_mut();
        let n = k.normal;
        let t1 = glam::DVec3::from_array(g.head.t1);
        let t2 = n.cross(t1);
        let du = [k.du_t.dot(t1), k.du_t.dot(t2)];
        let d_old = g.head.d;
        let mut t = [0.0; 2];
        let mut slip_work = 0.0;
        let mut stuck = 0usize;
        // Cells fully in contact before and after the increment: the fast path.
        let full = ((a_old.min(a) * inv_dx) as usize).min(m);
        let c3 = dx * dx * inv3r;
        let shift = [g.head.shift[0] + du[0], g.head.shift[1] + du[1]];
        let lazy = lazy_start(g.head, COARSE, shift, full, [lambda, d, q, big_l]);
        let lazy_ok = lazy.is_some();
        let first = match lazy {
            Some((tl, n)) => {
                t = tl;
                stuck += n;
                n
            }
            None => 0,
        };
        // A full pass folds the whole quanta of the shift into the fixed cells (exact: integers),
        // rewriting each of them.
        let fold = !lazy_ok && q > 0.0 && shift[0].abs().max(shift[1].abs()) >= 0.5 * q;
        let enc = if fold {
            [
                shift[0] - (shift[0] / q).round() * q,
                shift[1] - (shift[1] / q).round() * q,
            ]
        } else {
            shift
        };
        let pass = WordPass {
            du,
            shift,
            enc,
            q,
            inv_q: if q > 0.0 { 1.0 / q } else { 0.0 },
            lambda,
            d,
            d_old,
            c3,
            fold,
        };
        // Coarse: the words before the step are kept (in cache, not in the history), so that a
        // step that does not slip everywhere can be redone on the fine grid from that state.
        if COARSE {
            SAVED.with_borrow_mut(|(w, mk)| {
                w.clear();
                w.extend_from_slice(&g.cells[..last]);
                mk.clear();
                mk.extend_from_slice(g.mask);
            });
        }
        let mut idx = first;
        // Re-evaluate the prefix on a full pass: it extends while cells keep their margin.
        if !COARSE && !lazy_ok {
            let walk = prefix_walk(&pass, &mut g, full);
            idx = walk.next;
            t = [t[0] + walk.t[0], t[1] + walk.t[1]];
            slip_work += walk.work;
            stuck += walk.stuck;
        }
        let sums = full_cells(&pass, &mut g, idx, full);
        let lanes = |x: [f64; 4]| (x[0] + x[1]) + (x[2] + x[3]);
        t = [t[0] + lanes(sums.tx), t[1] + lanes(sums.ty)];
        slip_work += lanes(sums.work);
        stuck += sums.stuck;
        t = [t[0] * dx, t[1] * dx];
        slip_work *= kcell * dx;
        let rim = Rim {
            dx,
            a_old,
            a,
            d_old,
            inv3r,
            kcell,
            full_old: (a_old * inv_dx) as usize,
        };
        rim.pass(
            &pass,
            &mut g,
            full,
            last,
            &mut t,
            &mut slip_work,
            &mut stuck,
        );
        if COARSE && stuck > 0 {
            SAVED.with_borrow(|(w, mk)| {
                g.cells[..last].copy_from_slice(w);
                g.mask.copy_from_slice(mk);
            });
            self.refine(c, h);
            return None;
        }
        let t = [kcell * t[0], kcell * t[1]];
        (g.head.d, g.head.shift) = (d, enc);
        let cap = self.friction * n_el;
        let cap_slide = cap * (1.0 - 1e-9);
        let mut out = LawOut {
            sliding: stuck == 0 || t[0] * t[0] + t[1] * t[1] >= cap_slide * cap_slide,
            friction_work: slip_work,
            // The contact force on j opposes the load that displaces j.
            ft: -(t1 * t[0] + t2 * t[1]),
            ..LawOut::default()
        };
        self.normal_out(c, k, a, n_el, &mut out);
        if !COARSE && stuck == 0 && self.sliding_pairs {
            self.coarsen(c, h);
        }
        Some(out)
    }

    /// Onto the grid of pairs of cells, in the first half, when every cell slips: each pair
    /// holds the average of its two cells over their widths in contact, so T is kept.
    fn coarsen(&self, c: &PairConst, h: &mut MdHistory) {
        let shift = h.grid().head.shift;
        let (mut u, _) = self.decoded(c, h);
        let (extent, a) = {
            let hd = h.grid().head;
            (hd.extent, hd.radius(c))
        };
        merge_pairs(&mut u, extent, a);
        let half = u.len() / 2;
        let q = self.quantum(c, extent);
        let inv_q = if q > 0.0 { 1.0 / q } else { 0.0 };
        let mut g = h.grid_mut();
        g.head.meta.flags |= COARSE;
        for (j, x) in u.iter().enumerate().take(half.min(g.cells.len())) {
            let l = (x.u[0] * x.u[0] + x.u[1] * x.u[1]).sqrt();
            if x.on && l > 0.0 {
                g.cells[j] = to_direction(x.u, l);
            } else {
                g.cells[j] = to_fixed([(x.u[0] - shift[0]) * inv_q, (x.u[1] - shift[1]) * inv_q]);
            }
            g.set_on_limit(j, x.on && l > 0.0);
        }
        give_back(u);
    }

    /// Back from the grid of pairs to the fine grid, at the state of the last step: each cell
    /// takes its pair's direction, at its own share of the pair's Coulomb limit (every pair was
    /// slipping, so each cell is on its own limit), which keeps ∫u dx of every pair exactly.
    pub(super) fn refine(&self, c: &PairConst, h: &mut MdHistory) {
        let shift = h.grid().head.shift;
        let (u, sc) = self.decoded(c, h);
        let hd = *h.grid().head;
        let m = hd.meta.m as usize;
        let dx = hd.extent / m as f64;
        // Width in contact and Coulomb limit of fine cell k.
        let cell = |k: usize| {
            let xl = k as f64 * dx;
            let w = (hd.radius(c) - xl).clamp(0.0, dx);
            let lim = part_limit(sc.lambda, hd.d, xl, xl + w, sc.inv3r);
            (w, if w > 0.0 { lim } else { 0.0 })
        };
        let mut fine = FINE.with_borrow_mut(std::mem::take);
        fine.clear();
        fine.resize(m, Val::default());
        for (j, x) in u.iter().enumerate().take(m / 2) {
            let uc = x.u;
            let ((w0, l0), (w1, l1)) = (cell(2 * j), cell(2 * j + 1));
            let wl = w0 * l0 + w1 * l1;
            if wl > 0.0 {
                let f = (w0 + w1) / wl;
                let (f0, f1) = (l0 * f, l1 * f);
                // Cells of a pair on its limit are on their own limits.
                fine[2 * j] = Val {
                    u: [uc[0] * f0, uc[1] * f0],
                    on: x.on,
                };
                fine[2 * j + 1] = Val {
                    u: [uc[0] * f1, uc[1] * f1],
                    on: x.on,
                };
            }
        }
        give_back(u);
        h.grid_mut().head.meta.flags &= !COARSE;
        self.store(c, h, &fine, shift);
        FINE.with_borrow_mut(|f| *f = fine);
    }
}

impl MdLaw {
    /// Writes the field `u` (m) into the grid of `h` as fixed cells, without shift.
    pub(super) fn store_grid(&self, c: &PairConst, h: &mut MdHistory, u: &[[f64; 2]]) {
        let v: Vec<Val> = u.iter().map(|&u| Val { u, on: false }).collect();
        self.store(c, h, &v, [0.0; 2]);
    }

    /// Tangential load T in the frame (N): Σ 8G* w u over the cells (both halves).
    pub(super) fn grid_load(&self, c: &PairConst, h: &MdHistory) -> [f64; 2] {
        let g = h.grid();
        let sc = Scale::of(self, c, g.head);
        let mut t = [0.0; 2];
        for k in 0..sc.m {
            let w = sc.width(k);
            if w <= 0.0 {
                break;
            }
            let u = sc.value(&g, k);
            t = [t[0] + w * u[0], t[1] + w * u[1]];
        }
        let k = 8.0 * self.g_star;
        [k * t[0], k * t[1]]
    }

    /// ∫₀ᵃ |u|² dx over the grid of `h` (m³).
    pub(super) fn grid_energy(&self, c: &PairConst, h: &MdHistory) -> f64 {
        let g = h.grid();
        let sc = Scale::of(self, c, g.head);
        (0..sc.m)
            .map(|k| {
                let u = sc.value(&g, k);
                sc.width(k) * (u[0] * u[0] + u[1] * u[1])
            })
            .sum()
    }
}

/// Whether the lazy prefix of `hd` holds for a step that makes the shift `shift` (m), the cells
/// `..full` fully in contact before and after it, `[λ, δ, q, λX²/R*]` (m but λ): if so its load
/// (m) and its cell count (the age counted); if not, on the fine grid, the start of a full pass.
/// It holds while its cells stay fully in contact and the contact has not moved farther than
/// their margin plus the rise of their limits, λ (δ − δ_ref), and while the shift stays within
/// half the largest limit. The motion since the last full pass is the shift to within the half
/// quantum (per component) that pass left: the room is reduced by a quantum.
#[inline(always)]
fn lazy_start(
    hd: &mut GridHead,
    coarse: bool,
    shift: [f64; 2],
    full: usize,
    [lambda, d, q, big_l]: [f64; 4],
) -> Option<([f64; 2], usize)> {
    let ok = !coarse
        && hd.meta.lazy > 0
        && (hd.meta.age as u32) < FULL_EVERY
        && (hd.meta.lazy as usize) <= full
        && lazy_allowed()
        && shift[0].abs().max(shift[1].abs()) <= 0.5 * big_l
        && {
            let room = lambda * (LAZY_MARGIN * hd.d_ref + (d - hd.d_ref)) - q;
            room > 0.0 && shift[0] * shift[0] + shift[1] * shift[1] <= room * room
        };
    if ok {
        hd.meta.age += 1;
        let nl = hd.meta.lazy as f64;
        let t = [
            hd.lazy_sum[0] + shift[0] * nl,
            hd.lazy_sum[1] + shift[1] * nl,
        ];
        return Some((t, hd.meta.lazy as usize));
    }
    if !coarse {
        (hd.meta.lazy, hd.meta.age) = (0, 0);
        (hd.lazy_sum, hd.d_ref) = ([0.0; 2], d);
    }
    None
}

/// What a full pass's walk over the prefix did: the cell where it stopped, the load (m) and slip
/// work (m²) of the cells it stepped, and how many stuck.
struct Walk {
    next: usize,
    t: [f64; 2],
    work: f64,
    stuck: usize,
}

/// The full pass's walk over the cells fully in contact from the first: each cell stepped until
/// one slips or keeps less than LAZY_MARGIN λδ to its limit; those that keep it become the lazy
/// prefix of `g` (their fixed parts summed into its `lazy_sum`).
#[inline(always)]
fn prefix_walk(p: &WordPass, g: &mut GridMut, full: usize) -> Walk {
    let floor = LAZY_MARGIN * p.lambda * p.d;
    let mut w = Walk {
        next: 0,
        t: [0.0; 2],
        work: 0.0,
        stuck: 0,
    };
    while w.next < full {
        let kf = w.next as f64;
        let lim = (p.lambda * (p.d - p.c3 * (3.0 * kf * (kf + 1.0) + 1.0))).max(0.0);
        let mv = step_cell(p, g, w.next);
        w.t = [w.t[0] + mv.v[0], w.t[1] + mv.v[1]];
        w.next += 1;
        if mv.on {
            w.work += mv.work;
            break;
        }
        w.stuck += 1;
        let room = lim - floor;
        let v = mv.v;
        if room > 0.0 && v[0] * v[0] + v[1] * v[1] <= room * room {
            let s = fixed(g.cells[w.next - 1]);
            g.head.meta.lazy = w.next as u16;
            g.head.lazy_sum = [
                g.head.lazy_sum[0] + s[0] * p.q,
                g.head.lazy_sum[1] + s[1] * p.q,
            ];
        } else {
            break;
        }
    }
    w
}

/// The cells `idx..full` of `g` (fully in contact) four at a time (AVX2), the rest by the scalar
/// pass in the same four lanes: the same numbers either way.
#[inline(always)]
fn full_cells(p: &WordPass, g: &mut GridMut, idx: usize, full: usize) -> WordSums {
    let mut sums = WordSums::default();
    let mut k = p.run(&mut g.cells[..], &mut g.mask[..], idx, full, &mut sums);
    while k < full {
        let mv = step_cell(p, g, k);
        let j = (k - idx) % 4;
        sums.tx[j] += mv.v[0];
        sums.ty[j] += mv.v[1];
        sums.work[j] += mv.work;
        sums.stuck += !mv.on as usize;
        k += 1;
    }
    sums
}

/// Returns a decoded field's buffer to the thread for reuse.
fn give_back(u: Vec<Val>) {
    FIELD.with_borrow_mut(|f| *f = u);
}

/// Merges the cells `u` in pairs into the first half: each pair holds the average of its two
/// cells over their widths in contact at radius `a` on a grid of extent `extent` (m), so ∫u dx is
/// kept, and is on its limit (the pair's is the widths' average of theirs) if both cells in
/// contact are (the second half is left as it is).
fn merge_pairs(u: &mut [Val], extent: f64, a: f64) {
    let m = u.len();
    let dx = extent / m as f64;
    let w = |k: usize| (a - k as f64 * dx).clamp(0.0, dx);
    for j in 0..m / 2 {
        let (w0, w1) = (w(2 * j), w(2 * j + 1));
        let (c0, c1) = (u[2 * j], u[2 * j + 1]);
        let (u0, u1) = (c0.u, c1.u);
        u[j] = if w0 + w1 > 0.0 {
            Val {
                u: [
                    (u0[0] * w0 + u1[0] * w1) / (w0 + w1),
                    (u0[1] * w0 + u1[1] * w1) / (w0 + w1),
                ],
                on: (c0.on || w0 <= 0.0) && (c1.on || w1 <= 0.0),
            }
        } else {
            Val::default()
        };
    }
}

/// What the cells at the rim of the contact (partly in contact before or after the increment)
/// need: the cell width and the radii before and after (m), the overlap before (m), 1/(3R*)
/// (1/m), the stiffness 8G* (Pa), and the cells fully in contact before.
struct Rim {
    dx: f64,
    a_old: f64,
    a: f64,
    d_old: f64,
    inv3r: f64,
    kcell: f64,
    full_old: usize,
}

impl Rim {
    /// Steps the cells `first..last`: material entering or leaving contact, each cell's limit
    /// over its part in contact; their load added to `t`, their slip work to `slip_work` (J),
    /// the cells that stick counted in `stuck`.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn pass(
        &self,
        p: &WordPass,
        g: &mut GridMut,
        first: usize,
        last: usize,
        t: &mut [f64; 2],
        slip_work: &mut f64,
        stuck: &mut usize,
    ) {
        let Rim {
            dx,
            a_old,
            a,
            d_old,
            inv3r,
            kcell,
            full_old,
        } = *self;
        let (du, d, lambda) = (p.du, p.d, p.lambda);
        for idx in first..last {
            let xl = idx as f64 * dx;
            let w_old = (a_old - xl).clamp(0.0, dx);
            let w_new = (a - xl).clamp(0.0, dx);
            if w_new <= 0.0 {
                // Out of contact: forget.
                g.cells[idx] = p.fixed([0.0; 2]);
                g.set_on_limit(idx, false);
                continue;
            }
            let w = g.cells[idx];
            let plain = if g.on_limit(idx) {
                let lim_old = if idx < full_old {
                    let kf = idx as f64;
                    (lambda * (d_old - p.c3 * (3.0 * kf * (kf + 1.0) + 1.0))).max(0.0)
                } else if w_old > 0.0 {
                    part_limit(lambda, d_old, xl, xl + w_old, inv3r)
                } else {
                    0.0
                };
                let u = on_limit(w, lim_old);
                [u[0] + du[0], u[1] + du[1]]
            } else {
                let s = fixed(w);
                [s[0] * p.q + p.shift[0], s[1] * p.q + p.shift[1]]
            };
            // Both outcomes of each test are computed and one is selected: whether a cell enters
            // and whether it slips differ from contact to contact, and mispredicted branches
            // here cost more than the arithmetic.
            let select = std::hint::select_unpredictable::<f64>;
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
            let v = [
                select(entering, plain[0] * f_old + phi * du[0] * f_new, plain[0]),
                select(entering, plain[1] * f_old + phi * du[1] * f_new, plain[1]),
            ];
            let lim = part_limit(lambda, d, xl, xl + w_new, inv3r);
            let v2 = v[0] * v[0] + v[1] * v[1];
            if v2 > lim * lim {
                let vl = v2.sqrt();
                let sc = lim / vl;
                *slip_work += kcell * w_new * lim * (vl - lim);
                g.cells[idx] = to_direction(v, vl);
                g.set_on_limit(idx, true);
                t[0] += w_new * v[0] * sc;
                t[1] += w_new * v[1] * sc;
            } else {
                *stuck += 1;
                g.cells[idx] = p.fixed(v);
                g.set_on_limit(idx, false);
                t[0] += w_new * v[0];
                t[1] += w_new * v[1];
            }
        }
    }
}

#[cfg(test)]
mod words {
    use super::*;

    #[test]
    fn a_direction_is_held_to_two_billionths_of_a_radian() {
        for i in 0..3600 {
            let th = (i as f64 + 0.37) * std::f64::consts::PI / 1800.0 - std::f64::consts::PI;
            let v = [2.5 * th.cos(), 2.5 * th.sin()];
            let u = on_limit(to_direction(v, 2.5), 1.5);
            let back = u[1].atan2(u[0]);
            let err = (back - th + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI)
                - std::f64::consts::PI;
            assert!(err.abs() < 2e-9, "angle {th}: error {err}");
            let len = (u[0] * u[0] + u[1] * u[1]).sqrt();
            assert!((len - 1.5).abs() < 1e-15, "length {len}");
        }
    }

    #[test]
    fn fixed_cells_round_to_the_quantum_and_stay_in_range() {
        for s in [
            [0.4, -0.6],
            [12345.49, -32767.0],
            [-1.0e5, 5.0e4],
            [f64::NAN, 3.0],
        ] {
            let back = fixed(to_fixed(s));
            if s[0].is_finite() && s[0].abs() <= FIX && s[1].abs() <= FIX {
                assert!((back[0] - s[0]).abs() <= 0.5 && (back[1] - s[1]).abs() <= 0.5);
            } else {
                assert!(back[0].abs() <= FIX && back[1].abs() <= FIX);
            }
        }
        // Out of range: scaled back along its direction.
        let b = fixed(to_fixed([-1.0e5, 5.0e4]));
        assert_eq!(b, [-32767.0, 16384.0]);
    }
}
