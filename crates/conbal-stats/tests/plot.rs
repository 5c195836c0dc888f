//! Plots: CSV parsing with named errors, strains measured from the end of compaction, files
//! written in both formats.

use conbal_core::math::Dim;
use conbal_stats::plot::{contact_figures, run_figures, write, Table};

fn history() -> String {
    let cols = "stage,step,e11,e22,e33,e12,e13,e23,s11,s22,s33,s12,s13,s23,p,tau_oct,gamma_oct,ev,cn,cn_mech";
    let mut s = format!("{cols}\n");
    // Compaction: a large volumetric strain; then shear: e11 = −e22 = x from there.
    s.push_str("1,100,0.05,0.05,0,0,0,0,1e5,1e5,0,0,0,0,1e5,0,0,0.1,3,3.5\n");
    for k in 1..=10 {
        let x = 1e-4 * k as f64;
        s.push_str(&format!(
            "2,{},{},{},0,0,0,0,1.2e5,0.8e5,0,0,0,0,1e5,2e4,0,0.1,3,3.5\n",
            100 + k,
            0.05 + x,
            0.05 - x
        ));
    }
    s
}

#[test]
fn strains_are_measured_from_the_end_of_compaction() {
    let t = Table::parse(&history(), "h.csv").unwrap();
    let figs = run_figures(&t, Dim::Two, &["compaction".into(), "shear".into()]).unwrap();
    let tg = figs.iter().find(|f| f.name == "tau_gamma").unwrap();
    assert_eq!(tg.series.len(), 1, "compaction left out");
    assert_eq!(tg.series[0].label, "shear");
    // 2D γ = √((Δe11 − Δe22)² + (2Δe12)²) = 2x, in %.
    for (k, p) in tg.series[0].points.iter().enumerate() {
        let x = 1e-4 * (k + 1) as f64;
        assert!((p.0 - 200.0 * x).abs() < 1e-9, "γ {} vs {}", p.0, 200.0 * x);
        assert!((p.1 - 20.0).abs() < 1e-12, "τ in kPa");
    }
    let ev = figs.iter().find(|f| f.name == "ev_gamma").unwrap();
    assert!(
        ev.series[0].points.iter().all(|p| p.1.abs() < 1e-12),
        "no volume change"
    );
    let loops = figs.iter().find(|f| f.name == "loops_pure_shear").unwrap();
    assert!(
        (loops.series[0].points[0].0 - 0.02).abs() < 1e-9,
        "Δε11 − Δε22 = 2e-4 = 0.02 %"
    );
    assert!(
        (loops.series[0].points[0].1 - 20.0).abs() < 1e-9,
        "(σ11 − σ22)/2 = 20 kPa"
    );
    // 3D: γoct = (2√2/3)·... of the same increment; only checked to be produced and finite.
    let f3 = run_figures(&t, Dim::Three, &["compaction".into(), "shear".into()]).unwrap();
    assert!(f3.iter().all(|f| f
        .series
        .iter()
        .all(|s| s.points.iter().all(|p| p.0.is_finite() && p.1.is_finite()))));
    assert_eq!(f3[0].x, "γoct (%)");
    let path = figs.iter().find(|f| f.name == "stress_path").unwrap();
    assert!(
        (path.series[0].points[0].0 - 40.0).abs() < 1e-9,
        "σ11 − σ22 = 40 kPa"
    );
    let dir = std::env::temp_dir().join(format!("conbal-plot-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for f in &figs {
        for p in write(f, &dir).unwrap() {
            assert!(
                std::fs::metadata(&p).unwrap().len() > 1000,
                "{}",
                p.display()
            );
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_tables_name_the_problem() {
    let e = Table::parse("a,b\n1,2\n3\n", "x.csv")
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("x.csv: line 3: 1 cells, the header has 2"),
        "{e}"
    );
    let e = Table::parse("a,b\n1,z\n", "x.csv")
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("`b` = \"z\" is not a number"), "{e}");
    let t = Table::parse("segment,increment\n1,1\n", "c.csv").unwrap();
    assert!(contact_figures(&t)
        .err()
        .unwrap()
        .to_string()
        .contains("column `disp_t1` missing"));
}
