//! The `mindlin-deresiewicz` law: Hertz normal force and the tangential response of two rough
//! elastic spheres under arbitrarily varying normal and tangential loads (report §2.1; Mindlin &
//! Deresiewicz 1953).
//!
//! # Formulation: the method of dimensionality reduction
//!
//! We use the method of dimensionality reduction (MDR; Popov & Heß 2015, *Method of
//! Dimensionality Reduction in Contact Mechanics and Friction*, ch. 3 and 7): the contact of two
//! spheres is replaced by a row of independent springs on the line x ∈ [−a, a], pressed by the
//! equivalent profile g(x) = x²/R*. A spring at x is in contact when the overlap δ exceeds x²/R*;
//! its normal force per unit length is E* (δ − x²/R*) and its tangential stiffness per unit length
//! is 4G* (with G* as in physics.md, so that the total no-slip stiffness is 8G*a). Each spring
//! obeys Coulomb's law on its own: |4G* u(x)| ≤ μ E* (δ − x²/R*). A spring that comes into contact
//! starts with zero tangential displacement; one that leaves contact forgets its displacement.
//! Integrating gives exactly Hertz's N = (4/3) E* √R* δ^{3/2} and, for unidirectional tangential
//! histories under any variation of N, exactly the Cattaneo–Mindlin and Mindlin–Deresiewicz
//! solutions (virgin loading, Masing unloading and reloading, nested loops with their memory and
//! wiping-out, all ratios dT/dN; Popov & Heß prove the equivalence for axisymmetric profiles).
//! The memory of turning points is not bookkept: it is the displacement field u(x) itself, which
//! is why nested loops, their closure and their wiping-out come out without special cases.
//!
//! Why this rather than the alternatives the issue lists: the report's own nested-yield-surface
//! plasticity (Seridi & Dobry 1984) and Thornton–Yin both need explicit turning-point stacks whose
//! rules for varying N are approximations of their own and whose memory grows with the number of
//! open loops; the MDR state has a fixed size, has no special cases for N rising or falling at any
//! rate, and is exact in the continuum limit, so its only error is the discretization below, which
//! we measure.
//!
//! In 3D the tangential displacement of each spring is a vector in the tangent plane with the
//! isotropic Coulomb limit (radial return); for paths that turn in the tangent plane (L-shaped,
//! circular) this is the natural vector extension of the MDR (there is no closed form for those
//! paths to compare with), and it keeps |T| ≤ μN exactly. The springs' displacements are stored in
//! a frame (t1, t2 = n × t1) that turns with the contact: rotating the whole history is rotating
//! t1 by [`rotate_tangent`].
//!
//! # Paths along one direction: held exactly
//!
//! While every tangential increment of a contact lies along one direction e of its frame (every
//! 1D laboratory path, and every contact of a 2D monolayer, whose tangent stays in the plane), the
//! field is held exactly, with no discretization: u(x) = s(x) e with s affine in y = x² on each of
//! a few pieces [x_i, x_{i+1}]. Every operation keeps that form: a common increment shifts every
//! piece; a spring entering contact during an increment carries the share (a² − y)/(a² − a_old²)
//! of it (exact for δ and the displacement linear over the increment); a slipping spring sits on
//! its limit ±λ(δ − y/R*), itself affine in y; and the stick-slip boundaries are the roots of
//! affine functions of y. The slip work ∫ lim (|trial| − lim) dx is a degree-4 polynomial in x,
//! integrated exactly by a three-point Gauss rule. Adjacent pieces that hold the same function are
//! merged, so a piece is a turning point that is still open: a constant-N cycle holds two or three,
//! nested loops one more per open loop, and a loop that closes merges them again (the wiping-out).
//! Memory stays bounded: beyond [`LINE_PIECES`] pieces the two closest are merged, keeping their
//! force and first moment (a 1D path needs that many open turning points first). So these paths
//! meet their closed forms to round-off (tests: virgin, unloading, reloading curves and the energy
//! per cycle at every amplitude τ = 0.05 … 0.95 within 2e-11; varying-N paths within 1e-9).
//! The first increment off the line moves the history to the grid below (each cell taking the
//! exact average of the field over it), where it stays until the contact is lost.
//!
//! Why not the grid for everything: its error in the energy per cycle is set by how many cells the
//! slip annulus spans, which vanishes with the amplitude. With M = 64, measured against the closed
//! form: 40 % at τ = 0.05, 7 % at 0.1, 1 % at 0.25, 0.2 % at 0.5, below 0.1 % only from τ ≈ 0.75;
//! M = 128 still gives 8 % at τ = 0.05. The energy at small amplitude is the small-strain damping
//! of a granular material, so it has to be right.
//!
//! # Paths that turn: the cell grid
//!
//! By symmetry only x ∈ [0, a] is stored, in M cells of equal width covering [0, X]; X is doubled
//! (pairs of cells merged, conserving ∫u dx) when a grows past it and halved (cells split, exact)
//! when a falls to X/2, so between M/2 and M cells are always in contact and the memory is fixed
//! (a grid holding no displacement is simply refitted to X = a, exactly):
//! 16 M bytes of displacements plus 48 bytes. A cell partly in contact uses the exact average of
//! the Coulomb limit over its part in contact, so the sum of the cell limits is exactly μN and
//! |T| ≤ μN holds to round-off. Material entering a cell during an increment enters with zero
//! displacement when the overlap reaches it and then carries its share of the increment (exact
//! when δ and the displacement vary linearly over the increment); the cell's displacement is the
//! width average.
//!
//! Convergence study of the grid (`md::tests::convergence_table`, a 1D path forced onto the grid;
//! constant N, glass beads R* = 0.5 mm, N = 1 N, μ = 0.32): relative error of the virgin curve
//! (max over 0 < T < 0.99 μN, 400 steps), of the unloading curve from T* = 0.8 μN, and of the
//! energy per cycle at τ = 0.8, against the closed forms of physics.md:
//!
//! | cells M | virgin | unloading | energy per cycle |
//! | ---: | ---: | ---: | ---: |
//! | 8 | 5.4e-3 | 9.5e-3 | 1.5e-2 |
//! | 16 | 1.4e-3 | 2.4e-3 | 3.0e-3 |
//! | 32 | 3.6e-4 | 6.5e-4 | 1.5e-3 |
//! | 64 | 8.5e-5 | 1.4e-4 | 6.6e-5 |
//! | 128 | 2.2e-5 | 4.4e-5 | 1.6e-4 |
//!
//! (energy: against the closed form at the amplitude actually reached.)
//! The curve errors fall as M⁻² (cells in contact between M/2 and M); the cycle energy depends on
//! where the stick-slip circle falls inside a cell and is not monotone. The default is M = 64, the
//! smallest with every error within 0.1 % at this amplitude (virgin 0.009 %, unloading 0.014 %,
//! energy 0.007 %; at smaller amplitudes the energy is worse, above). These are for a grid fitted to the contact (a = X, as after any normal loading
//! without tangential displacement); a contact that grew under tangential load by a factor of 2 in
//! radius has between M/2 and M cells in contact, with up to four times these errors.
//!
//! What the default has to resolve now are the paths that turn, which have no closed form
//! (`md::tests::turning_paths_converge`): an L-shaped path (0.6 δs along t1, then 0.6 δs along
//! t2) and a circle of radius δs/2 (two turns), at constant N, against M = 1024; the largest
//! |T − T_ref| over each path (of μN) and the work of the circle's second turn:
//!
//! | cells M | L path | circle | work of a turn | ns per call |
//! | ---: | ---: | ---: | ---: | ---: |
//! | 16 | 1.4e-3 | 2.4e-3 | 2.5e-2 | 62 |
//! | 32 | 3.5e-4 | 7.5e-4 | 7.5e-3 | 74 |
//! | 64 | 8.7e-5 | 1.7e-4 | 1.6e-3 | 99 |
//! | 128 | 2.2e-5 | 1.2e-4 | 1.2e-3 | 152 |
//! | 256 | 5.5e-6 | 1.7e-5 | 1.8e-4 | |
//!
//! (ns per call: `examples/md_cost.rs`, one call on a circle of radius δs/2, median of five runs
//! of 200,000 calls; the exact line on a sine along one axis of the same amplitude: 89 ns.)
//! M = 64 keeps the forces within 2e-4 of μN and the work of a turn within 0.2 %; M = 32 would
//! leave that work 0.75 % off.
//!
//! What M costs in the engine (`conbal bench --law mindlin-deresiewicz --cells M`, the 3D
//! triaxial benchmark of 8000 spheres, one thread, three rounds alternating with
//! `hertz-mindlin`; median ratio to it; on an AMD EPYC before the fixed-length prefetches and the
//! inlined call, which brought M = 64 to 3.0× on an Intel Xeon, and the grid of pairs and the
//! branch-free pass to 2.6×): M = 8: 2.75×, 16: 3.0×, 32: 3.7×,
//! 64: 4.4×. Below M = 64 the gain is bought with the accuracy above; `contact.cells` sets it per
//! scenario.
//!
//! # Full sliding: the grid of pairs
//!
//! When a step leaves every cell slipping (full sliding, |T| = μN), the field is λ(δ − x²/R*)
//! ê(x): every magnitude is known exactly and only the directions ê are free. The history then
//! moves onto the grid of M/2 pairs of cells (each the average of its two cells over their
//! widths in contact, so T is kept exactly), and its steps are computed there while every pair
//! slips. The first step in which a pair sticks is redone on the fine grid from the state before
//! it (kept for the step in a per-thread buffer, not in the history): each cell takes its pair's
//! direction at its own Coulomb limit (every pair was slipping), which keeps ∫u dx of every pair;
//! a re-grid returns to the fine grid first in the same way. Along one direction (a 1D path on
//! the grid) the pairs are exact; when a sliding contact turns, the directions lag by each
//! cell's own limit and the pairs resolve them as M/2 cells would
//! (`md::tests::sliding_on_pairs_is_accurate`, constant N except the last path, against
//! M = 1024 throughout, largest |T − T_ref| of μN):
//!
//! | path | M = 64 | M = 64 with pairs | M = 32 |
//! | :--- | ---: | ---: | ---: |
//! | L while sliding: 3 δs along t1, then 3 δs along t2 | 8.4e-5 | 2.2e-4 | 3.4e-4 |
//! | circle of radius 2 δs, two turns | 8.4e-5 | 2.2e-4 | 3.4e-4 |
//! | work of the circle's second turn (relative) | 7.4e-6 | 3.0e-5 | 3.0e-5 |
//! | slow turn (0.8π over 8 δs), N varying by ±30 % | 3.6e-3 | 3.6e-3 | 9.3e-3 |
//!
//! and unloading after 2 δs of sliding meets the Mindlin–Deresiewicz closed form within 1.7e-4
//! of μN. The pairs stay well within the 0.1 % that chose M = 64, and they halve the cells that
//! contacts in full sliding update: in the 3D engine benchmark 28 % of the calls are in full
//! sliding, 99.7 % of them after another one, and on pairs they update 23.6 cells instead of
//! about 46 (the benchmark 5–8 % faster). (The last row is the grid's largest error measured: N
//! varying while the contact slides makes the grid double as the contact grows, leaving M/2 to M
//! cells in contact; the exact line avoids it for 1D paths.)
//!
//! # Cost
//!
//! On the line the inner pieces get the same lazy prefix as the cells below (the same margin
//! and period; exact, tested against the piece-by-piece update), so a step costs the pieces near
//! the edge and the pieces' bookkeeping.
//!
//! Inner cells whose displacement is at least 0.05 δs inside their Coulomb limit cannot slip until
//! the contact has moved by that much (less the rise of the limits with δ): they form a *lazy
//! prefix* that moves as one, its common increment accumulated and applied on the next full pass
//! (every 128 steps, or as soon as the bound could be violated, checked at every step; these two
//! values were the fastest of those tried in the engine benchmark, 6 % faster than 0.1 δs and 32
//! steps). This is
//! exact, not an approximation (a unit test compares it with the cell-by-cell update to 1e-12 of
//! μN on a long random path), and skips most of the work of quasi-static contacts; contacts in
//! full sliding cost M/2 pairs per step, where the square roots and divisions of the radial
//! returns dominate: the cells fully in contact are updated two at a time (SSE2) or, on processors
//! with AVX2 (known at compile time in this repository's native build, otherwise detected at run
//! time), four at a time, bit-identical to the paired pass (tested).
//!
//! What a step costs beyond its arithmetic is mostly mispredicted branches: how many cells a
//! contact updates, whether its edge cell enters or slips, differ from one contact to the next.
//! So the AVX2 pass takes its last one to three cells under a mask (not a paired loop and an
//! odd cell), computes the radial returns of every four cells whether any slips or not, and the
//! edge cells select both outcomes of each test without branching; each was measured faster in
//! the engine benchmark (4.5 %, 3 %, 2 %), and valgrind's simulated predictor counts 4.4
//! mispredictions per contact-step where it counted 6.6 (`hertz-mindlin`: 2.1).
//! The engine prefetches the history eight contacts ahead (its three lines, in a loop of fixed
//! length) and, four ahead, the first four lines of its cells after the lazy prefix, from which
//! the processor's prefetcher follows the stream; histories are aligned to 32 bytes, so that each
//! spans three cache lines, never four. (The earlier loops over every line of the history and of
//! the cells up to the edge, whose exits are hard to predict, were 12 % slower on an Intel Xeon.)

