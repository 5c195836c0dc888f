//! The `mindlin-deresiewicz` law: Hertz normal force and the tangential response of two rough
//! elastic spheres under arbitrarily varying normal and tangential loads (Mindlin & Deresiewicz
//! 1953), by the method of dimensionality reduction (MDR; Popov & Heß 2015, *Method of
//! Dimensionality Reduction in Contact Mechanics and Friction*, ch. 3 and 7).
//!
//! The contact is a row of independent springs on x ∈ [−a, a], pressed by the profile x²/R*: a
//! spring at x touches while δ > x²/R*, has normal force E*(δ − x²/R*) and tangential stiffness
//! 4G* per unit length, and obeys Coulomb's law on its own, |4G* u(x)| ≤ μE*(δ − x²/R*). A spring
//! entering contact starts unstressed; one that leaves forgets. Integrated, this is exactly Hertz's
//! N, Cattaneo–Mindlin virgin loading, Masing unloading and reloading, nested loops with memory and
//! wiping-out, and every ratio dT/dN; in 3D each spring's displacement is a vector in the tangent
//! plane (radial return onto a circular limit), stored in a frame (t1, t2 = n × t1) that turns
//! with the contact.
//!
//! Two representations of the field u(x), by symmetry on [0, a] only:
//! - [`line`]: while every tangential increment lies along one direction (every 1D path and every
//!   contact of a 2D monolayer), u is held *exactly* as pieces affine in x², which every rule of
//!   the law keeps;
//! - [`grid`]: from the first increment off that line, M cells over [0, X] with X doubled or halved
//!   as a grows or shrinks (between M/2 and M cells in contact, memory fixed); a contact in full
//!   sliding is held on M/2 pairs of cells until a pair sticks.
//!
//! Both skip the inner springs that cannot slip before the next full pass (a *lazy prefix* that
//! moves as one; exact, not an approximation). The four-cells-at-a-time radial returns are in
//! [`crate::simd`]. The formulation, its proofs of exactness, the convergence tables and the choice
//! of M = 64 are in `docs/contact-law.md`.

mod grid;
mod line;
#[cfg(test)]
mod tests;

use crate::law::{rotate_tangent, Kinematics, Law, LawOut, PairConst, Stiffness};
use crate::simd::prefetch_lines;
use glam::DVec3;
use serde::{Deserialize, Serialize};

/// A contact radius up to this factor above the grid extent is treated as the extent (the sliver
/// beyond is ignored): round-off in a force-controlled overlap must not trigger a merge.
const GROW: f64 = 1.0 + 1e-6;

/// Default number of cells M (see the convergence study in docs/contact-law.md).
pub const DEFAULT_CELLS: usize = 64;

/// Whether `m` is a number of cells the grid accepts: even (cells merge in pairs), in [4, 1024].
pub fn cells_allowed(m: usize) -> bool {
    m.is_multiple_of(2) && (4..=1024).contains(&m)
}

/// The `mindlin-deresiewicz` law.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MdLaw {
    /// Effective modulus E* (Pa).
    pub e_star: f64,
    /// Effective shear modulus G* (Pa), docs/physics.md's convention (no-slip stiffness 8G*a).
    pub g_star: f64,
    /// Friction coefficient μ.
    pub friction: f64,
    /// Cells M over the grid (between M/2 and M are in contact); even, ≥ 4.
    pub cells: usize,
    /// Viscous normal damping as a fraction of critical (as in the spring laws); 0 disables it.
    pub viscous_damping: f64,
    /// Whether contacts in full sliding are held on the grid of pairs (docs/contact-law.md; default
    /// true); false keeps every step on the M cells.
    pub sliding_pairs: bool,
}

