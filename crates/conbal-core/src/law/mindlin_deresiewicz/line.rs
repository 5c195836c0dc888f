//! The field of a `mindlin-deresiewicz` contact held exactly while every tangential increment
//! lies along one line: pieces on which the displacement is affine in y = x² (see
//! `docs/contact-law.md`, "Paths along one direction").

use super::store::{GridHead, MdHistory};
use super::{
    lazy_allowed, perpendicular, Line, LinePiece, MdLaw, FULL_EVERY, GAUSS, LAZY_MARGIN,
    LINE_PIECES, LINE_TOL, SCRATCH,
};
use crate::law::{Kinematics, LawOut, PairConst};

/// A root of the slip condition this close to a piece's end (relative to a²) is taken as the end.
const ROOT_TOL: f64 = 1e-13;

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

/// Drops the pieces of the line beyond the contact radius `a` (m) and ends the last one at it.
#[inline(always)]
fn shrink(line: &mut Vec<LinePiece>, a: f64) {
    while let Some(m) = std::num::NonZeroUsize::new(line.len()) {
        let m = m.get();
        let x0 = if m >= 2 { line[m - 2].x1 } else { 0.0 };
        if x0 >= a {
            line.pop();
        } else {
            line[m - 1].x1 = a;
            break;
        }
    }
}

/// The Coulomb pass over the pieces `line` from `x_first` (m): each piece split where it crosses
/// the limit κ (A − y) forwards or backwards, the parts beyond it slipped onto the limit, the
/// results appended to `v` (merged where equal). Returns the slip work over 8G* (m³, before the
/// stiffness) and the sticking length (m).
#[inline(always)]
fn slip_pass(
    line: &[LinePiece],
    x_first: f64,
    kap: f64,
    big_a: f64,
    v: &mut Vec<LinePiece>,
) -> (f64, f64) {
    // Coulomb limit of the springs at y: κ (A − y), κ = μE*/(4G* R*).
    let lim = |y: f64| (kap * (big_a - y)).max(0.0);
    let mut work = 0.0;
    let mut x0 = x_first;
    // The lazy pieces stick.
    let mut stuck = x_first;
    for pc in line.iter() {
        let (y0, y1) = (x0 * x0, pc.x1 * pc.x1);
        // Excess over the limit forwards (+) and backwards (−): both affine in y, and
        // never both positive.
        let up = |y: f64| pc.p - kap * big_a + (pc.q + kap) * y;
        let down = |y: f64| -pc.p - kap * big_a + (kap - pc.q) * y;
        let (u0, u1, d0, d1) = (up(y0) > 0.0, up(y1) > 0.0, down(y0) > 0.0, down(y1) > 0.0);
        if !(u0 || u1 || d0 || d1) {
            stuck += pc.x1 - x0;
            push_merging(v, *pc);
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
            push_merging(v, piece);
            (ya, xa) = (yb, xb);
        }
        x0 = pc.x1;
    }
    (work, stuck)
}

/// Merges the closest adjacent pieces of `v` (their force kept) until at most
/// [`LINE_PIECES`] remain: bounded memory.
#[inline(always)]
fn merge_closest(v: &mut Vec<LinePiece>) {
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
}

/// Makes the leading pieces of `v` that stick with a margin of at least [`LAZY_MARGIN`] κA
/// (and lie inside the radius `a`, m) the lazy prefix of `h`, with the sum of their integrals.
#[inline(always)]
fn lazy_prefix(h: &mut Line, v: &[LinePiece], kap: f64, big_a: f64, a: f64) {
    let lim = |y: f64| (kap * (big_a - y)).max(0.0);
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
    h.lazy_sum = sum;
}

impl MdLaw {
    /// One step of a history held on a line, exactly. `None` (history untouched) if the
    /// increment leaves the line: the caller moves the history to the grid.
    pub(super) fn line_step(&self, c: &PairConst, k: &Kinematics, h: &mut Line) -> Option<LawOut> {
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
            let p = h.pending + ds;
            let room = kap * r * (LAZY_MARGIN * h.d_ref + (d - h.d_ref));
            room > 0.0 && p.abs() <= room
        };
        let first = if lazy_ok {
            h.pending += ds;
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
            shrink(&mut h.line, a);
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
        let (mut work, mut stuck) = (0.0, 0.0);
        SCRATCH.with(|cell| {
            let mut v = cell.borrow_mut();
            v.clear();
            let x_first = if first > 0 { h.line[first - 1].x1 } else { 0.0 };
            (work, stuck) = slip_pass(&h.line[first..], x_first, kap, big_a, &mut v);
            h.line.truncate(first);
            if first + v.len() > LINE_PIECES {
                // Over the bound: every piece, the lazy ones brought up to date, is merged below.
                h.flush_line();
                let mut all = std::mem::take(&mut h.line);
                all.extend_from_slice(&v);
                *v = all;
            }
            merge_closest(&mut v);
            if h.lazy == 0 {
                // A full pass: the leading pieces that stick with a margin of at least
                // LAZY_MARGIN κA become the lazy prefix.
                lazy_prefix(h, &v, kap, big_a, a);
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

    /// Moves a history from its line `l` to the cell grid, fitted to the contact (X = a): each
    /// cell holds the exact average of the field over it.
    pub(super) fn move_to_grid(&self, c: &PairConst, h: &mut MdHistory, l: &Line) {
        let m = self.cells.max(4) & !1;
        let extent = l.a.max(0.0);
        let head = GridHead {
            t1: l.t1.to_array(),
            extent,
            d: extent * extent * c.inv_r_star,
            ..bytemuck::Zeroable::zeroed()
        };
        h.make_grid(m, m, head);
        if extent <= 0.0 {
            return;
        }
        let dx = extent / m as f64;
        let mut u = vec![[0.0; 2]; m];
        let mut x0 = 0.0;
        for i in 0..l.line.len() {
            let pc = l.line_piece(i);
            // The cells that [x0, pc.x1] overlaps.
            let k0 = ((x0 / dx) as usize).min(m - 1);
            let k1 = ((pc.x1 / dx) as usize).min(m - 1);
            for (kk, v) in u.iter_mut().enumerate().take(k1 + 1).skip(k0) {
                let (lo, hi) = ((kk as f64 * dx).max(x0), ((kk + 1) as f64 * dx).min(pc.x1));
                if hi > lo {
                    let s = pc.integral(lo, hi) / dx;
                    *v = [v[0] + s * l.dir[0], v[1] + s * l.dir[1]];
                }
            }
            x0 = pc.x1;
        }
        self.store_grid(c, h, &u);
    }
}