use crate::law::{prefetch_lines, rotate_tangent, Kinematics, Law, LawOut, PairConst, Stiffness};
use glam::DVec3;
use serde::{Deserialize, Serialize};

/// A contact radius up to this factor above the grid extent is treated as the extent (the sliver
/// beyond is ignored): round-off in a force-controlled overlap must not trigger a merge.
const GROW: f64 = 1.0 + 1e-6;

/// Default number of cells M (see the convergence study in the module docs).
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
    /// Effective shear modulus G* (Pa), physics.md's convention (no-slip stiffness 8G*a).
    pub g_star: f64,
    /// Friction coefficient μ.
    pub friction: f64,
    /// Cells M over the grid (between M/2 and M are in contact); even, ≥ 4.
    pub cells: usize,
    /// Viscous normal damping as a fraction of critical (as in the spring laws); 0 disables it.
    pub viscous_damping: f64,
    /// Whether contacts in full sliding are held on the grid of pairs (module docs; default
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
    /// slips (module docs).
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

/// Square roots of two numbers; one vector instruction on x86-64 (exact, as the scalar root).
#[inline(always)]
fn sqrt2(x: [f64; 2]) -> [f64; 2] {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_loadu_pd, _mm_sqrt_pd, _mm_storeu_pd};
        let mut out = [0.0; 2];
        // SAFETY: SSE2 is part of the x86-64 baseline; the pointers address two f64 each.
        unsafe { _mm_storeu_pd(out.as_mut_ptr(), _mm_sqrt_pd(_mm_loadu_pd(x.as_ptr()))) };
        out
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        [x[0].sqrt(), x[1].sqrt()]
    }
}

/// Quotients a / b of two pairs; one vector instruction on x86-64 (exact, as the scalar division).
#[inline(always)]
fn div2(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_div_pd, _mm_loadu_pd, _mm_storeu_pd};
        let mut out = [0.0; 2];
        // SAFETY: SSE2 is part of the x86-64 baseline; the pointers address two f64 each.
        unsafe {
            _mm_storeu_pd(
                out.as_mut_ptr(),
                _mm_div_pd(_mm_loadu_pd(a.as_ptr()), _mm_loadu_pd(b.as_ptr())),
            )
        };
        out
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        [a[0] / b[0], a[1] / b[1]]
    }
}

/// Whether the processor has AVX2: known when compiling for it (`target-cpu=native` on such a
/// machine), otherwise detected at run time (a cached check, but about 20 instructions a call).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn avx2() -> bool {
    cfg!(target_feature = "avx2") || std::is_x86_feature_detected!("avx2")
}

/// The state of one step that the cells fully in contact need: the displacement increment in the
/// (t1, t2) frame (m), λ = μE*/(4G*), the overlap δ (m), and c3 = dx²/(3R*) (m).
struct Grid {
    du: [f64; 2],
    lambda: f64,
    d: f64,
    c3: f64,
}

