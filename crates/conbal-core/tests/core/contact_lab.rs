//! The `mindlin-deresiewicz` law through the single-contact laboratory, against closed forms
//! (docs/physics.md) and closed forms derived here, plus invariants on random paths.
//!
//! Pair: two glass-bead spheres of radius 1 mm (R* = 0.5 mm), μ = 0.32. A path along one
//! direction is held exactly by the law (module `md`), so the closed forms of those paths are met
//! to round-off: tolerance 1e-9 of the slip distance δs, of μN or of the quantity compared. Paths
//! that turn in the tangent plane go to the cell grid; their checks are invariants.

use conbal_core::lab::{run, Normal, Row, Segment, Tangential};
use conbal_core::law::mindlin_deresiewicz::MdLaw;
use conbal_core::law::LawSpec;
use conbal_core::law::{hertz_mindlin, PairConst};
use conbal_core::material::Material;
use proptest::prelude::*;

const MU: f64 = 0.32;

fn md() -> LawSpec {
    let m = Material::GLASS_BEADS;
    LawSpec::Md(MdLaw::new(m.e_star(), m.g_star(), MU, 0.0))
}

fn pair() -> PairConst {
    PairConst::new(1e-3, 1e-3, 1.0, 1.0)
}

/// Contact radius (m) and slip distance δs (m) at normal force `n` (N).
fn a_ds(n: f64) -> (f64, f64) {
    let m = Material::GLASS_BEADS;
    let r = pair().r_star;
    let a = (3.0 * n * r / (4.0 * m.e_star())).cbrt();
    (a, 3.0 * MU * n / (16.0 * m.g_star() * a))
}

/// Mindlin's energy per cycle (J) of a constant-N cycle between ±τμN (docs/physics.md), at μN = `mun`
/// (N) and contact radius `a` (m).
fn cycle_energy_cf(mun: f64, a: f64, tau: f64) -> f64 {
    let g = Material::GLASS_BEADS.g_star();
    9.0 * mun * mun / (10.0 * a * g)
        * (1.0
            - (1.0 - tau).powf(5.0 / 3.0)
            - 5.0 * tau / 6.0 * (1.0 + (1.0 - tau).powf(2.0 / 3.0)))
}

/// Cattaneo–Mindlin virgin displacement (m) at tangential force `t` (N).
fn virgin_cf(ds: f64, mun: f64, t: f64) -> f64 {
    ds * (1.0 - (1.0 - t / mun).powf(2.0 / 3.0))
}

/// Masing unloading displacement (m) at force `t` after virgin loading to (`ustar`, `ts`).
fn unloading_cf(ds: f64, mun: f64, ustar: f64, ts: f64, t: f64) -> f64 {
    ustar - 2.0 * ds * (1.0 - (1.0 - (ts - t) / (2.0 * mun)).powf(2.0 / 3.0))
}

fn seg(increments: usize, normal: Normal, tangential: Tangential) -> Segment {
    Segment {
        increments,
        normal,
        tangential,
        rolling: [0.0; 2],
        twisting: 0.0,
    }
}

fn of_segment(rows: &[Row], s: usize) -> Vec<Row> {
    rows.iter().filter(|r| r.segment == s).copied().collect()
}

/// A force-controlled cycle of `md()` at constant N = `n` along the unit direction `e`: 10
/// increments to T = 0, `first` to T = +ts, then `halves` half-cycles of 2·`first` increments
/// to −ts, +ts, … (segments 3, 4, …).
fn force_cycle(n: f64, e: [f64; 2], ts: f64, first: usize, halves: usize) -> Vec<Row> {
    let f = |t: f64| Tangential::Force([t * e[0], t * e[1]]);
    let mut segments = vec![
        seg(10, Normal::Force(n), f(0.0)),
        seg(first, Normal::Force(n), f(ts)),
    ];
    for k in 0..halves {
        let t = if k % 2 == 0 { -ts } else { ts };
        segments.push(seg(2 * first, Normal::Force(n), f(t)));
    }
    run(&md(), &pair(), &segments).unwrap()
}