/// History of a `mindlin-deresiewicz` contact; `Default` is a fresh contact. Its 160 bytes are
/// aligned to 32 so that each history spans three cache lines, never four.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[repr(align(32))]
pub struct MdHistory {
    /// First axis of the tangent-plane frame (unit); t2 = n × t1.
    pub t1: DVec3,
    /// Extent X of the cell grid (m).
    pub extent: f64,
    /// Contact radius a at the last step (m).
    pub a: f64,
    /// Tangential displacement of each cell's springs in the frame (t1, t2) (m); for the first
    /// `lazy` cells without `pending`.
    pub u: Vec<[f64; 2]>,
    /// Inner cells (on a line: pieces) that cannot slip before the next full pass: they all move
    /// with the contact, so their common increment is accumulated in `pending` instead of being
    /// applied one by one.
    pub lazy: u32,
    /// Steps since the last full pass.
    pub age: u32,
    /// Displacement not yet applied to the lazy cells, in the frame (m); on a line, `pending[0]`
    /// along `dir`.
    pub pending: [f64; 2],
    /// Σ u over the lazy cells, without `pending` (m); on a line, `lazy_sum[0]` = ∫ s dx over the
    /// lazy pieces (m²).
    pub lazy_sum: [f64; 2],
    /// Overlap at the last full pass (m).
    pub d_ref: f64,
    /// Whether the field is held on the cell grid; until then it is held exactly on `line`.
    pub on_grid: bool,
    /// Direction (unit, in the frame) of every displacement while the history is on a line;
    /// zero while the field is zero.
    pub dir: [f64; 2],
    /// The field while every displacement is along `dir`, innermost piece first.
    pub line: Vec<LinePiece>,
    /// Whether the grid's cells are held in pairs, in the first half of `u`, while every cell
    /// slips (docs/contact-law.md, "Full sliding").
    pub coarse: bool,
}

/// One piece of a field held exactly: on [x0, x1] (x0 the previous piece's end, or 0) the
/// springs at radius x are displaced by (p + q x²) along the history's direction.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LinePiece {
    /// Outer end x1 of the piece (m).
    pub x1: f64,
    /// Constant part p (m).
    pub p: f64,
    /// Coefficient q of x² (1/m).
    pub q: f64,
}

impl LinePiece {
    /// Displacement at y = x² (m).
    #[inline(always)]
    fn at(&self, y: f64) -> f64 {
        self.p + self.q * y
    }
    /// ∫ (p + q x²) dx over [x0, x1] (m²).
    #[inline(always)]
    fn integral(&self, x0: f64, x1: f64) -> f64 {
        let dx = x1 - x0;
        self.p * dx + self.q * dx * (x1 * x1 + x1 * x0 + x0 * x0) * (1.0 / 3.0)
    }
}

/// An increment whose component across the line is at most this fraction of it stays on the line
/// (projected onto it: an error of at most 1e-9 of the increment, the laboratory's force
/// tolerance). Tighter, the round-off of a force-controlled solve (measured up to 7e-12) would
/// move a 1D laboratory path onto the grid.
const LINE_TOL: f64 = 1e-9;

/// Most pieces a field held on a line keeps: the field of a path with that many open turning
/// points; beyond, the two closest pieces are merged (keeping their force).
pub const LINE_PIECES: usize = 32;

/// Three-point Gauss–Legendre rule on [−1, 1]: exact for polynomials of degree 5.
const GAUSS: [(f64, f64); 3] = [
    (-0.774_596_669_241_483_4, 5.0 / 9.0),
    (0.0, 8.0 / 9.0),
    (0.774_596_669_241_483_4, 5.0 / 9.0),
];

thread_local! {
    /// The cells of the grid of pairs before a step (reused: no allocation per step).
    static SAVED: std::cell::RefCell<Vec<[f64; 2]>> = const { std::cell::RefCell::new(Vec::new()) };
    /// The pieces being built by one call (reused: no allocation per step).
    static SCRATCH: std::cell::RefCell<Vec<LinePiece>> = const { std::cell::RefCell::new(Vec::new()) };
}

