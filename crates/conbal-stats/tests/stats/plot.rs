//! Plots: CSV parsing with named errors, strains measured from the end of the preparation, files
//! written in both formats.

use conbal_core::math::Dim;
use conbal_stats::plot::{contact_figures, run_figures, write, StageInfo, Table};

fn history() -> String {
    let cols = "stage,step,e11,e22,e33,e12,e13,e23,s11,s22,s33,s12,s13,s23,p,tau_oct,gamma_oct,ev,cn,cn_mech";
    let mut s = format!("{cols}\n");
    // Compaction: a large volumetric strain; then shear: e11 = −e22 = x from there.
    s.push_str("0,100,0.05,0.05,0,0,0,0,1e5,1e5,0,0,0,0,1e5,0,0,0.1,3,3.5\n");
    for k in 1..=10 {
        let x = 1e-4 * k as f64;
        s.push_str(&format!(
            "1,{},{},{},0,0,0,0,1.2e5,0.8e5,0,0,0,0,1e5,2e4,0,0.1,3,3.5\n",
            100 + k,
            0.05 + x,
            0.05 - x
        ));
    }
    s
}

#[test]
fn strains_are_measured_from_the_end_of_the_preparation() {
    let t = Table::parse(&history(), "h.csv").unwrap();
    let figs = run_figures(
        &t,
        Dim::Two,
        &[
            StageInfo::named(0, "preparation"),
            StageInfo::named(1, "shear"),
        ],
    )
    .unwrap();
    let tg = figs.iter().find(|f| f.name == "tau_gamma").unwrap();
    assert_eq!(tg.series.len(), 1, "the preparation left out");
    assert_eq!(tg.series[0].label, "1 shear");
    // The stage's curve starts where compaction ended (γ = 0, τ = 0 there).
    assert_eq!(tg.series[0].points[0], (0.0, 0.0));
    // 2D γ = √((Δe11 − Δe22)² + (2Δe12)²) = 2x, in %.
    for (k, p) in tg.series[0].points[1..].iter().enumerate() {
        let x = 1e-4 * (k + 1) as f64;
        assert!((p.0 - 200.0 * x).abs() < 1e-9, "γ {} vs {}", p.0, 200.0 * x);
        assert!((p.1 - 20.0).abs() < 1e-12, "τ in kPa");
    }
    let ev = figs.iter().find(|f| f.name == "ev_gamma").unwrap();
    assert!(
        ev.series[0].points.iter().all(|p| p.1.abs() < 1e-12),
        "no volume change"
    );
    assert!(
        !figs
            .iter()
            .any(|f| f.name.starts_with("cyclic") || f.name.starts_with("triaxial")),
        "no cyclic or triaxial plots for a run without such stages"
    );
    // 3D: γoct = (2√2/3)·... of the same increment; only checked to be produced and finite.
    let f3 = run_figures(
        &t,
        Dim::Three,
        &[
            StageInfo::named(0, "preparation"),
            StageInfo::named(1, "shear"),
        ],
    )
    .unwrap();
    assert!(f3.iter().all(|f| f
        .series
        .iter()
        .all(|s| s.points.iter().all(|p| p.0.is_finite() && p.1.is_finite()))));
    assert_eq!(f3[0].x, "γoct (%)");
    let path = figs.iter().find(|f| f.name == "stress_path").unwrap();
    assert!(
        (path.series[0].points[1].0 - 40.0).abs() < 1e-9,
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

/// A cyclic stage's plots from a hand-made history: two cycles of ±1e-3 γ12 (e12 = ±5e-4) with
/// σ12 = G γ12, G = 10 MPa, and p falling linearly: the loops' points are (γ in %, τ in kPa) =
/// (100 γ, 1e-3 G γ) in one curve per cycle, the path's x is p in kPa, and the cycle count
/// reaches 2 at the end (the history has no `cycles` column: the strain's travel over 4
/// amplitudes a cycle).
#[test]
fn cyclic_plots_follow_the_stage_direction() {
    use conbal_stats::plot::Reversal;
    let cols = "stage,step,e11,e22,e33,e12,e13,e23,s11,s22,s33,s12,s13,s23,p,tau_oct,gamma_oct,ev,cn,cn_mech";
    let mut s = format!("{cols}\n");
    s.push_str("1,0,0,0,0,0,0,0,1e5,1e5,0,0,0,0,1e5,0,0,0,4,4\n");
    // Legs: 0 → +A → −A → +A → −A → 0, A = 1e-3 in γ12, 10 rows a quarter cycle.
    let targets = [1.0, -1.0, 1.0, -1.0, 0.0];
    let mut g = 0.0f64;
    let mut k = 0;
    for t in targets {
        let steps = if (t - g).abs() > 1.5 { 20 } else { 10 };
        let dg = (t - g) / steps as f64;
        for _ in 0..steps {
            g += dg;
            k += 1;
            let gamma = 1e-3 * g;
            let p = 1e5 - 100.0 * k as f64;
            s.push_str(&format!(
                "2,{k},0,0,0,{},0,0,{p},{p},0,{},0,0,{p},0,0,0,4,4\n",
                0.5 * gamma,
                1e7 * gamma
            ));
        }
    }
    let t = Table::parse(&s, "h.csv").unwrap();
    let mut cyc = StageInfo::named(2, "cycles");
    cyc.kind = "cyclic".into();
    cyc.direction = Some([0.0, 0.0, 0.0, 0.5, 0.0, 0.0]);
    cyc.reversal = Some(Reversal::Strain(1e-3));
    let figs = run_figures(&t, Dim::Two, &[StageInfo::named(1, "iso"), cyc]).unwrap();
    let loops = figs.iter().find(|f| f.name == "cyclic_loops").unwrap();
    // One curve per cycle, each in its own colour, joined end to start.
    assert_eq!(loops.series.len(), 2, "two cycles");
    assert_ne!(loops.series[0].colour, loops.series[1].colour);
    assert_eq!(
        loops.series[0].points.last(),
        loops.series[1].points.first()
    );
    let all = || loops.series.iter().flat_map(|s| s.points.iter());
    for p in all() {
        assert!(
            (p.1 - 1e-3 * 1e7 * p.0 / 100.0).abs() < 1e-9,
            "τ = G γ: {p:?}"
        );
    }
    let peak = all().fold(0.0f64, |m, p| m.max(p.0));
    assert!((peak - 0.1).abs() < 1e-12, "γa = 0.1 %: {peak}");
    assert!(loops.levels.is_empty(), "no ±τa for strain control");
    let path = figs.iter().find(|f| f.name == "cyclic_path").unwrap();
    let last = path.series.last().unwrap().points.last().unwrap();
    assert!((last.0 - (100.0 - 0.1 * k as f64)).abs() < 1e-9);
    let ru = figs.iter().find(|f| f.name == "cyclic_ru").unwrap();
    let (n_end, ru_end) = *ru.series[0].points.last().unwrap();
    assert!((n_end - 2.0).abs() < 1e-9, "two cycles: {n_end}");
    assert!((ru_end - 100.0 * k as f64 / 1e5).abs() < 1e-12);
    assert!(!figs.iter().any(|f| f.name.starts_with("triaxial")));
}