/// Checks a [`force_cycle`] along `e` against the closed forms: the virgin curve (segment 2) and
/// the unloading curve (segment 3) within 1e-9 δs of displacement along `e`, and the energy of
/// the first cycle (segments 3 and 4) within 1e-9 of Mindlin's.
fn check_cycle(rows: &[Row], e: [f64; 2], n: f64, tau: f64, label: &str) {
    let (a, ds) = a_ds(n);
    let mun = MU * n;
    let ts = tau * mun;
    let along = |r: &Row| {
        (
            r.ft[0] * e[0] + r.ft[1] * e[1],
            r.disp_t[0] * e[0] + r.disp_t[1] * e[1],
        )
    };
    for r in of_segment(rows, 2) {
        let (t, u) = along(&r);
        let cf = virgin_cf(ds, mun, t);
        assert!((u - cf).abs() < 1e-9 * ds, "{label}: virgin {u} vs {cf}");
    }
    let ustar = along(of_segment(rows, 2).last().unwrap()).1;
    for r in of_segment(rows, 3) {
        let (t, u) = along(&r);
        let cf = unloading_cf(ds, mun, ustar, ts, t);
        assert!((u - cf).abs() < 1e-9 * ds, "{label}: unloading {u} vs {cf}");
    }
    let w_cf = cycle_energy_cf(mun, a, tau);
    let d_end = |k: usize| of_segment(rows, k).last().unwrap().dissipated;
    let w = d_end(4) - d_end(2);
    assert!(
        (w / w_cf - 1.0).abs() < 1e-9,
        "{label}: energy per cycle {w} vs {w_cf}"
    );
}

/// Constant N, force-controlled: virgin loading, unloading, reloading against the closed forms;
/// the energy of a cycle; the stabilized loop repeats; force targets met to 1e-9.
#[test]
fn constant_normal_force_cycle() {
    let n = 1.0;
    let ds = a_ds(n).1;
    let mun = MU * n;
    let tau: f64 = 0.8;
    let ts = tau * mun;
    let rows = force_cycle(n, [1.0, 0.0], ts, 400, 4);
    for r in rows.iter().filter(|r| r.segment > 1) {
        assert!((r.fn_ - n).abs() <= 1e-9 * n, "normal force {}", r.fn_);
    }
    // Targets met exactly along the segment's straight line.
    for r in of_segment(&rows, 2) {
        let target = ts * r.increment as f64 / 400.0;
        assert!((r.ft[0] - target).abs() <= 1e-9 * target.max(1e-3 * mun));
        assert_eq!(r.ft[1], 0.0);
    }
    check_cycle(&rows, [1.0, 0.0], n, tau, "along t1");
    let ustar = of_segment(&rows, 2).last().unwrap().disp_t[0];
    for r in of_segment(&rows, 4) {
        // Reloading: the mirror image (Masing).
        let cf = -ustar + 2.0 * ds * (1.0 - (1.0 - (r.ft[0] + ts) / (2.0 * mun)).powf(2.0 / 3.0));
        assert!(
            (r.disp_t[0] - cf).abs() < 1e-9 * ds,
            "reloading {} vs {cf}",
            r.disp_t[0]
        );
    }
    // The loop is stable: the second cycle repeats the first.
    let (c1, c2) = (
        [of_segment(&rows, 3), of_segment(&rows, 4)].concat(),
        [of_segment(&rows, 5), of_segment(&rows, 6)].concat(),
    );
    for (x, y) in c1.iter().zip(&c2) {
        assert!((x.disp_t[0] - y.disp_t[0]).abs() < 1e-9 * ds);
    }
    let d_end = |s: usize| of_segment(&rows, s).last().unwrap().dissipated;
    let w = d_end(4) - d_end(2);
    assert!(((d_end(6) - d_end(4)) / w - 1.0).abs() < 1e-9);
}