impl MdHistory {
    /// Applies the pending displacement to the lazy cells and ends the lazy period.
    fn flush(&mut self) {
        let p = self.pending;
        for u in self.u[..self.lazy as usize].iter_mut() {
            *u = [u[0] + p[0], u[1] + p[1]];
        }
        self.lazy = 0;
        self.pending = [0.0; 2];
        self.lazy_sum = [0.0; 2];
    }

    /// Applies the pending displacement to the lazy pieces of a line and ends the lazy period.
    fn flush_line(&mut self) {
        let p = self.pending[0];
        for pc in self.line[..self.lazy as usize].iter_mut() {
            pc.p += p;
        }
        self.lazy = 0;
        self.pending = [0.0; 2];
        self.lazy_sum = [0.0; 2];
    }

    /// ∫₀ᵃ s dx of a line (m²), the pending displacement of the lazy pieces included.
    fn line_load(&self) -> f64 {
        let k = self.lazy as usize;
        let mut x0 = if k > 0 { self.line[k - 1].x1 } else { 0.0 };
        let mut t = self.lazy_sum[0] + self.pending[0] * x0;
        for pc in &self.line[k..] {
            t += pc.integral(x0, pc.x1);
            x0 = pc.x1;
        }
        t
    }

    /// Piece i of a line, its pending displacement included.
    fn line_piece(&self, i: usize) -> LinePiece {
        let mut pc = self.line[i];
        if i < self.lazy as usize {
            pc.p += self.pending[0];
        }
        pc
    }

    /// Merges the cells in pairs into the first half of `u`: each pair holds the average of its
    /// two cells over their widths in contact at `a`, so ∫u dx is kept (the second half is left
    /// as it is).
    fn merge_pairs(&mut self) {
        let m = self.u.len();
        let dx = self.extent / m as f64;
        let w = |k: usize| (self.a - k as f64 * dx).clamp(0.0, dx);
        for j in 0..m / 2 {
            let (w0, w1) = (w(2 * j), w(2 * j + 1));
            let (u0, u1) = (self.u[2 * j], self.u[2 * j + 1]);
            self.u[j] = if w0 + w1 > 0.0 {
                [
                    (u0[0] * w0 + u1[0] * w1) / (w0 + w1),
                    (u0[1] * w0 + u1[1] * w1) / (w0 + w1),
                ]
            } else {
                [0.0; 2]
            };
        }
    }

    /// Onto the grid of pairs of cells, in the first half of `u`, when every cell slips.
    fn coarsen(&mut self) {
        self.merge_pairs();
        self.coarse = true;
    }

    /// The number of cells that hold the field: all of `u`, or its first half on the grid of
    /// pairs.
    fn active(&self) -> usize {
        if self.coarse {
            self.u.len() / 2
        } else {
            self.u.len()
        }
    }

    /// Displacement of cell k (m), pending included.
    fn cell(&self, k: usize) -> [f64; 2] {
        let u = self.u[k];
        if k < self.lazy as usize {
            [u[0] + self.pending[0], u[1] + self.pending[1]]
        } else {
            u
        }
    }
}