/// Sums over the cells of one pass: displacement sums of even and odd cells (m), slip work per
/// unit stiffness and width of even and odd cells (m²), and the cells that did not slip.
#[derive(Default)]
struct CellSums {
    even: [f64; 2],
    odd: [f64; 2],
    we: f64,
    wo: f64,
    stuck: usize,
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
        #[cfg(target_arch = "x86_64")]
        if avx2() {
            // SAFETY: AVX2 is present (checked just above).
            return unsafe { self.pass_avx2(u, idx, full, s) };
        }
        self.pass_portable(u, idx, full, s)
    }

    /// [`Grid::pass`] without AVX2: the pairs, then a last odd cell.
    #[inline(always)]
    fn pass_portable(&self, u: &mut [[f64; 2]], idx: usize, full: usize, s: &mut CellSums) {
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
                let l = sqrt2([q0, q1]);
                let r = div2([lim0, lim1], l);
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

    /// [`Grid::pass`] four cells at a time: cells k..k+4 are two vectors (x, y, x, y), the
    /// sums (even x, even y, odd x, odd y) take the first pair and then the second, as two steps
    /// of the paired loop do. The last one to three cells are loaded, stored and summed under a
    /// mask instead of by the paired loop and a last odd cell, whose branches the processor
    /// mispredicts (their number differs from contact to contact).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn pass_avx2(&self, u: &mut [[f64; 2]], mut idx: usize, full: usize, s: &mut CellSums) {
        use std::arch::x86_64::*;
        let full = full.min(u.len());
        let lane = _mm256_setr_epi64x(0, 1, 2, 3);
        let du = _mm256_setr_pd(self.du[0], self.du[1], self.du[0], self.du[1]);
        let mut acc = _mm256_setr_pd(s.even[0], s.even[1], s.odd[0], s.odd[1]);
        let mut work = _mm_setr_pd(s.we, s.wo);
        let (lambda, d, c3) = (
            _mm256_set1_pd(self.lambda),
            _mm256_set1_pd(self.d),
            _mm256_set1_pd(self.c3),
        );
        let (one, three, zero) = (
            _mm256_set1_pd(1.0),
            _mm256_set1_pd(3.0),
            _mm256_setzero_pd(),
        );
        // Cell indices as f64 (exact: small integers), advanced by 4 with each block.
        let (mut kf, four) = (
            _mm256_setr_pd(
                idx as f64,
                (idx + 1) as f64,
                (idx + 2) as f64,
                (idx + 3) as f64,
            ),
            _mm256_set1_pd(4.0),
        );
        while idx < full {
            // Cells in this step (1 to 4), and the masks of their doubles and of the cells.
            let r = (full - idx).min(4) as i64;
            let m01 = _mm256_cmpgt_epi64(_mm256_set1_epi64x(2 * r), lane);
            let m23 = _mm256_cmpgt_epi64(_mm256_set1_epi64x(2 * r - 4), lane);
            let cells = _mm256_castsi256_pd(_mm256_cmpgt_epi64(_mm256_set1_epi64x(r), lane));
            // λ (δ − c3 ((3k)(k + 1) + 1)), then max(·, 0), as `lim`.
            let poly = _mm256_add_pd(
                _mm256_mul_pd(_mm256_mul_pd(three, kf), _mm256_add_pd(kf, one)),
                one,
            );
            let lim = _mm256_mul_pd(lambda, _mm256_sub_pd(d, _mm256_mul_pd(c3, poly)));
            let lim = _mm256_max_pd(lim, zero);
            // SAFETY (pointer reads and writes): the cells idx..idx + r are below full ≤ u.len(),
            // and the masked loads and stores touch no other; a cell is two f64.
            let p = u.as_mut_ptr().add(idx) as *mut f64;
            let v01 = _mm256_add_pd(_mm256_maskload_pd(p, m01), du);
            let v23 = _mm256_add_pd(_mm256_maskload_pd(p.add(4), m23), du);
            // hadd: (x0² + y0², x2² + y2², x1² + y1², x3² + y3²), then into cell order.
            let q = _mm256_hadd_pd(_mm256_mul_pd(v01, v01), _mm256_mul_pd(v23, v23));
            let q = _mm256_permute4x64_pd(q, 0b11_01_10_00);
            let slip = _mm256_and_pd(_mm256_cmp_pd(q, _mm256_mul_pd(lim, lim), _CMP_GT_OQ), cells);
            let bits = _mm256_movemask_pd(slip);
            // The radial returns of the slipping cells, computed whether any slips or not (a
            // branch on it mispredicts); the others keep their trial displacement.
            let l = _mm256_sqrt_pd(q);
            let ratio = _mm256_div_pd(lim, l);
            let r01 = _mm256_permute4x64_pd(ratio, 0b01_01_00_00);
            let r23 = _mm256_permute4x64_pd(ratio, 0b11_11_10_10);
            let s01 = _mm256_permute4x64_pd(slip, 0b01_01_00_00);
            let s23 = _mm256_permute4x64_pd(slip, 0b11_11_10_10);
            let w01 = _mm256_blendv_pd(v01, _mm256_mul_pd(v01, r01), s01);
            let w23 = _mm256_blendv_pd(v23, _mm256_mul_pd(v23, r23), s23);
            // Slip work λ-limit × (|v| − limit) of the slipping cells, 0 for the others:
            // (w0, w1) added first, then (w2, w3).
            let w = _mm256_and_pd(_mm256_mul_pd(lim, _mm256_sub_pd(l, lim)), slip);
            work = _mm_add_pd(work, _mm256_castpd256_pd128(w));
            work = _mm_add_pd(work, _mm256_extractf128_pd(w, 1));
            s.stuck += r as usize - bits.count_ones() as usize;
            _mm256_maskstore_pd(p, m01, w01);
            _mm256_maskstore_pd(p.add(4), m23, w23);
            // Masked-off cells leave the sums as they are (adding zero would turn −0 into +0).
            let (k01, k23) = (_mm256_castsi256_pd(m01), _mm256_castsi256_pd(m23));
            acc = _mm256_blendv_pd(acc, _mm256_add_pd(acc, w01), k01);
            acc = _mm256_blendv_pd(acc, _mm256_add_pd(acc, w23), k23);
            idx += r as usize;
            kf = _mm256_add_pd(kf, four);
        }
        let mut a = [0.0; 4];
        _mm256_storeu_pd(a.as_mut_ptr(), acc);
        s.even = [a[0], a[1]];
        s.odd = [a[2], a[3]];
        let mut w = [0.0; 2];
        _mm_storeu_pd(w.as_mut_ptr(), work);
        (s.we, s.wo) = (w[0], w[1]);
    }
}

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

    /// Re-grids so that a_new ∈ (X/2, X]: merge pairs when it grows past X, split when it falls to
    /// X/2. Widths of the old state are those at `h.a`. Called only when a_new is outside.
    fn regrid(&self, h: &mut MdHistory, a_new: f64) {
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
}

/// The slip work ∫ lim · excess dx over [xa, xb] of a piece whose springs all slip (m³): Gauss,
/// exact (degree 4 in x); `excess(y)` = |trial| − lim.
#[inline(always)]
fn slip_work(xa: f64, xb: f64, lim: impl Fn(f64) -> f64, excess: impl Fn(f64) -> f64) -> f64 {
    let (xm, hw) = (0.5 * (xa + xb), 0.5 * (xb - xa));
    let mut w = 0.0;
    for (g, wt) in GAUSS {
        let x = xm + hw * g;
        let y = x * x;
        w += wt * lim(y) * excess(y).max(0.0);
    }
    w * hw
}