/// The force-controlled cycle along lines at 30°, 45° and 135° in the tangent plane: the same
/// closed forms (virgin and unloading curves within 1e-9 δs in |u|, the energy per cycle within
/// 1e-9) as along t1, and the force stays on its line. (The lab's Newton solver probes along
/// and across the force change, so its cross probe cannot spoil a step along the line.)
#[test]
fn force_cycles_along_any_line() {
    let n = 1.0;
    let mun = MU * n;
    let tau: f64 = 0.6;
    for deg in [30.0f64, 45.0, 135.0] {
        let (c, s) = (deg.to_radians().cos(), deg.to_radians().sin());
        let rows = force_cycle(n, [c, s], tau * mun, 300, 2);
        for r in rows.iter().filter(|r| r.segment > 1) {
            assert!(
                (r.ft[1] * c - r.ft[0] * s).abs() <= 1e-9 * mun,
                "{deg}°: off the line"
            );
        }
        check_cycle(&rows, [c, s], n, tau, &format!("{deg}°"));
    }
}

/// Varying N with |dT| ≤ μ dN: no new slip (no dissipation), and every displacement increment is
/// dT / (8 G* a): integrated, δt(N) = c/(8G* k) · (3/2)(N^{2/3} − N1^{2/3}) with a = k N^{1/3},
/// k = (3R*/(4E*))^{1/3}, c = dT/dN (derived here from Mindlin's no-slip stiffness).
#[test]
fn rising_normal_force_with_small_ratio_does_not_slip() {
    let g = Material::GLASS_BEADS.g_star();
    let k = a_ds(1.0).0;
    let c = 0.5 * MU;
    // First a partial-slip state at N = 1 N, T = 0.5 μN.
    let t1 = 0.5 * MU;
    let rows = run(
        &md(),
        &pair(),
        &[
            seg(10, Normal::Force(1.0), Tangential::Force([0.0, 0.0])),
            seg(400, Normal::Force(1.0), Tangential::Force([t1, 0.0])),
            seg(1000, Normal::Force(2.0), Tangential::Force([t1 + c, 0.0])),
        ],
    )
    .unwrap();
    let start = *of_segment(&rows, 2).last().unwrap();
    assert!(start.dissipated > 0.0, "the first loading slips");
    for r in of_segment(&rows, 3) {
        let n = r.fn_;
        let cf = start.disp_t[0] + c / (8.0 * g * k) * 1.5 * (n.powf(2.0 / 3.0) - 1.0);
        let du = cf - start.disp_t[0];
        assert!(
            (r.disp_t[0] - cf).abs() < 1e-9 * du.max(1e-12),
            "{} vs {cf}",
            r.disp_t[0]
        );
        assert!(
            r.dissipated - start.dissipated <= 1e-6 * start.dissipated,
            "new slip: {}",
            r.dissipated - start.dissipated
        );
    }
}

/// A proportional path T = cN from zero (c < μ) never slips; its closed form (derived here: with
/// no slip dT = 8G*a dδt and dN = 2E*a dδ, so δt = c E* δ / (4 G*)). "Never slips": the energy
/// dissipated stays below 1e-6 of the work done, the round-off of the edge cell that material
/// enters during each increment.
#[test]
fn proportional_path_never_slips() {
    let m = Material::GLASS_BEADS;
    let c = 0.2;
    let rows = run(
        &md(),
        &pair(),
        &[seg(
            1000,
            Normal::Force(1.0),
            Tangential::Force([c * 1.0, 0.0]),
        )],
    )
    .unwrap();
    let mut work = 0.0;
    let mut prev = (0.0, 0.0);
    for r in &rows {
        work += 0.5 * (r.ft[0] + prev.0) * (r.disp_t[0] - prev.1);
        prev = (r.ft[0], r.disp_t[0]);

        let cf = c * m.e_star() * r.overlap / (4.0 * m.g_star());
        assert!(
            (r.disp_t[0] - cf).abs() < 1e-9 * cf,
            "{} vs {cf}",
            r.disp_t[0]
        );
        assert!((r.ft[0] - c * r.fn_).abs() <= 1e-9 * r.ft[0]);
    }
    let slip = rows.last().unwrap().dissipated;
    assert!(slip <= 1e-6 * work, "slip {slip} of {work}");
}

