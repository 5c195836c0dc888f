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
mod store;
#[cfg(test)]
mod tests;

use store::Line;
pub use store::MdHistory;

use crate::law::{rotate_tangent, Kinematics, Law, LawOut, PairConst, Stiffness};
use crate::simd::prefetch_lines;
use bytemuck::{Pod, Zeroable};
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

/// One piece of a field held exactly: on [x0, x1] (x0 the previous piece's end, or 0) the
/// springs at radius x are displaced by (p + q x²) along the history's direction.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, Pod, Zeroable)]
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
    /// The pieces being built by one call (reused: no allocation per step).
    static SCRATCH: std::cell::RefCell<Vec<LinePiece>> = const { std::cell::RefCell::new(Vec::new()) };
}

impl Line {
    /// Applies the pending displacement to the lazy pieces and ends the lazy period.
    fn flush_line(&mut self) {
        let p = self.pending;
        for pc in self.line[..self.lazy as usize].iter_mut() {
            pc.p += p;
        }
        self.lazy = 0;
        self.pending = 0.0;
        self.lazy_sum = 0.0;
    }

    /// ∫₀ᵃ s dx of the line (m²), the pending displacement of the lazy pieces included.
    fn line_load(&self) -> f64 {
        let k = self.lazy as usize;
        let mut x0 = if k > 0 { self.line[k - 1].x1 } else { 0.0 };
        let mut t = self.lazy_sum + self.pending * x0;
        for pc in &self.line[k..] {
            t += pc.integral(x0, pc.x1);
            x0 = pc.x1;
        }
        t
    }

    /// Piece i, its pending displacement included.
    fn line_piece(&self, i: usize) -> LinePiece {
        let mut pc = self.line[i];
        if i < self.lazy as usize {
            pc.p += self.pending;
        }
        pc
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
        let Some(t1) = h.t1_mut() else {
            return;
        };
        let t = rotate_tangent(DVec3::from_array(*t1), n, twist);
        // Keep the frame unit: rotate_tangent preserves length only to round-off.
        let l2 = t.length_squared();
        let t = if (l2 - 1.0).abs() > 1e-12 {
            if l2 > 0.0 {
                t / l2.sqrt()
            } else {
                perpendicular(n)
            }
        } else {
            t
        };
        *t1 = t.to_array();
    }

    // Inlined into the engine's loop over a block's contacts, so that the kinematics and the
    // result stay in registers (docs/performance.md).
    #[inline(always)]
    fn force(&self, c: &PairConst, k: &Kinematics, h: &mut MdHistory) -> LawOut {
        let d = k.overlap;
        if d <= 0.0 {
            h.clear();
            return LawOut::default();
        }
        if !h.on_grid() {
            let mut l = h.take_line();
            if let Some(out) = self.line_step(c, k, &mut l) {
                h.put_line(l);
                return out;
            }
            self.move_to_grid(c, h, &l);
            l.recycle();
        }
        let a = (c.r_star * d).sqrt();
        let n_el = 4.0 / 3.0 * self.e_star * a * d;
        let m = self.cells.max(4) & !1;
        if h.cells() != m {
            let head = store::GridHead {
                t1: perpendicular(k.normal).to_array(),
                extent: a,
                ..Zeroable::zeroed()
            };
            h.make_grid(m, m, head);
        }
        if h.coarse() {
            let x = h.grid().head.extent;
            if a > x * GROW || a <= 0.5 * x || !self.sliding_pairs {
                self.refine(c, h);
            } else if let Some(out) = self.grid_step::<true>(c, k, h, a, n_el) {
                return out;
            }
        }
        self.grid_step::<false>(c, k, h, a, n_el)
            .unwrap_or_default()
    }

    #[inline]
    fn prefetch(&self, h: &MdHistory) {
        // The record's first five cache lines (for 64 cells: header, mask and every cell), from
        // its address alone: reading its flags first would wait for the very line to fetch. A
        // fixed count, so that no branch depends on the data (docs/performance.md).
        if let Some(r) = h.record() {
            prefetch_lines(r.as_ptr() as *const u8, 5);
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
        h.mirror();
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
        if h.is_fresh() {
            return un;
        }
        if !h.on_grid() {
            let l = h.take_line();
            let mut ut = 0.0;
            let mut x0 = 0.0;
            for i in 0..l.line.len() {
                let pc = l.line_piece(i);
                let (xm, hw) = (0.5 * (x0 + pc.x1), 0.5 * (pc.x1 - x0));
                for (g, wt) in GAUSS {
                    let x = xm + hw * g;
                    ut += wt * hw * pc.at(x * x).powi(2);
                }
                x0 = pc.x1;
            }
            l.recycle();
            return un + 4.0 * self.g_star * ut;
        }
        // Both halves: 2 × ½ (4G* w) |u|².
        un + 4.0 * self.g_star * self.grid_energy(c, h)
    }

    fn tangential_force(&self, c: &PairConst, h: &MdHistory, n: DVec3) -> DVec3 {
        if h.is_fresh() {
            return DVec3::ZERO;
        }
        let (t1, t) = if h.on_grid() {
            (DVec3::from_array(h.grid().head.t1), self.grid_load(c, h))
        } else {
            let l = h.take_line();
            let t = 8.0 * self.g_star * l.line_load();
            let out = (l.t1, [t * l.dir[0], t * l.dir[1]]);
            l.recycle();
            out
        };
        -(t1 * t[0] + n.cross(t1) * t[1])
    }
}
