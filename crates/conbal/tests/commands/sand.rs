//! Sand: a graded packing compacted to a void ratio, sheared to large strain; the grading, the
//! density target and the peak and critical state in `summary.json`.

use crate::common::*;

fn summary(dir: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&read(dir.join("summary.json"))).unwrap()
}

/// The packing follows its grading (Ottawa 20–30's curve: D50 0.7211 mm and Cu 1.214 by hand
/// from the band midpoints, within 2 %), the preparation ends within 0.01 of its target void
/// ratio (and says so), and the drained triaxial stage reports a peak above its end state and a
/// critical-state block with finite means; with the same packing and no rolling resistance the
/// stress ratio at the end is lower.
#[test]
fn a_graded_sand_meets_its_void_ratio_and_reports_its_peak_and_critical_state() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("sand");
    run_file(&dir, "2", &[], &here("sand-small.toml"));
    let s = summary(&dir);
    let g = &s["grading"];
    let d50 = 0.6e-3 * (0.85f64 / 0.6).powf(47.5 / 90.0);
    let d10 = 0.6e-3 * (0.85f64 / 0.6).powf(7.5 / 90.0);
    let d60 = 0.6e-3 * (0.85f64 / 0.6).powf(57.5 / 90.0);
    assert!((g["d50"].as_f64().unwrap() / d50 - 1.0).abs() < 0.02, "{g}");
    assert!(
        (g["cu"].as_f64().unwrap() / (d60 / d10) - 1.0).abs() < 0.02,
        "{g}"
    );
    let prep = &s["stages"][0];
    let e = prep["void_ratio"].as_f64().unwrap();
    assert!((e - 0.70).abs() <= 0.01, "preparation ended at e = {e}");
    assert_eq!(prep["target_met"], true);
    let tx = &s["stages"][2];
    let peak = tx["peak"]["stress_ratio"].as_f64().unwrap();
    let cs = &tx["critical_state"];
    let m = cs["stress_ratio"].as_f64().unwrap();
    assert!(peak >= m, "peak {peak} below the final mean {m}");
    for k in [
        "friction_angle",
        "void_ratio",
        "p",
        "q",
        "dilatancy",
        "stress_ratio_change",
    ] {
        assert!(cs[k].as_f64().is_some_and(f64::is_finite), "{k}: {cs}");
    }
    // φ from M: sin φ = 3M/(6 + M).
    let phi = (3.0 * m / (6.0 + m)).asin().to_degrees();
    assert!((cs["friction_angle"].as_f64().unwrap() - phi).abs() < 1e-9);
    let h = read(dir.join("history.csv"));
    let header: Vec<&str> = h.lines().next().unwrap().split(',').collect();
    for c in ["void_ratio", "relative_density", "d_rolling"] {
        assert!(header.contains(&c), "{c} missing");
    }
    // Without rolling resistance, from the same scenario otherwise: weaker at the end.
    let smooth = tmp.path().join("smooth.toml");
    std::fs::write(
        &smooth,
        read(here("sand-small.toml")).replace("rolling_resistance = 0.3\n", ""),
    )
    .unwrap();
    let dir2 = tmp.path().join("smooth");
    run_file(&dir2, "2", &[], &smooth);
    let m2 = summary(&dir2)["stages"][2]["critical_state"]["stress_ratio"]
        .as_f64()
        .unwrap();
    assert!(
        m > 1.05 * m2,
        "q/p at the end: {m} with rolling resistance, {m2} without"
    );
}