/// After Cattaneo loading to a displacement U, raising N at fixed U leaves T unchanged (the new
/// annulus enters unstressed); lowering N at fixed U follows the virgin curve of the current N,
/// T = μN [1 − (1 − U/δs(N))^{3/2}] (derived here: the springs' state min(U, λ(δ − x²/R*)) is
/// then exactly the virgin state at the new N). A path along one direction is held exactly (the
/// field in pieces affine in x²), so the only error is round-off: tolerance 1e-9 of μN.
#[test]
fn normal_force_changes_at_fixed_displacement() {
    let err = fixed_displacement_error(conbal_core::law::mindlin_deresiewicz::DEFAULT_CELLS);
    assert!(err < 1e-9, "falling N: error {err} of μN");
}

/// Runs the fixed-displacement path with `cells`; returns the worst error of the falling-N
/// segment relative to μN.
fn fixed_displacement_error(cells: usize) -> f64 {
    let m = Material::GLASS_BEADS;
    let mut l = MdLaw::new(m.e_star(), m.g_star(), MU, 0.0);
    l.cells = cells;
    let law = LawSpec::Md(l);
    let (_, ds1) = a_ds(1.0);
    let u1 = ds1 * (1.0 - 0.7f64.powf(2.0 / 3.0));
    let d = |u: f64| Tangential::Displacement([u, 0.0]);
    let rows = run(
        &law,
        &pair(),
        &[
            seg(10, Normal::Force(1.0), d(0.0)),
            seg(400, Normal::Force(1.0), d(u1)),
            seg(500, Normal::Force(2.0), d(u1)),
            seg(500, Normal::Force(1.0), d(u1)),
            seg(500, Normal::Force(0.5), d(u1)),
        ],
    )
    .unwrap();
    let t1 = of_segment(&rows, 2).last().unwrap().ft[0];
    assert!((t1 / (0.3 * MU) - 1.0).abs() < 1e-3, "τ = 0.3: {t1}");
    for r in of_segment(&rows, 3) {
        assert!(
            (r.ft[0] - t1).abs() < 1e-9 * t1,
            "rising N: {} vs {t1}",
            r.ft[0]
        );
    }
    of_segment(&rows, 5)
        .iter()
        .map(|r| {
            let (_, ds) = a_ds(r.fn_);
            let cf = MU * r.fn_ * (1.0 - (1.0 - u1 / ds).powf(1.5));
            (r.ft[0] - cf).abs() / (MU * r.fn_)
        })
        .fold(0.0, f64::max)
}

/// The normal force falls to zero: the contact is lost and its history cleared; it re-forms with
/// no tangential force at the displacement where it re-forms.
#[test]
fn contact_lost_and_reformed() {
    let (_, ds) = a_ds(1.0);
    let d = |u: f64| Tangential::Displacement([u, 0.0]);
    let rows = run(
        &md(),
        &pair(),
        &[
            seg(10, Normal::Force(1.0), d(0.0)),
            seg(100, Normal::Force(1.0), d(0.5 * ds)),
            seg(100, Normal::Force(0.0), d(0.5 * ds)),
            seg(100, Normal::Force(1.0), d(0.5 * ds)),
            seg(100, Normal::Force(1.0), d(0.6 * ds)),
        ],
    )
    .unwrap();
    let lost = of_segment(&rows, 3).last().copied().unwrap();
    assert_eq!((lost.fn_, lost.ft), (0.0, [0.0, 0.0]));
    for r in of_segment(&rows, 4) {
        assert_eq!(r.ft, [0.0, 0.0]);
    }
    // Reloading from the re-formed contact is virgin loading from its own origin.
    let r = of_segment(&rows, 5).last().copied().unwrap();
    let cf = MU * (1.0 - (1.0 - 0.1 * ds / ds).powf(1.5));
    assert!((r.ft[0] - cf).abs() < 1e-3 * MU);
}