#[cfg(test)]
thread_local! {
    /// Tests switch the lazy prefix off to compare with the cell-by-cell update.
    static EAGER: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

#[inline]
fn lazy_allowed() -> bool {
    #[cfg(test)]
    {
        !EAGER.with(|e| e.get())
    }
    #[cfg(not(test))]
    {
        true
    }
}

/// Steps between full passes over the cells (the lazy prefix is re-evaluated).
const FULL_EVERY: u32 = 128;

/// A cell joins the lazy prefix when its margin to the Coulomb limit exceeds this fraction of
/// λδ (= δs, the slip distance): the prefix then stays valid until the contact has moved by that
/// much, checked at every step.
const LAZY_MARGIN: f64 = 0.05;

/// Coulomb limit (m) of the springs of a cell's part [xl, xr] in contact: λ times the average of
/// δ − x²/R* over it, with `inv3r` = 1/(3R*).
#[inline(always)]
fn part_limit(lambda: f64, d: f64, xl: f64, xr: f64, inv3r: f64) -> f64 {
    (lambda * (d - (xl * xl + xl * xr + xr * xr) * inv3r)).max(0.0)
}

/// A unit vector perpendicular to `n`, from the coordinate axis least aligned with it.
fn perpendicular(n: DVec3) -> DVec3 {
    let a = n.abs();
    let e = if a.x <= a.y && a.x <= a.z {
        DVec3::X
    } else if a.y <= a.z {
        DVec3::Y
    } else {
        DVec3::Z
    };
    (e - n * n.dot(e)).normalize()
}

impl MdLaw {
    /// The law for a material pair with effective moduli and friction `mu`, at the default
    /// resolution.
    pub fn new(e_star: f64, g_star: f64, mu: f64, viscous_damping: f64) -> MdLaw {
        MdLaw {
            e_star,
            g_star,
            friction: mu,
            cells: DEFAULT_CELLS,
            viscous_damping,
            sliding_pairs: true,
        }
    }

    /// Tangential load T in the frame (N): Σ 8G* w u (both halves of the line).
    fn load(&self, h: &MdHistory) -> [f64; 2] {
        if !h.on_grid {
            let t = 8.0 * self.g_star * h.line_load();
            return [t * h.dir[0], t * h.dir[1]];
        }
        let m = h.active();
        if m == 0 {
            return [0.0; 2];
        }
        let dx = h.extent / m as f64;
        let mut t = [0.0; 2];
        for k in 0..m {
            let w = (h.a - k as f64 * dx).clamp(0.0, dx);
            if w <= 0.0 {
                break;
            }
            let u = h.cell(k);
            t[0] += w * u[0];
            t[1] += w * u[1];
        }
        let k = 8.0 * self.g_star;
        [k * t[0], k * t[1]]
    }
}

impl MdLaw {
    /// Normal force with viscous damping, and its work, into `out`.
    #[inline(always)]
    fn normal_out(&self, c: &PairConst, k: &Kinematics, a: f64, n_el: f64, out: &mut LawOut) {
        let mut fn_total = n_el;
        if self.viscous_damping > 0.0 {
            let kn = 2.0 * self.e_star * a;
            let fv = 2.0 * self.viscous_damping * (c.m_star * kn).sqrt() * k.overlap_rate;
            fn_total = (n_el + fv).max(0.0);
            out.viscous_work = (fn_total - n_el) * k.overlap_rate * k.dt;
        }
        out.fn_total = fn_total;
    }
}

impl Law for MdLaw {
    type History = MdHistory;

    #[inline]
    fn rotate(&self, h: &mut MdHistory, n: DVec3, twist: f64) {
        if h.u.is_empty() && h.line.is_empty() {
            return;
        }
        let t = rotate_tangent(h.t1, n, twist);
        // Keep the frame unit: rotate_tangent preserves length only to round-off.
        let l2 = t.length_squared();
        h.t1 = if (l2 - 1.0).abs() > 1e-12 {
            if l2 > 0.0 {
                t / l2.sqrt()
            } else {
                perpendicular(n)
            }
        } else {
            t
        };
    }

    // Inlined into the engine's loop over a block's contacts, so that the kinematics and the
    // result stay in registers (docs/performance.md).
    #[inline(always)]
    fn force(&self, c: &PairConst, k: &Kinematics, h: &mut MdHistory) -> LawOut {
        let d = k.overlap;
        if d <= 0.0 {
            *h = MdHistory::default();
            return LawOut::default();
        }
        if !h.on_grid {
            if let Some(out) = self.line_step(c, k, h) {
                return out;
            }
            self.move_to_grid(h);
        }
        let a = (c.r_star * d).sqrt();
        let n_el = 4.0 / 3.0 * self.e_star * a * d;
        let m = self.cells.max(4) & !1;
        if h.u.len() != m {
            *h = MdHistory {
                t1: perpendicular(k.normal),
                extent: a,
                u: vec![[0.0; 2]; m],
                on_grid: true,
                ..MdHistory::default()
            };
        }
        if h.coarse {
            if a > h.extent * GROW || a <= 0.5 * h.extent || !self.sliding_pairs {
                self.refine(h, c);
            } else if let Some(out) = self.grid_step::<true>(c, k, h, a, n_el) {
                return out;
            }
        }
        self.grid_step::<false>(c, k, h, a, n_el)
            .unwrap_or_default()
    }

    #[inline]
    fn prefetch(&self, h: &MdHistory) {
        // A line's pieces are few and stay in cache: prefetching them does not pay
        // (docs/performance.md).
        if !h.on_grid {
            return;
        }
        // The cells after the lazy prefix are read on every step: their first four cache lines
        // (16 cells; a contact that keeps its prefix updates 7 on average), in a fixed number of
        // instructions. The processor's own prefetcher follows the stream from there (sliding
        // contacts read about 12 lines); a loop up to the edge would end at a data-dependent exit,
        // which the processor mispredicts (docs/performance.md).
        if let Some(first) = h.u.get((h.lazy as usize).min(h.u.len().saturating_sub(1))) {
            prefetch_lines(first.as_ptr() as *const u8, 4);
        }
    }

    fn normal_force(&self, c: &PairConst, overlap: f64, _h: &MdHistory) -> f64 {
        if overlap <= 0.0 {
            return 0.0;
        }
        4.0 / 3.0 * self.e_star * (c.r_star * overlap).sqrt() * overlap
    }

    fn needs_mass(&self) -> bool {
        self.viscous_damping > 0.0
    }
    fn friction(&self) -> f64 {
        self.friction
    }

    fn mirror(&self, h: &mut MdHistory) {
        // n → −n makes t2 = n × t1 change sign; keep t1: u1 changes sign, u2 does not.
        for u in h.u.iter_mut() {
            u[0] = -u[0];
        }
        // On a line the pieces and their pending shift are along dir: only dir changes.
        h.dir[0] = -h.dir[0];
        if h.on_grid {
            h.pending[0] = -h.pending[0];
            h.lazy_sum[0] = -h.lazy_sum[0];
        }
    }

    fn stiffness(&self, c: &PairConst, overlap: f64, _h: &MdHistory) -> Stiffness {
        let a = (c.r_star * overlap.max(0.0)).sqrt();
        Stiffness {
            kn: 2.0 * self.e_star * a,
            kt: 8.0 * self.g_star * a,
        }
    }

    fn elastic_energy(&self, c: &PairConst, overlap: f64, h: &MdHistory) -> f64 {
        if overlap <= 0.0 {
            return 0.0;
        }
        let un = 0.4 * self.normal_force(c, overlap, h) * overlap;
        if !h.on_grid {
            let mut ut = 0.0;
            let mut x0 = 0.0;
            for i in 0..h.line.len() {
                let pc = h.line_piece(i);
                let (xm, hw) = (0.5 * (x0 + pc.x1), 0.5 * (pc.x1 - x0));
                for (g, wt) in GAUSS {
                    let x = xm + hw * g;
                    ut += wt * hw * pc.at(x * x).powi(2);
                }
                x0 = pc.x1;
            }
            return un + 4.0 * self.g_star * ut;
        }
        let m = h.active();
        let mut ut = 0.0;
        if m > 0 {
            let dx = h.extent / m as f64;
            for k in 0..m {
                let w = (h.a - k as f64 * dx).clamp(0.0, dx);
                let u = h.cell(k);
                ut += w * (u[0] * u[0] + u[1] * u[1]);
            }
        }
        // Both halves: 2 × ½ (4G* w) |u|².
        un + 4.0 * self.g_star * ut
    }

    fn tangential_force(&self, h: &MdHistory, n: DVec3) -> DVec3 {
        if h.u.is_empty() && h.line.is_empty() {
            return DVec3::ZERO;
        }
        let t = self.load(h);
        -(h.t1 * t[0] + n.cross(h.t1) * t[1])
    }
}
