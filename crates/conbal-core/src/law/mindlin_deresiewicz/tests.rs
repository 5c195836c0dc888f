//! Tests of the `mindlin-deresiewicz` law against the closed forms of Cattaneo–Mindlin and
//! Mindlin–Deresiewicz, against a fine grid on turning paths, and of its exact shortcuts.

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
        dw: DVec3::ZERO,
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
    let mut h = MdHistory::default();
    if grid {
        h.make_grid(0, 0, bytemuck::Zeroable::zeroed());
    }
    h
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
            lazy_steps += (h.age() > 0) as usize;
            assert_eq!(h.on_grid(), grid);
            if grid {
                // Memory is bounded: the history never grows, however long the path.
                assert_eq!(h.cells(), DEFAULT_CELLS);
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

/// The error columns of the convergence table of docs/contact-law.md (print them with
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
/// circle, at constant N, against M = 1024; prints the rows of the study in docs/contact-law.md.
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

/// The grid of pairs that a contact in full sliding is held on (docs/contact-law.md): on paths that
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
                    held += h.coarse() as usize;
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
    assert!(h.coarse(), "full sliding is held on pairs");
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
        assert!(!h.on_grid());
        most = most.max(h.pieces());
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

/// No increment is lost however small: the law's own dependence on the step size is first
/// order, so on a circle of radius δs/2 (partial slip) and one of 2 δs (full sliding, on the
/// pairs), two turns each, going from 80,000 to 800,000 steps a turn must change the forces ten
/// times less than going from 8,000 to 80,000 (measured 0.101 and 0.100, as with f64 cells), down
/// to increments of 1.6e-5 δs. Cells that stick are never rounded while they stick, and cells
/// that slip keep their direction to 2e-9 rad; rounding every cell each step (or the pairs of a
/// sliding contact) breaks it (measured 36 times too large before the pairs kept their limit).
#[test]
fn fine_increments_lose_nothing() {
    let cs = case(DEFAULT_CELLS);
    let ds = cs.delta_s();
    let mun = cs.mu * cs.n;
    let run = |radius: f64, p: usize| {
        drive_2d(&cs, &mut fresh(true), &circle_path(&cs, radius, p / 4, p))
    };
    for radius in [0.5 * ds, 2.0 * ds] {
        let [a, b, c] = [8_000, 80_000, 800_000].map(|p| run(radius, p));
        let gap = |x: &[(f64, f64, f64)], y: &[(f64, f64, f64)]| {
            x.iter()
                .enumerate()
                .map(|(i, p)| {
                    let q = y[10 * i];
                    ((p.0 - q.0).powi(2) + (p.1 - q.1).powi(2)).sqrt()
                })
                .fold(0.0, f64::max)
                / mun
        };
        let (coarse, fine) = (gap(&a, &b), gap(&b, &c));
        let r = fine / coarse;
        assert!(
            (0.08..0.12).contains(&r),
            "circle of {} δs: {coarse:.2e} then {fine:.2e} of μN",
            radius / ds
        );
    }
}

/// The pass over the cells four at a time (AVX2) and the scalar pass in the same four lanes give
/// the same words, masks and sums bit for bit: random cells of both forms (fixed ones near and
/// far from their limits, some out of range), random increments and shifts, folded or not,
/// every start and end cell; skipped on processors without AVX2 (the scalar pass is then the
/// only one).
#[test]
fn avx2_pass_is_bit_identical_to_the_scalar_pass() {
    use crate::simd::{WordPass, WordSums};
    let mut seed = 11u64;
    let mut rnd = || crate::math::lcg(&mut seed);
    let mut vector_ran = 0;
    for trial in 0..3000 {
        let m = 64 + 64 * (trial % 2);
        let d = 1e-6 * (1.0 + rnd());
        let lambda = 0.2 + 0.1 * rnd();
        let q = 1.5 * lambda * d / 32767.0 * (1.0 + rnd());
        let scale = [1e-4, 1e-2, 1.0][trial % 3];
        let p = WordPass {
            du: [
                scale * lambda * d * (rnd() - 0.5),
                scale * lambda * d * (rnd() - 0.5),
            ],
            shift: [1e3 * q * (rnd() - 0.5), 1e3 * q * (rnd() - 0.5)],
            enc: [0.5 * q * (rnd() - 0.5), 0.5 * q * (rnd() - 0.5)],
            q,
            inv_q: 1.0 / q,
            lambda,
            d,
            d_old: d * (1.0 + 0.01 * (rnd() - 0.5)),
            c3: d / (m * m) as f64 * (1.0 + 0.5 * rnd()),
            fold: trial % 5 == 0,
        };
        let words: Vec<u32> = (0..m).map(|_| (rnd() * 4_294_967_295.0) as u32).collect();
        let mask: Vec<u64> = (0..m / 64)
            .map(|_| ((rnd() * 4_294_967_295.0) as u64) << 32 | (rnd() * 4_294_967_295.0) as u64)
            .collect();
        let first = (trial * 7) % 40;
        let to = (first + (trial * 13) % 90).min(m);
        let scalar = |cells: &mut Vec<u32>, mk: &mut Vec<u64>, from: usize, s: &mut WordSums| {
            for k in from..to {
                let on = (mk[k >> 6] >> (k & 63)) & 1 != 0;
                let st = p.cell(k, cells[k], on);
                cells[k] = st.word;
                let bit = 1u64 << (k & 63);
                mk[k >> 6] = if st.on {
                    mk[k >> 6] | bit
                } else {
                    mk[k >> 6] & !bit
                };
                let j = (k - first) % 4;
                s.tx[j] += st.v[0];
                s.ty[j] += st.v[1];
                s.work[j] += st.work;
                s.stuck += !st.on as usize;
            }
        };
        let (mut wa, mut ma, mut sa) = (words.clone(), mask.clone(), WordSums::default());
        scalar(&mut wa, &mut ma, first, &mut sa);
        let (mut wb, mut mb, mut sb) = (words, mask, WordSums::default());
        let k = p.run(&mut wb, &mut mb, first, to, &mut sb);
        vector_ran += (k > first) as usize;
        scalar(&mut wb, &mut mb, k, &mut sb);
        assert_eq!(wa, wb, "trial {trial}: words");
        assert_eq!(ma, mb, "trial {trial}: mask");
        let bits = |s: &WordSums| {
            [s.tx, s.ty, s.work]
                .iter()
                .flatten()
                .map(|x| x.to_bits())
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&sa), bits(&sb), "trial {trial}: sums");
        assert_eq!(sa.stuck, sb.stuck, "trial {trial}: stuck");
    }
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        assert!(
            vector_ran > 1000,
            "the vector pass ran in {vector_ran} trials"
        );
    }
}