/// `hertz-mindlin` through the laboratory: no-slip stiffness 8G*a and the Coulomb cap.
#[test]
fn hertz_mindlin_stiffness_and_cap() {
    let m = Material::GLASS_BEADS;
    let law = LawSpec::Spring(hertz_mindlin(&m, MU, 0.0));
    let (a, ds) = a_ds(1.0);
    let du = 1e-4 * ds;
    let rows = run(
        &law,
        &pair(),
        &[
            seg(10, Normal::Force(1.0), Tangential::Displacement([0.0, 0.0])),
            seg(1, Normal::Force(1.0), Tangential::Displacement([du, 0.0])),
            seg(
                100,
                Normal::Force(1.0),
                Tangential::Displacement([10.0 * ds, 0.0]),
            ),
        ],
    )
    .unwrap();
    let r = of_segment(&rows, 2)[0];
    assert!((r.ft[0] / du / (8.0 * m.g_star() * a) - 1.0).abs() < 1e-9);
    let r = of_segment(&rows, 3).last().copied().unwrap();
    assert!((r.ft[0] / MU - 1.0).abs() < 1e-12);
}

/// 3D paths in the tangent plane: an L-shaped and a circular displacement path keep |T| ≤ μN.
/// On a circle every spring ends up sliding but lags the drive by an angle that grows with its
/// limit over the circle's radius, so |T| stays below μN; on a circle of 20 δs the lag is small
/// and |T| > 0.995 μN.
#[test]
fn turning_paths_in_the_tangent_plane() {
    let (_, ds) = a_ds(1.0);
    let mut segs = vec![
        seg(10, Normal::Force(1.0), Tangential::Displacement([0.0, 0.0])),
        seg(
            200,
            Normal::Force(1.0),
            Tangential::Displacement([0.5 * ds, 0.0]),
        ),
        seg(
            200,
            Normal::Force(1.0),
            Tangential::Displacement([0.5 * ds, 0.8 * ds]),
        ),
    ];
    let r = 20.0 * ds;
    for k in 0..=720 {
        let th = k as f64 * std::f64::consts::PI / 90.0;
        segs.push(seg(
            2,
            Normal::Force(1.0),
            Tangential::Displacement([r * th.cos(), r * th.sin()]),
        ));
    }
    let rows = run(&md(), &pair(), &segs).unwrap();
    for w in rows.windows(2) {
        assert!(w[1].dissipated >= w[0].dissipated);
    }
    for row in &rows {
        let t = (row.ft[0].powi(2) + row.ft[1].powi(2)).sqrt();
        assert!(t <= MU * row.fn_ * (1.0 + 1e-12), "|T| = {t}");
    }
    let last = rows.last().unwrap();
    let t = (last.ft[0].powi(2) + last.ft[1].powi(2)).sqrt();
    let ratio = t / (MU * last.fn_);
    assert!(
        ratio > 0.995 && ratio <= 1.0 + 1e-12,
        "sliding on the circle: {ratio}"
    );
}

