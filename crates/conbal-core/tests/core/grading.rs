//! Grading curves: the D values of a curve against hand-computed ones, and generated packings
//! whose mass-weighted D10, D30, D50, D60 follow the curve for a few thousand spheres.

use conbal_core::math::Dim;
use conbal_core::packing::{generate, Grading, GradingStats, PackingSpec};

/// A sieve curve read linearly in log d: Ottawa 20–30's band midpoints (0.6 mm 2.5 %, 0.85 mm
/// 92.5 %) give D_x = 0.6 mm · (0.85/0.6)^((x − 2.5)/90) for x in (2.5, 92.5); exact to 1e-12.
#[test]
fn d_values_of_a_sieve_curve_by_hand() {
    let g = Grading {
        diameters: vec![0.5e-3, 0.6e-3, 0.85e-3, 1.18e-3],
        passing: vec![0.0, 0.025, 0.925, 1.0],
    };
    let s = g.stats();
    let by_hand = |x: f64| 0.6e-3 * (0.85f64 / 0.6).powf((x - 2.5) / 90.0);
    for (got, x) in [(s.d10, 10.0), (s.d30, 30.0), (s.d50, 50.0), (s.d60, 60.0)] {
        assert!((got / by_hand(x) - 1.0).abs() < 1e-12, "D{x}: {got}");
    }
    assert!((s.cu - by_hand(60.0) / by_hand(10.0)).abs() < 1e-12);
    assert_eq!(g.range(), (0.5e-3, 1.18e-3));
}

/// A log-normal curve has its median at d50 and exactly the uniformity asked for (the σ of the
/// cut curve is solved for it); its D values follow ln D_x = ln D50 + σ z_x of the cut normal.
#[test]
fn log_normal_curve_has_its_d50_and_cu() {
    for (d50, cu) in [(0.19e-3, 1.5), (0.5e-3, 2.5)] {
        let s = Grading::log_normal(d50, cu).stats();
        // The 51-point table is linear in log d between points: the D values interpolate the
        // normal curve, within 2e-3 relative.
        assert!((s.d50 / d50 - 1.0).abs() < 1e-9, "D50 {}", s.d50);
        assert!((s.cu / cu - 1.0).abs() < 2e-3, "Cu {} for {cu}", s.cu);
    }
}

/// Generated packings of 3000 spheres: the mass-weighted D10, D30, D50 and D60 of the spheres
/// within 2 % of the curve's (for the narrow shipped curves and a broad one, Cu = 3), and no
/// sphere outside the curve's range. 2 %: the strata put one sphere per 1/3000 of the number,
/// and the largest spheres carry the mass; measured worst 0.04 % (the broad curve's D60).
#[test]
fn generated_packings_follow_their_grading() {
    let curves = [
        Grading::log_normal(0.19e-3, 1.5),
        Grading {
            diameters: vec![0.5e-3, 0.6e-3, 0.85e-3, 1.18e-3],
            passing: vec![0.0, 0.025, 0.925, 1.0],
        },
        Grading {
            diameters: vec![0.2e-3, 0.4e-3, 1.0e-3, 2.0e-3],
            passing: vec![0.0, 0.2, 0.7, 1.0],
        },
    ];
    for g in curves {
        let spec = PackingSpec {
            dim: Dim::Three,
            count: 3000,
            radii: vec![],
            fractions: vec![],
            grading: Some(g.clone()),
            initial_porosity: 0.75,
            seed: 3,
            thickness: None,
        };
        let (_, p) = generate(&spec).unwrap();
        let d: Vec<f64> = p.radius.iter().map(|r| 2.0 * r).collect();
        let got = GradingStats::of(&d);
        let want = g.stats();
        let (lo, hi) = g.range();
        assert!(d
            .iter()
            .all(|&x| x >= lo * (1.0 - 1e-12) && x <= hi * (1.0 + 1e-12)));
        for (a, b, what) in [
            (got.d10, want.d10, "D10"),
            (got.d30, want.d30, "D30"),
            (got.d50, want.d50, "D50"),
            (got.d60, want.d60, "D60"),
        ] {
            eprintln!(
                "{what}: {a:.5e} vs {b:.5e} ({:+.2} %)",
                100.0 * (a / b - 1.0)
            );
            assert!((a / b - 1.0).abs() < 0.02, "{what}: {a} vs {b}");
        }
    }
}