/// The one piece over [x0, x2] with the same ∫u dx (the force) and ∫u x² dx as `a` on [x0, x1]
/// and `b` on [x1, x2] (moments by Gauss, exact).
fn merged(a: &LinePiece, b: &LinePiece, x0: f64, x1: f64) -> LinePiece {
    let x2 = b.x1;
    let yc = 0.5 * (x0 * x0 + x2 * x2);
    let (mut m0, mut m1, mut g0, mut g1, mut g2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (pc, l, r) in [(a, x0, x1), (b, x1, x2)] {
        let (xm, hw) = (0.5 * (l + r), 0.5 * (r - l));
        for (g, wt) in GAUSS {
            let x = xm + hw * g;
            let y = x * x;
            let (w, z, u) = (wt * hw, y - yc, pc.at(y));
            m0 += w * u;
            m1 += w * u * z;
            g0 += w;
            g1 += w * z;
            g2 += w * z * z;
        }
    }
    let det = g0 * g2 - g1 * g1;
    let (pc, qc) = if det > 1e-12 * g0 * g2 {
        ((g2 * m0 - g1 * m1) / det, (g0 * m1 - g1 * m0) / det)
    } else {
        (m0 / g0, 0.0)
    };
    LinePiece {
        x1: x2,
        p: pc - qc * yc,
        q: qc,
    }
}

/// Appends `pc` to `v`, or extends the last piece if it holds the same function (slipped pieces
/// are computed by one formula, so pieces that slipped together compare equal).
#[inline(always)]
fn push_merging(v: &mut Vec<LinePiece>, pc: LinePiece) {
    if let Some(last) = v.last_mut() {
        if last.p == pc.p && last.q == pc.q {
            last.x1 = pc.x1;
            return;
        }
    }
    v.push(pc);
}

/// How far apart two adjacent pieces `a` on [x0, a.x1] and `b` on [a.x1, b.x1] are: their largest
/// difference over both (m) times the width of both (m), which bounds the change of ∫u dx that
/// replacing them by one piece can make.
fn distance(a: &LinePiece, b: &LinePiece, x0: f64) -> f64 {
    let d = |y: f64| (a.at(y) - b.at(y)).abs();
    d(x0 * x0).max(d(b.x1 * b.x1)) * (b.x1 - x0)
}

impl MdLaw {
    /// One step of a history held on a line, exactly. `None` (history untouched) if the
    /// increment leaves the line: the caller moves the history to the grid.
    fn line_step(&self, c: &PairConst, k: &Kinematics, h: &mut MdHistory) -> Option<LawOut> {
        let d = k.overlap;
        let r = c.r_star;
        let big_a = r * d;
        let a = big_a.sqrt();
        let n = k.normal;
        if h.line.is_empty() && h.a == 0.0 {
            h.t1 = perpendicular(n);
        }
        let t2 = n.cross(h.t1);
        let du = [k.du_t.dot(h.t1), k.du_t.dot(t2)];
        let len = (du[0] * du[0] + du[1] * du[1]).sqrt();
        let mut dir = h.dir;
        if len > 0.0 {
            if dir == [0.0; 2] {
                dir = [du[0] / len, du[1] / len];
            } else if (du[0] * dir[1] - du[1] * dir[0]).abs() > LINE_TOL * len {
                return None;
            }
        }
        h.dir = dir;
        let ds = du[0] * dir[0] + du[1] * dir[1];
        let a_old = h.a;
        let kap = self.friction * self.e_star / (4.0 * self.g_star) * c.inv_r_star;
        // The lazy prefix (as on the grid): inner pieces that cannot slip before the contact has
        // moved by their margin plus the rise of every limit, κ (A − A_ref), stay untouched; their
        // common displacement accumulates in `pending`. They must also stay in contact.
        let x_lazy = if h.lazy > 0 {
            h.line[h.lazy as usize - 1].x1
        } else {
            0.0
        };
        let lazy_ok = h.lazy > 0 && h.age < FULL_EVERY && x_lazy <= a && lazy_allowed() && {
            let p = h.pending[0] + ds;
            let room = kap * r * (LAZY_MARGIN * h.d_ref + (d - h.d_ref));
            room > 0.0 && p.abs() <= room
        };
        let first = if lazy_ok {
            h.pending[0] += ds;
            h.age += 1;
            h.lazy as usize
        } else {
            h.flush_line();
            h.age = 0;
            h.d_ref = d;
            0
        };
        // Springs beyond the new radius leave contact and forget their displacement.
        if a < a_old {
            while let Some(m) = std::num::NonZeroUsize::new(h.line.len()) {
                let m = m.get();
                let x0 = if m >= 2 { h.line[m - 2].x1 } else { 0.0 };
                if x0 >= a {
                    h.line.pop();
                } else {
                    h.line[m - 1].x1 = a;
                    break;
                }
            }
        }
        // Trial: every spring in contact moves with the contact.
        for pc in h.line[first..].iter_mut() {
            pc.p += ds;
        }
        // New springs enter with zero displacement when the overlap reaches x²/R*; with δ and
        // the displacement linear over the increment, a spring at y = x² then carries the
        // fraction (A − y)/(A − A_old) of the increment (A = a²).
        if a > a_old {
            let da = big_a - a_old * a_old;
            // Defensive: a sliver (the radius grown by less than 5e-10, or not at all in a²
            // after rounding) takes the share's mean, half the increment, where the exact form
            // would cancel.
            let (p, q) = if da > 1e-9 * big_a {
                let inv = 1.0 / da;
                (ds * big_a * inv, -ds * inv)
            } else {
                (0.5 * ds, 0.0)
            };
            h.line.push(LinePiece { x1: a, p, q });
        }
        h.a = a;
        // Coulomb limit of the springs at y: κ (A − y), κ = μE*/(4G* R*).
        let lim = |y: f64| (kap * (big_a - y)).max(0.0);
        let (mut work, mut stuck) = (0.0, 0.0);
        SCRATCH.with(|cell| {
            let mut v = cell.borrow_mut();
            v.clear();
            let x_first = if first > 0 { h.line[first - 1].x1 } else { 0.0 };
            let mut x0 = x_first;
            // The lazy pieces stick.
            stuck = x_first;
            for pc in h.line[first..].iter() {
                let (y0, y1) = (x0 * x0, pc.x1 * pc.x1);
                // Excess over the limit forwards (+) and backwards (−): both affine in y, and
                // never both positive.
                let up = |y: f64| pc.p - kap * big_a + (pc.q + kap) * y;
                let down = |y: f64| -pc.p - kap * big_a + (kap - pc.q) * y;
                let (u0, u1, d0, d1) = (up(y0) > 0.0, up(y1) > 0.0, down(y0) > 0.0, down(y1) > 0.0);
                if !(u0 || u1 || d0 || d1) {
                    stuck += pc.x1 - x0;
                    push_merging(&mut v, *pc);
                    x0 = pc.x1;
                    continue;
                }
                let eps = ROOT_TOL * big_a;
                let mut cuts = [0.0; 2];
                let mut nc = 0;
                let mut cut = |root: f64| {
                    if root > y0 + eps && root < y1 - eps {
                        cuts[nc] = root;
                        nc += 1;
                    }
                };
                if u0 != u1 {
                    cut((kap * big_a - pc.p) / (pc.q + kap));
                }
                if d0 != d1 {
                    cut((pc.p + kap * big_a) / (kap - pc.q));
                }
                if nc == 2 && cuts[0] > cuts[1] {
                    cuts.swap(0, 1);
                }
                let (mut ya, mut xa) = (y0, x0);
                let ends = cuts[..nc].iter().map(|&y| (y, y.sqrt()));
                for (yb, xb) in ends.chain(std::iter::once((y1, pc.x1))) {
                    let ym = 0.5 * (ya + yb);
                    let piece = if up(ym) > 0.0 {
                        work += slip_work(xa, xb, lim, up);
                        LinePiece {
                            x1: xb,
                            p: kap * big_a,
                            q: -kap,
                        }
                    } else if down(ym) > 0.0 {
                        work += slip_work(xa, xb, lim, down);
                        LinePiece {
                            x1: xb,
                            p: -kap * big_a,
                            q: kap,
                        }
                    } else {
                        stuck += xb - xa;
                        LinePiece { x1: xb, ..*pc }
                    };
                    push_merging(&mut v, piece);
                    (ya, xa) = (yb, xb);
                }
                x0 = pc.x1;
            }
            h.line.truncate(first);
            if first + v.len() > LINE_PIECES {
                // Over the bound: every piece, the lazy ones brought up to date, is merged below.
                h.flush_line();
                let mut all = std::mem::take(&mut h.line);
                all.extend_from_slice(&v);
                *v = all;
            }
            // Bounded memory: merge the closest pieces (their force kept).
            while v.len() > LINE_PIECES {
                let (mut best, mut at, mut x0) = (f64::INFINITY, 0, 0.0);
                for i in 0..v.len() - 1 {
                    let dd = distance(&v[i], &v[i + 1], x0);
                    if dd < best {
                        (best, at) = (dd, i);
                    }
                    x0 = v[i].x1;
                }
                let x0 = if at > 0 { v[at - 1].x1 } else { 0.0 };
                v[at] = merged(&v[at], &v[at + 1], x0, v[at].x1);
                v.remove(at + 1);
            }
            if h.lazy == 0 {
                // A full pass: the leading pieces that stick with a margin of at least
                // LAZY_MARGIN κA become the lazy prefix.
                let floor = LAZY_MARGIN * kap * big_a;
                let mut x0 = 0.0;
                let mut sum = 0.0;
                for pc in v.iter() {
                    let (y0, y1) = (x0 * x0, pc.x1 * pc.x1);
                    let excess = (pc.at(y0).abs() - lim(y0)).max(pc.at(y1).abs() - lim(y1));
                    if -excess < floor || pc.x1 >= a {
                        break;
                    }
                    sum += pc.integral(x0, pc.x1);
                    h.lazy += 1;
                    x0 = pc.x1;
                }
                h.lazy_sum[0] = sum;
                // The prefix holds from this state (also after a flush for the bound).
                h.d_ref = d;
                h.age = 0;
            }
            h.line.extend_from_slice(&v);
        });
        let kt = 8.0 * self.g_star;
        let t = kt * h.line_load();
        let n_el = 4.0 / 3.0 * self.e_star * a * d;
        let cap = self.friction * n_el;
        let mut out = LawOut {
            sliding: stuck <= 0.0 || t.abs() >= cap * (1.0 - 1e-9),
            friction_work: kt * work,
            // The contact force on j opposes the load that displaces j.
            ft: -(h.t1 * (t * dir[0]) + t2 * (t * dir[1])),
            ..LawOut::default()
        };
        self.normal_out(c, k, a, n_el, &mut out);
        Some(out)
    }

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

    /// One step of a history on the cell grid, the fine one or (`COARSE`) the grid of pairs of
    /// cells that a history in full sliding is held on; `a` is the contact radius √(R*δ) (m),
    /// `n_el` the Hertz force (N). `None` when a coarse step does not slip everywhere: the
    /// history is then back on the fine grid as before the step, which is to be redone there.
    #[inline(always)]
    fn grid_step<const COARSE: bool>(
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
            while idx < full {
                let lim = grid.lim(idx);
                let u = &mut h.u[idx];
                let (v, work) = slip_cell([u[0] + du[0], u[1] + du[1]], lim);
                *u = v;
                t = [t[0] + v[0], t[1] + v[1]];
                idx += 1;
                if let Some(w) = work {
                    slip_work += w;
                    break;
                }
                stuck += 1;
                let room = lim - floor;
                if room > 0.0 && v[0] * v[0] + v[1] * v[1] <= room * room {
                    h.lazy = idx as u32;
                    h.lazy_sum = [h.lazy_sum[0] + v[0], h.lazy_sum[1] + v[1]];
                } else {
                    break;
                }
            }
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
        // (An index loop: the iterator adaptors' skip cost about 40 instructions per call.)
        for idx in full..last {
            let u = &mut h.u[idx];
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
            slip_work += select(slip, kcell * w_new * lim * (vl - lim), 0.0);
            stuck += !slip as usize;
            *u = v;
            t[0] += w_new * v[0];
            t[1] += w_new * v[1];
        }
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
    fn refine(&self, h: &mut MdHistory, c: &PairConst) {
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

    /// Moves a history from its line to the cell grid, fitted to the contact (X = a): each cell
    /// holds the exact average of the field over it.
    fn move_to_grid(&self, h: &mut MdHistory) {
        h.flush_line();
        let m = self.cells.max(4) & !1;
        h.on_grid = true;
        h.u = vec![[0.0; 2]; m];
        (h.lazy, h.age, h.pending, h.lazy_sum, h.d_ref) = (0, 0, [0.0; 2], [0.0; 2], 0.0);
        if h.a <= 0.0 {
            h.extent = 0.0;
            h.line = Vec::new();
            return;
        }
        h.extent = h.a;
        let dx = h.a / m as f64;
        let mut x0 = 0.0;
        for pc in &h.line {
            // The cells that [x0, pc.x1] overlaps.
            let k0 = ((x0 / dx) as usize).min(m - 1);
            let k1 = ((pc.x1 / dx) as usize).min(m - 1);
            for (kk, u) in h.u.iter_mut().enumerate().take(k1 + 1).skip(k0) {
                let (l, r) = ((kk as f64 * dx).max(x0), ((kk + 1) as f64 * dx).min(pc.x1));
                if r > l {
                    let s = pc.integral(l, r) / dx;
                    *u = [u[0] + s * h.dir[0], u[1] + s * h.dir[1]];
                }
            }
            x0 = pc.x1;
        }
        h.line = Vec::new();
    }
}

/// A root of the slip condition this close to a piece's end (relative to a²) is taken as the end.
const ROOT_TOL: f64 = 1e-13;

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

    // Inlined into the engine's loop over a block's contacts: 3-6 % faster in the 3D benchmark
    // (the call passed its kinematics and result through memory), 1-2 % slower on the 2D line.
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
        // A line's pieces are few and stay in cache in the problems measured: prefetching them
        // made the 2D benchmark 3 % slower.
        if !h.on_grid {
            return;
        }
        // The cells after the lazy prefix are read on every step: their first four cache lines
        // (16 cells; a contact that keeps its prefix updates 7 on average), in a fixed number of
        // instructions. The processor's own prefetcher follows the stream from there (sliding
        // contacts read about 12 lines). On an Intel Xeon, 4 lines were 2 % faster than 2 and as
        // fast as 6 or 8; a loop over every line up to the edge, whose exit is hard to predict,
        // was 5-8 % slower than 2 lines.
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::material::Material;

    /// Glass beads, two 1 mm spheres (R* = 0.5 mm), constant N = 1 N, μ = 0.32.
    struct Case {
        law: MdLaw,
        c: PairConst,
        d: f64,
        n: f64,
        mu: f64,
        a: f64,
    }

    fn case(cells: usize) -> Case {
        let m = Material::GLASS_BEADS;
        let mu = 0.32;
        let mut law = MdLaw::new(m.e_star(), m.g_star(), mu, 0.0);
        law.cells = cells;
        let c = PairConst::new(1e-3, 1e-3, 1.0, 1.0);
        let n = 1.0;
        let d = (3.0 * n / (4.0 * m.e_star() * c.r_star.sqrt())).powf(2.0 / 3.0);
        Case {
            law,
            c,
            d,
            n,
            mu,
            a: (c.r_star * d).sqrt(),
        }
    }

    /// Kinematics of a quasi-static step at overlap `d` (m) with tangential increment `du` (m)
    /// in the plane ⊥ n = x3.
    fn kin(d: f64, du: [f64; 2]) -> Kinematics {
        Kinematics {
            overlap: d,
            overlap_rate: 0.0,
            du_t: DVec3::new(du[0], du[1], 0.0),
            normal: DVec3::Z,
            dt: 1.0,
        }
    }

    impl Case {
        fn delta_s(&self) -> f64 {
            3.0 * self.mu * self.n / (16.0 * self.law.g_star * self.a)
        }
        /// Drives the tangential displacement (along x1, n = x3) through `path`; returns (T, W).
        fn drive(&self, h: &mut MdHistory, from: f64, path: &[f64]) -> Vec<(f64, f64)> {
            let mut last = from;
            path.iter()
                .map(|&x| {
                    let k = kin(self.d, [x - last, 0.0]);
                    last = x;
                    let o = self.law.force(&self.c, &k, h);
                    (-o.ft.x, o.friction_work)
                })
                .collect()
        }
    }

    /// A fresh history, held on the cell grid from the start if `grid` (a 1D path would
    /// otherwise stay on the exact line).
    fn fresh(grid: bool) -> MdHistory {
        MdHistory {
            on_grid: grid,
            ..MdHistory::default()
        }
    }

    fn ramp(a: f64, b: f64, n: usize) -> Vec<f64> {
        (1..=n).map(|i| a + (b - a) * i as f64 / n as f64).collect()
    }

    /// Errors (virgin, unloading, energy per cycle at amplitude τ μN), relative to μN (curves)
    /// and to W (energy), on the grid of `cells` or on the line.
    fn errors(cells: usize, grid: bool, tau: f64) -> (f64, f64, f64) {
        let cs = case(cells);
        let mun = cs.mu * cs.n;
        let ds = cs.delta_s();
        // Virgin: up to T = 0.99 μN.
        let top = ds * (1.0 - 0.01f64.powf(2.0 / 3.0));
        let mut h = fresh(grid);
        // Put the contact in place (no tangential motion).
        cs.drive(&mut h, 0.0, &[0.0]);
        let p = ramp(0.0, top, 400);
        let virgin = cs
            .drive(&mut h, 0.0, &p)
            .iter()
            .zip(&p)
            .map(|((t, _), &x)| (t - mun * (1.0 - (1.0 - x / ds).powf(1.5))).abs() / mun)
            .fold(0.0, f64::max);
        // Unloading from τ = 0.8 to the mirror point.
        let ustar = ds * (1.0 - (1.0 - tau).powf(2.0 / 3.0));
        let mut h = fresh(grid);
        cs.drive(&mut h, 0.0, &[0.0]);
        cs.drive(&mut h, 0.0, &ramp(0.0, ustar, 400));
        let tstar = tau * mun;
        // The amplitude actually reached (its own error is the virgin curve's).
        let tau_r = cs.drive(&mut h, ustar, &[ustar])[0].0 / mun;
        let down = ramp(ustar, -ustar, 4000);
        let res = cs.drive(&mut h, ustar, &down);
        let unloading = res
            .iter()
            .zip(&down)
            .map(|((t, _), &x)| {
                let cf = tstar - 2.0 * mun * (1.0 - (1.0 - (ustar - x) / (2.0 * ds)).powf(1.5));
                (t - cf).abs() / mun
            })
            .fold(0.0, f64::max);
        // Energy of the full cycle −δ* → +δ* → (the unloading above was the first half).
        let up = ramp(-ustar, ustar, 4000);
        let w: f64 = res.iter().map(|r| r.1).sum::<f64>()
            + cs.drive(&mut h, -ustar, &up)
                .iter()
                .map(|r| r.1)
                .sum::<f64>();
        let w_cf = 9.0 * mun * mun / (10.0 * cs.a * cs.law.g_star)
            * (1.0
                - (1.0 - tau_r).powf(5.0 / 3.0)
                - 5.0 * tau_r / 6.0 * (1.0 + (1.0 - tau_r).powf(2.0 / 3.0)));
        (virgin, unloading, (w / w_cf - 1.0).abs())
    }

    /// A path along one direction is held exactly: at constant N the virgin, unloading and
    /// reloading curves and the energy per cycle equal the closed forms at every amplitude
    /// τ = 0.05 … 0.95, to round-off (tolerance 1e-9; measured ≤ 2e-11).
    #[test]
    fn line_is_exact_at_every_amplitude() {
        for i in 1..=19 {
            let tau = 0.05 * i as f64;
            let (v, u, w) = errors(DEFAULT_CELLS, false, tau);
            assert!(v < 1e-9 && u < 1e-9 && w < 1e-9, "τ = {tau}: {v} {u} {w}");
        }
    }

    /// On the grid (the 3D paths): the curves converge as M⁻² and are within 1e-3 at the
    /// default resolution; the energy per cycle at τ = 0.8 too.
    #[test]
    fn grid_against_closed_forms_and_converges() {
        let (v, u, w) = errors(DEFAULT_CELLS, true, 0.8);
        assert!(v < 1e-3 && u < 1e-3 && w < 1e-3, "{v} {u} {w}");
        let (v2, u2, w2) = errors(2 * DEFAULT_CELLS, true, 0.8);
        // Second order in the cell width: doubling M cuts the curve errors about fourfold. The
        // cycle energy depends on where the stick-slip circle falls in a cell, so its error is
        // not monotone in M; it stays within the tolerance.
        assert!(v2 < v / 3.0 && u2 < u / 3.0 && w2 < 1e-3, "{v2} {u2} {w2}");
    }

    /// The lazy prefix is an exact shortcut: on a long random path (varying N, turning
    /// displacements) lazy and cell-by-cell updates agree to round-off (1e-12 of μN); the stored
    /// history keeps its size throughout.
    #[test]
    fn lazy_prefix_equals_cell_by_cell() {
        let cs = case(DEFAULT_CELLS);
        let ds = cs.delta_s();
        let mut seed = 7u64;
        let mut rnd = || crate::math::lcg(&mut seed);
        let path: Vec<(f64, [f64; 2])> = (0..20000)
            .scan([0.0; 2], |x, i| {
                *x = [x[0] + 0.02 * ds * rnd(), x[1] + 0.02 * ds * rnd()];
                Some((cs.d * (1.0 + 0.3 * (i as f64 * 0.002).sin()), *x))
            })
            .collect();
        lazy_equals_eager(&cs, &path, true);
    }

    /// Drives `path` (overlap, tangential position) with the lazy prefix and without it, on the
    /// grid or on the line: forces agree to 1e-12 of μN, the slip work to round-off, the sliding
    /// flags exactly; the prefix is used on a quarter of the steps or more; the history stays on
    /// its representation, the grid at its size.
    fn lazy_equals_eager(cs: &Case, path: &[(f64, [f64; 2])], grid: bool) {
        let go = |eager: bool| {
            EAGER.with(|e| e.set(eager));
            let mut h = fresh(grid);
            let mut lazy_steps = 0;
            let mut last = [0.0; 2];
            let mut out = Vec::new();
            for &(d, x) in path {
                let o = cs
                    .law
                    .force(&cs.c, &kin(d, [x[0] - last[0], x[1] - last[1]]), &mut h);
                last = x;
                lazy_steps += (h.age > 0) as usize;
                assert_eq!(h.on_grid, grid);
                if grid {
                    // Memory is bounded: the history never grows, however long the path.
                    assert_eq!(h.u.len(), DEFAULT_CELLS);
                }
                out.push((o.ft, o.friction_work, o.sliding));
            }
            EAGER.with(|e| e.set(false));
            (out, lazy_steps)
        };
        let (lazy, n_lazy) = go(false);
        let (eager, n_eager) = go(true);
        assert_eq!(n_eager, 0);
        assert!(n_lazy > path.len() / 4, "the lazy path ran {n_lazy} times");
        let (mun, ds) = (cs.mu * cs.n, cs.delta_s());
        for ((a, wa, sa), (b, wb, sb)) in lazy.iter().zip(&eager) {
            assert!((*a - *b).length() <= 1e-12 * mun, "{a} vs {b}");
            assert!((wa - wb).abs() <= 1e-12 * mun * ds + 1e-9 * wb.abs());
            assert_eq!(sa, sb);
        }
    }

    /// A random 1D path of 20,000 steps of up to ±0.02 δs with N varying 2.5-fold (overlap
    /// between 0.35 and 1.65 of the case's): many open turning points, contacts growing and
    /// shrinking under load.
    fn varying_n_line_path(cs: &Case, seed: u64, steps: usize) -> Vec<(f64, [f64; 2])> {
        let ds = cs.delta_s();
        let mut seed = seed;
        let mut rnd = || crate::math::lcg(&mut seed);
        (0..steps)
            .scan(0.0, |x, i| {
                *x += 0.02 * ds * rnd();
                let f = i as f64;
                let d = cs.d * (1.0 + 0.45 * (f * 0.0031).sin() + 0.2 * (f * 0.011).sin());
                Some((d, [*x, 0.0]))
            })
            .collect()
    }

    /// The error columns of the module docs' convergence table (print them with
    /// `cargo test --release -p conbal-core convergence_table -- --nocapture`; the cost column is
    /// `cargo run --release -p conbal-core --example md_cost`): every doubling of M cuts the
    /// curve errors at least threefold (second order), from M = 8 to 128.
    #[test]
    fn convergence_table() {
        let rows: Vec<(usize, (f64, f64, f64))> = [8, 16, 32, 64, 128]
            .iter()
            .map(|&m| (m, errors(m, true, 0.8)))
            .collect();
        for (m, (v, u, w)) in &rows {
            println!("| {m} | {v:.1e} | {u:.1e} | {w:.1e} |");
        }
        for pair in rows.windows(2) {
            let ((m0, (v0, u0, _)), (m1, (v1, u1, _))) = (pair[0], pair[1]);
            assert!(v1 < v0 / 3.0, "virgin {m0} → {m1}: {v0} → {v1}");
            assert!(u1 < u0 / 3.0, "unloading {m0} → {m1}: {u0} → {u1}");
        }
    }

    /// The AVX2 pass over the cells (its last cells under a mask) gives the portable pass's
    /// numbers bit for bit: random cells (some far beyond their limits, some inside, some exactly
    /// +0 or −0), random increments, every start and end cell, and the cells beyond untouched;
    /// skipped on processors without AVX2.
    #[test]
    fn avx2_pass_is_bit_identical_to_the_paired_pass() {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            let mut seed = 11u64;
            let mut rnd = || crate::math::lcg(&mut seed);
            for trial in 0..2000 {
                let m = 64;
                let d = 1e-6 * (1.0 + rnd());
                let grid = Grid {
                    du: [1e-9 * rnd(), 1e-9 * rnd()],
                    lambda: 0.2 + 0.1 * rnd(),
                    d,
                    c3: d / (m * m) as f64 * (1.0 + 0.5 * rnd()),
                };
                let scale = 1e-7 * (trial % 4) as f64;
                let u: Vec<[f64; 2]> = (0..m)
                    .map(|k| {
                        if k % 7 == 3 {
                            [0.0; 2]
                        } else if k % 11 == 5 {
                            [-0.0; 2]
                        } else {
                            [scale * rnd(), scale * rnd()]
                        }
                    })
                    .collect();
                let first = trial % 9;
                let full = (first + trial % 61).min(m);
                let (mut a, mut b) = (u.clone(), u);
                let (mut sa, mut sb) = (CellSums::default(), CellSums::default());
                grid.pass_portable(&mut a, first, full, &mut sa);
                // SAFETY: AVX2 was detected above.
                unsafe { grid.pass_avx2(&mut b, first, full, &mut sb) };
                let bits =
                    |c: &[[f64; 2]]| c.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&a), bits(&b), "trial {trial}");
                let sums = |s: &CellSums| {
                    [s.even[0], s.even[1], s.odd[0], s.odd[1], s.we, s.wo].map(f64::to_bits)
                };
                assert_eq!(sums(&sa), sums(&sb), "trial {trial}");
                assert_eq!(sa.stuck, sb.stuck);
            }
        }
    }

    /// Drives a 2D path of (overlap, tangential displacement in the plane ⊥ x3) points on a
    /// history; returns (T1, T2, cumulative friction work).
    fn drive_2d(cs: &Case, h: &mut MdHistory, path: &[(f64, [f64; 2])]) -> Vec<(f64, f64, f64)> {
        let mut last = [0.0; 2];
        let mut w = 0.0;
        path.iter()
            .map(|&(d, x)| {
                let k = kin(d, [x[0] - last[0], x[1] - last[1]]);
                last = x;
                let o = cs.law.force(&cs.c, &k, h);
                w += o.friction_work;
                (-o.ft.x, -o.ft.y, w)
            })
            .collect()
    }

    /// The exact line and a fine grid agree on a random 1D path with N rising and
    /// falling (by a factor of two) while the contact sticks and slips both ways: an independent
    /// check of the line's varying-N rules (entering, leaving, re-slipping springs): the gap
    /// closes as the grid is refined (M = 256 → 512), and is within 2e-4 of μN at M = 512.
    #[test]
    fn line_and_fine_grid_agree_on_varying_n() {
        let gap = |m: usize| {
            let cs = case(m);
            let path = varying_n_line_path(&cs, 3, 6000);
            let line = drive_2d(&cs, &mut fresh(false), &path);
            let grid = drive_2d(&cs, &mut fresh(true), &path);
            assert!(line.last().unwrap().2 > 0.0, "the path slips");
            // μN at the largest overlap, 1.65 δ0 (N ∝ δ^{3/2}).
            let mun = cs.mu * cs.n * 1.65f64.powf(1.5);
            line.iter()
                .zip(&grid)
                .map(|(a, b)| (a.0 - b.0).abs())
                .fold(0.0, f64::max)
                / mun
        };
        let (g256, g512) = (gap(256), gap(512));
        println!("line vs grid: {g256:.2e} at M = 256, {g512:.2e} at M = 512");
        // Measured 9.9e-5 and 5.2e-5: first order, as the grid's edge cells.
        assert!(
            g512 < 2e-4 && g512 < g256 / 1.5,
            "line vs grid: {g256} then {g512} of μN"
        );
    }

    /// An L-shaped path at constant N: `leg` (m) along t1, then `leg` along t2, `n` steps each.
    fn l_path(cs: &Case, leg: f64, n: usize) -> Vec<(f64, [f64; 2])> {
        let mut l = vec![(cs.d, [0.0; 2])];
        for i in 1..=n {
            l.push((cs.d, [leg * i as f64 / n as f64, 0.0]));
        }
        for i in 1..=n {
            l.push((cs.d, [leg, leg * i as f64 / n as f64]));
        }
        l
    }

    /// A circle at constant N: out to `radius` (m) along t1 in `n_out` steps, then two turns of
    /// `per_turn` steps each.
    fn circle_path(cs: &Case, radius: f64, n_out: usize, per_turn: usize) -> Vec<(f64, [f64; 2])> {
        let mut c = vec![(cs.d, [0.0; 2])];
        for i in 1..=n_out {
            c.push((cs.d, [radius * i as f64 / n_out as f64, 0.0]));
        }
        for i in 1..=2 * per_turn {
            let ph = std::f64::consts::TAU * i as f64 / per_turn as f64;
            c.push((cs.d, [radius * ph.cos(), radius * ph.sin()]));
        }
        c
    }

    /// The grid on paths that turn in the tangent plane (no closed form): an L-shaped path and a
    /// circle, at constant N, against M = 1024; prints the rows of the study in the module docs.
    /// Errors: the largest |T − T_ref| over each path (of μN) and the work of the circle's second
    /// turn (relative).
    #[test]
    fn turning_paths_converge() {
        let paths = |cs: &Case| {
            let ds = cs.delta_s();
            [
                l_path(cs, 0.6 * ds, 400),
                circle_path(cs, 0.5 * ds, 200, 800),
            ]
        };
        let run = |m: usize| {
            let cs = case(m);
            let mun = cs.mu * cs.n;
            paths(&cs).map(|p| (drive_2d(&cs, &mut fresh(true), &p), mun))
        };
        let reference = run(1024);
        let mut last = [f64::INFINITY; 3];
        for m in [16, 32, 64, 128, 256] {
            let got = run(m);
            let err = |k: usize| {
                got[k]
                    .0
                    .iter()
                    .zip(&reference[k].0)
                    .map(|(a, b)| ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt())
                    .fold(0.0, f64::max)
                    / got[k].1
            };
            // Work of the second turn of the circle.
            let turn = |r: &[(f64, f64, f64)]| r[r.len() - 1].2 - r[r.len() - 801].2;
            let ew = (turn(&got[1].0) / turn(&reference[1].0) - 1.0).abs();
            let e = [err(0), err(1), ew];
            println!("| {m} | {:.1e} | {:.1e} | {:.1e} |", e[0], e[1], e[2]);
            // Second order on the whole, but not monotone (the stick-slip circle against the
            // cells, as for the 1D energy): at least 1.3-fold per doubling.
            assert!(
                e[0] < last[0] / 1.3 && e[1] < last[1] / 1.3,
                "M = {m}: {e:?} after {last:?}"
            );
            if m == DEFAULT_CELLS {
                assert!(e[0] < 1e-3 && e[1] < 1e-3 && e[2] < 5e-3, "default: {e:?}");
            }

            last = e;
        }
    }

    /// The grid of pairs that a contact in full sliding is held on (module docs): on paths that
    /// slide and turn, against the fine grid of M = 1024 throughout, the default M = 64 with
    /// pairs is never worse than M = 32 without (the pairs' resolution), within 5e-4 of μN at
    /// constant N, and the work of the circle's second turn within 1e-4; after sliding along one
    /// direction and reversing, the unloading curve meets the closed form within 3e-4 of μN.
    /// The paths: an L (3 δs along t1, then 3 δs along t2), a circle of radius 2 δs (two turns),
    /// and a slowly turning slide with N varying by ±30 %.
    #[test]
    fn sliding_on_pairs_is_accurate() {
        let paths = |cs: &Case| {
            let ds = cs.delta_s();
            let l = l_path(cs, 3.0 * ds, 600);
            let c = circle_path(cs, 2.0 * ds, 400, 1600);
            let mut v = vec![(cs.d, [0.0; 2])];
            let mut x = [0.0; 2];
            for i in 1..=3000 {
                let f = i as f64;
                let th = 0.8 * (f / 3000.0) * std::f64::consts::PI;
                let step = 8.0 * ds / 3000.0;
                x = [x[0] + step * th.cos(), x[1] + step * th.sin()];
                let d = cs.d * (1.0 + 0.3 * (f * 0.004).sin()).powf(2.0 / 3.0);
                v.push((d, x));
            }
            [l, c, v]
        };
        let run = |m: usize, pairs: bool| {
            let mut cs = case(m);
            cs.law.sliding_pairs = pairs;
            let mut held = 0;
            let out = paths(&cs).map(|p| {
                let mut h = fresh(true);
                let mut w = 0.0;
                let mut last = [0.0; 2];
                p.iter()
                    .map(|&(d, x)| {
                        let k = kin(d, [x[0] - last[0], x[1] - last[1]]);
                        last = x;
                        let o = cs.law.force(&cs.c, &k, &mut h);
                        held += h.coarse as usize;
                        w += o.friction_work;
                        let mun = cs.mu * cs.law.normal_force(&cs.c, d, &h);
                        assert!(o.ft.length() <= mun * (1.0 + 1e-12));
                        (-o.ft.x, -o.ft.y, w)
                    })
                    .collect::<Vec<_>>()
            });
            (out, held, cs.mu * cs.n)
        };
        let (reference, _, _) = run(1024, false);
        let (fine, held_fine, mun) = run(DEFAULT_CELLS, false);
        let (pairs, held, _) = run(DEFAULT_CELLS, true);
        let (half, _, _) = run(DEFAULT_CELLS / 2, false);
        assert_eq!(held_fine, 0);
        // The pairs are used for most of these paths (they slide most of the time).
        assert!(held > 5000, "held on pairs for {held} steps");
        let err = |got: &[Vec<(f64, f64, f64)>; 3], k: usize| {
            got[k]
                .iter()
                .zip(&reference[k])
                .map(|(a, b)| ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt())
                .fold(0.0, f64::max)
                / mun
        };
        let turn = |r: &[(f64, f64, f64)]| r[r.len() - 1].2 - r[r.len() - 1601].2;
        let e: Vec<(f64, f64, f64)> = (0..3)
            .map(|k| (err(&fine, k), err(&pairs, k), err(&half, k)))
            .collect();
        println!("paths (M = 64, with pairs): {e:?}");
        let (wf, wp) = (
            (turn(&fine[1]) / turn(&reference[1]) - 1.0).abs(),
            (turn(&pairs[1]) / turn(&reference[1]) - 1.0).abs(),
        );
        println!("work of a turn: M = 64 {wf:.2e}, with pairs {wp:.2e}");
        let wh = (turn(&half[1]) / turn(&reference[1]) - 1.0).abs();
        println!("work of a turn at M = 32: {wh:.2e}");
        // Sliding is resolved by the pairs, M/2 cells: never worse than M = 32 throughout.
        for (k, (ef, ep, eh)) in e.iter().enumerate() {
            assert!(ep <= eh, "path {k}: {ep:e} with pairs, {eh:e} at M = 32");
            // At constant N within the 0.1 % that chose the default, with room; with N varying
            // the grid's own error (regridding as the contact grows) dominates.
            let bound = if k < 2 { 5e-4 } else { 1.05 * ef };
            assert!(*ep <= bound, "path {k}: {ep:e} with pairs, {ef:e} without");
        }
        assert!(
            wp <= 1.05 * wh && wp < 1e-4,
            "work {wp:e} with pairs, {wf:e} without"
        );

        // Slide 2 δs along t1 (full sliding from δs on), then back: the unloading curve from
        // T* = μN is Mindlin–Deresiewicz's T = μN (1 − 2 (1 − (1 − Δ/(2δs))^{3/2})) for a
        // displacement Δ back, until it slides the other way at Δ = 2δs.
        let cs = case(DEFAULT_CELLS);
        let ds = cs.delta_s();
        let mut h = fresh(true);
        cs.drive(&mut h, 0.0, &[0.0]);
        cs.drive(&mut h, 0.0, &ramp(0.0, 2.0 * ds, 400));
        assert!(h.coarse, "full sliding is held on pairs");
        let back = ramp(2.0 * ds, 0.0, 400);
        let got = cs.drive(&mut h, 2.0 * ds, &back);
        let mut worst = 0.0f64;
        for (x, (t, _)) in back.iter().zip(&got) {
            let dl = (2.0 * ds - x).min(2.0 * ds);
            let exact = mun * (1.0 - 2.0 * (1.0 - (1.0 - dl / (2.0 * ds)).powf(1.5)));
            worst = worst.max((t - exact).abs() / mun);
        }
        println!("unloading from sliding: {worst:.2e} of μN");
        assert!(worst < 3e-4, "unloading from sliding: {worst:e}");
    }

    /// Memory stays bounded on the line: a long random 1D path with N varying and thousands of
    /// turning points never holds more than LINE_PIECES pieces, and |T| ≤ μN throughout.
    #[test]
    fn line_memory_is_bounded() {
        let cs = case(DEFAULT_CELLS);
        let ds = cs.delta_s();
        let mut seed = 9u64;
        let mut rnd = || crate::math::lcg(&mut seed);
        let mut h = fresh(false);
        let mut most = 0;
        // Random steps, then a decaying oscillation: every reversal opens a turning point
        // inside the last one, far more than the bound.
        let mut x = 0.0;
        for i in 0..60_000 {
            let d = cs.d * (1.0 + 0.3 * (i as f64 * 0.001).sin());
            let to = if i < 50_000 {
                x + 0.05 * ds * rnd()
            } else {
                let j = (i - 50_000) as f64;
                0.9 * ds * (1.0 - j / 10_000.0) * (j * 0.05).cos()
            };
            let dx = to - x;
            x = to;
            let o = cs.law.force(&cs.c, &kin(d, [dx, 0.0]), &mut h);
            assert!(!h.on_grid);
            most = most.max(h.line.len());
            let n = cs.law.normal_force(&cs.c, d, &h);
            assert!(o.ft.length() <= cs.mu * n * (1.0 + 1e-12));
        }
        println!("most pieces: {most}");
        assert!(most <= LINE_PIECES, "{most} pieces");
    }

    /// The line's lazy prefix is exact too: on a long random 1D path with N varying by a factor
    /// of 2.5 (enough open turning points to reach the bound on pieces), lazy and piece-by-piece
    /// updates agree to round-off (1e-12 of μN), and the prefix is used.
    #[test]
    fn line_lazy_prefix_equals_piece_by_piece() {
        let cs = case(DEFAULT_CELLS);
        lazy_equals_eager(&cs, &varying_n_line_path(&cs, 5, 20000), false);
    }

    /// A contact that grows by round-off while it moves (overlaps a few ulps apart) keeps finite
    /// forces within the Coulomb limit, on the line and on the grid.
    #[test]
    fn slivers_stay_finite() {
        let cs = case(DEFAULT_CELLS);
        let ds = cs.delta_s();
        for grid in [false, true] {
            let mut h = fresh(grid);
            let mut d = cs.d;
            for i in 0..5000 {
                d = if i % 3 == 0 {
                    d * (1.0 + 1e-15)
                } else {
                    f64::from_bits(d.to_bits() + 1)
                };
                let o = cs.law.force(&cs.c, &kin(d, [1e-3 * ds, 0.0]), &mut h);
                let n = cs.law.normal_force(&cs.c, d, &h);
                assert!(o.ft.is_finite() && o.friction_work.is_finite(), "step {i}");
                assert!(o.ft.length() <= cs.mu * n * (1.0 + 1e-12), "step {i}");
            }
        }
    }
}