fn random_path(steps: &[(f64, f64, f64)], ds: f64, sign: f64) -> Vec<Segment> {
    let mut segs = vec![seg(
        5,
        Normal::Force(1.0),
        Tangential::Displacement([0.0, 0.0]),
    )];
    for &(n, u1, u2) in steps {
        segs.push(seg(
            20,
            Normal::Force(n),
            Tangential::Displacement([sign * u1 * ds, sign * u2 * ds]),
        ));
    }
    segs
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// On random paths (N between 0.2 and 2 N, displacements within ±1.5 δs): |T| ≤ μN, the
    /// dissipation never decreases, and mirroring the tangential path mirrors the forces exactly
    /// with the same dissipation.
    #[test]
    fn invariants_on_random_paths(steps in prop::collection::vec((0.2f64..2.0, -1.5f64..1.5, -1.5f64..1.5), 1..8)) {
        let (_, ds) = a_ds(1.0);
        let rows = run(&md(), &pair(), &random_path(&steps, ds, 1.0)).unwrap();
        let mirrored = run(&md(), &pair(), &random_path(&steps, ds, -1.0)).unwrap();
        let mut last = 0.0;
        for (r, m) in rows.iter().zip(&mirrored) {
            let t = (r.ft[0].powi(2) + r.ft[1].powi(2)).sqrt();
            prop_assert!(t <= MU * r.fn_ * (1.0 + 1e-12));
            prop_assert!(r.dissipated >= last);
            last = r.dissipated;
            prop_assert_eq!(m.ft, [-r.ft[0], -r.ft[1]]);
            prop_assert_eq!(m.dissipated, r.dissipated);
        }
    }

    /// The same along one line at a random angle (the law's exact representation): |T| ≤ μN,
    /// the dissipation never decreases, the force stays on the line, and mirroring mirrors.
    #[test]
    fn invariants_on_random_line_paths(steps in prop::collection::vec((0.2f64..2.0, -1.5f64..1.5), 1..10), dir in 0.0f64..std::f64::consts::TAU) {
        let (_, ds) = a_ds(1.0);
        let steps: Vec<(f64, f64, f64)> =
            steps.iter().map(|&(n, u)| (n, u * dir.cos(), u * dir.sin())).collect();
        let rows = run(&md(), &pair(), &random_path(&steps, ds, 1.0)).unwrap();
        let mirrored = run(&md(), &pair(), &random_path(&steps, ds, -1.0)).unwrap();
        let mut last = 0.0;
        for (r, m) in rows.iter().zip(&mirrored) {
            let t = (r.ft[0].powi(2) + r.ft[1].powi(2)).sqrt();
            prop_assert!(t <= MU * r.fn_ * (1.0 + 1e-12));
            prop_assert!((r.ft[0] * dir.sin() - r.ft[1] * dir.cos()).abs() <= 1e-9 * MU * r.fn_);
            prop_assert!(r.dissipated >= last);
            last = r.dissipated;
            prop_assert!((m.ft[0] + r.ft[0]).abs() <= 1e-12 * MU && (m.ft[1] + r.ft[1]).abs() <= 1e-12 * MU);
            prop_assert!((m.dissipated - r.dissipated).abs() <= 1e-12 * r.dissipated.max(1e-30));
        }
    }

    /// A closed displacement loop at constant N (along one line: Masing's rule) returns to the same
    /// force after one settling cycle, and the energy dissipated in a settled cycle equals the loop
    /// area ∮ T · dU.
    #[test]
    fn closed_loops_settle(u1 in -1.2f64..1.2, v1 in -1.2f64..1.2, dir in 0.0f64..std::f64::consts::TAU) {
        let (u2, v2) = (u1 * dir.sin(), v1 * dir.sin());
        let (u1, v1) = (u1 * dir.cos(), v1 * dir.cos());
        let (_, ds) = a_ds(1.0);
        let p = |x: f64, y: f64| Tangential::Displacement([x * ds, y * ds]);
        let mut segs = vec![seg(5, Normal::Force(1.0), p(0.0, 0.0))];
        for _ in 0..3 {
            segs.push(seg(100, Normal::Force(1.0), p(u1, u2)));
            segs.push(seg(100, Normal::Force(1.0), p(v1, v2)));
            segs.push(seg(100, Normal::Force(1.0), p(0.0, 0.0)));
        }
        let rows = run(&md(), &pair(), &segs).unwrap();
        let cycle = |k: usize| rows[5 + 300 * k..5 + 300 * (k + 1)].to_vec();
        let (c2, c3) = (cycle(1), cycle(2));
        for (x, y) in c2.iter().zip(&c3) {
            prop_assert!((x.ft[0] - y.ft[0]).abs() <= 1e-9 * MU);
            prop_assert!((x.ft[1] - y.ft[1]).abs() <= 1e-9 * MU);
        }
        let mut area = 0.0;
        let mut prev = rows[5 + 300 - 1];
        for r in &c3 {
            area += 0.5 * (r.ft[0] + prev.ft[0]) * (r.disp_t[0] - prev.disp_t[0])
                + 0.5 * (r.ft[1] + prev.ft[1]) * (r.disp_t[1] - prev.disp_t[1]);
            prev = *r;
        }
        let w = c3.last().unwrap().dissipated - c2.last().unwrap().dissipated;
        let scale = MU * ds;
        prop_assert!(w >= 0.0);
        // The trapezoid rule on 300 increments: 1e-3 of the cycle's work scale μN δs.
        prop_assert!((w - area).abs() <= 1e-3 * scale, "{} vs {}", w, area);
    }
}

/// The rolling slot through the laboratory, for `hertz-mindlin` and `mindlin-deresiewicz` at
/// N = 1 N, against the closed forms of an elastic–perfectly-plastic spring whose stiffness is
/// fixed by the normal law (Ai et al. 2011): k_r = 2.25 · 2E*a · μr² R*², a = (3NR*/4E*)^{1/3}.
/// The elastic slope is k_r, the plateau μr R* N, and a closed rotation cycle ±θa
/// (θa = 4 θy, θy = μr R* N / k_r) dissipates the parallelogram's area 4 M_m (θa − θy); the
/// twisting spring likewise with k_tw = 0.5 · 8G*a · a² and plateau μt a N. Tolerance 1e-9: the
/// Hertz contact radius is met to the normal solver's 1e-13, the moments are then exact
/// arithmetic.
#[test]
fn rolling_and_twisting_moments_against_closed_forms() {
    let m = Material::GLASS_BEADS;
    let (mur, mut_) = (0.15, 0.4);
    let res = conbal_core::law::Resistance {
        rolling: mur,
        twisting: mut_,
        ..Default::default()
    };
    let n = 1.0;
    let r = pair().r_star;
    let a = (3.0 * n * r / (4.0 * m.e_star())).cbrt();
    let kr = 2.25 * 2.0 * m.e_star() * a * mur * mur * r * r;
    let ktw = 0.5 * 8.0 * m.g_star() * a * a * a;
    let (mr_max, mt_max) = (mur * r * n, mut_ * a * n);
    let (thr, tht) = (mr_max / kr, mt_max / ktw);
    for base in [md(), LawSpec::Spring(hertz_mindlin(&m, MU, 0.0))] {
        let law = base.with_resistance(Some(res));
        let rot = |rolling: [f64; 2], twisting: f64, increments: usize| Segment {
            increments,
            normal: Normal::Force(n),
            tangential: Tangential::Displacement([0.0; 2]),
            rolling,
            twisting,
        };
        let path = [
            rot([0.0; 2], 0.0, 20),
            rot([0.5 * thr, 0.0], 0.5 * tht, 10),
            rot([4.0 * thr, 0.0], 4.0 * tht, 70),
            rot([-4.0 * thr, 0.0], -4.0 * tht, 160),
            rot([4.0 * thr, 0.0], 4.0 * tht, 160),
        ];
        let rows = run(&law, &pair(), &path).unwrap();
        let close = |x: f64, want: f64, what: &str| {
            assert!(
                (x - want).abs() <= 1e-9 * want.abs().max(1e-300),
                "{law:?}: {what} {x} vs {want}"
            );
        };
        let elastic = of_segment(&rows, 2);
        let e = elastic.last().unwrap();
        close(e.mr[0], kr * 0.5 * thr, "elastic rolling moment");
        close(e.mt, ktw * 0.5 * tht, "elastic twisting moment");
        assert_eq!(e.mr[1], 0.0);
        let top = of_segment(&rows, 3);
        close(top.last().unwrap().mr[0], mr_max, "rolling plateau");
        close(top.last().unwrap().mt, mt_max, "twisting plateau");
        let bottom = of_segment(&rows, 4);
        close(bottom.last().unwrap().mr[0], -mr_max, "reversed plateau");
        // One closed cycle from the top of segment 3 to the top of segment 5: both springs'
        // parallelograms.
        let cycle =
            of_segment(&rows, 5).last().unwrap().dissipated - top.last().unwrap().dissipated;
        let want = 4.0 * mr_max * (4.0 * thr - thr) + 4.0 * mt_max * (4.0 * tht - tht);
        assert!(
            (cycle / want - 1.0).abs() < 1e-9,
            "{law:?}: cycle {cycle} vs {want}"
        );
        // The normal force and the tangential force are not touched by the rotations.
        for row in &rows[20..] {
            close(row.fn_, n, "normal force");
            assert_eq!(row.ft, [0.0; 2]);
        }
    }
}
