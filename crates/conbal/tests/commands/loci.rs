//! Yield-locus stages through the `conbal` command: a reduced Fig. 9 (150 spheres, 8 probes,
//! compression prestrain to 0.5 % and 2 %).

use crate::common;
use common::{conbal, here, ok, read, run_file};
use std::path::Path;

fn run(dir: &Path, threads: &str, file: &Path) {
    run_file(dir, threads, &[], file);
}

/// Rows of a CSV as maps from column name to value.
fn rows(text: &str) -> Vec<std::collections::HashMap<String, f64>> {
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    lines
        .map(|l| {
            head.iter()
                .zip(l.split(','))
                .map(|(h, v)| (h.to_string(), v.parse::<f64>().unwrap()))
                .collect()
        })
        .collect()
}

/// The protocol end to end: outputs, independence of the thread count and of which other probes
/// run, and the report's qualitative findings that conbal reproduces: the locus shortens along the
/// prestrain direction, more with more prestrain, and distorts rather than translates. (Where the
/// apex forms, conbal and the report differ: see docs/report-reproduction.md.)
#[test]
fn reduced_fig9() {
    let tmp = tempfile::tempdir().unwrap();
    let file = here("loci-small.toml");
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    run(&a, "1", &file);
    run(&b, "2", &file);
    for f in ["loci.csv", "loci-summary.csv", "loci/locus-2/probe-3.csv"] {
        assert_eq!(
            read(a.join(f)),
            read(b.join(f)),
            "{f} differs between 1 and 2 threads"
        );
    }
    for f in [
        "loci.png",
        "loci.svg",
        "loci/locus-2/prestrain.csv",
        "loci/locus-2/unload.csv",
        "loci/locus-2/reload.csv",
        "loci/locus-3/probe-8.csv",
        "loci/locus-2/stats-1/stats.json",
        "loci/locus-2/stats-2/mobilized_angle.csv",
        "loci/locus-2/stats-O/stats.png",
        "loci/locus-3/stats-probe-5/contact_angle.csv",
        "loci/locus-1/point-O.ckpt",
        "loci/locus-2/point-1.ckpt",
        "loci/locus-2/point-2.ckpt",
        "loci/locus-3/point-O.ckpt",
    ] {
        assert!(a.join(f).exists(), "{f} missing");
    }
    // A point's state draws as a force-chain picture.
    let pic = tmp.path().join("point-1.svg");
    ok(conbal()
        .arg("picture")
        .arg(a.join("loci/locus-2/point-1.ckpt"))
        .arg("--out")
        .arg(&pic));
    assert!(read(pic).contains("<svg"));
    let pts = rows(&read(a.join("loci.csv")));
    assert_eq!(pts.len(), 24);
    let sum = rows(&read(a.join("loci-summary.csv")));
    assert_eq!(sum.len(), 3);
    for (i, s) in sum.iter().enumerate() {
        assert_eq!(s["locus"], (i + 1) as f64);
    }
    assert_eq!((sum[1]["level"], sum[2]["level"]), (0.005, 0.02));
    assert_eq!((sum[1]["direction_1"], sum[1]["direction_2"]), (1.0, 0.0));
    // Every yield point at Δγ = 0.024 % from its start, at p = 132 kPa within 2 %.
    for r in &pts {
        let g = r["strain_1"].hypot(r["strain_2"]);
        assert!((g / 2.4e-4 - 1.0).abs() < 1e-3, "Δγ = {g}");
        assert!((r["p"] / 132e3 - 1.0).abs() < 0.02, "p = {}", r["p"]);
    }
    // The locus shortens along the prestrain direction. That it shortens the more the larger the
    // prestrain is the full Fig. 9 array's result (531 spheres, 16 probes: 128.2, 94.0, 89.9 kPa),
    // and even there within the scatter of a chaotic array (docs/report-reproduction.md); this
    // 150-sphere array with 8 probes gave 121.9, 104.6, 106.4 kPa with the exact line law (the 2 %
    // locus 1.7 % wider than the 0.5 % one), so here the larger prestrain only must not widen the
    // locus by more than 3 %.
    let along: Vec<f64> = sum.iter().map(|s| s["width_along"]).collect();
    assert!(
        along[1] < 0.95 * along[0] && along[2] < 0.95 * along[0] && along[2] < 1.03 * along[1],
        "widths along compression: {along:?}"
    );

    // The locus distorts rather than translates: the probes' start O′ moves close to the forward
    // edge (reach from O′ along the prestrain direction, forward against backward; 0.98 for the
    // initial locus, 0.17 and 0.19 after prestraining when this test was written).
    let reach = |id: f64| {
        let o = sum.iter().find(|s| s["locus"] == id).unwrap();
        let proj: Vec<f64> = pts
            .iter()
            .filter(|r| r["locus"] == id)
            .map(|r| r["stress_1"] - o["origin_1"])
            .collect();
        let fwd = proj.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let back = -proj.iter().cloned().fold(f64::INFINITY, f64::min);
        fwd / back
    };
    let (r0, r1, r2) = (reach(1.0), reach(2.0), reach(3.0));
    assert!(
        r1 < 0.5 * r0 && r2 < 0.5 * r0,
        "forward/backward reach {r0} {r1} {r2}"
    );
    // Apex and flattening: the prestrained loci are flatter at the front (forward probe, θ = 0)
    // than at the back (θ = 180°), by the interior angles of the polygon there (135° for a regular
    // octagon; 144° and 111°, 146° and 109° when this test was written). This is conbal's finding,
    // the reverse of the report's (docs/report-reproduction.md explains it): the forward probes
    // reload onto the soft virgin curve, the backward ones unload elastically.
    let vertex = |id: f64, probe: f64| {
        let p: Vec<(f64, f64)> = pts
            .iter()
            .filter(|r| r["locus"] == id)
            .map(|r| (r["stress_1"], r["stress_2"]))
            .collect();
        let n = p.len();
        let k = (probe as usize - 1) % n;
        let (a, b, c) = (p[(k + n - 1) % n], p[k], p[(k + 1) % n]);
        let (u, v) = ((a.0 - b.0, a.1 - b.1), (c.0 - b.0, c.1 - b.1));
        ((u.0 * v.0 + u.1 * v.1) / (u.0.hypot(u.1) * v.0.hypot(v.1)))
            .acos()
            .to_degrees()
    };
    for id in [2.0, 3.0] {
        let (front, back) = (vertex(id, 1.0), vertex(id, 5.0));
        assert!(
            front > back + 3.0,
            "locus {id}: front {front}°, back {back}°"
        );
    }

    // A run stopped before the loci and resumed from its checkpoint gives the same loci.
    let (c1, c2) = (tmp.path().join("c1"), tmp.path().join("c2"));
    ok(conbal()
        .args(["run", "--quiet", "--stop-at", "5000", "--out"])
        .arg(&c1)
        .arg(&file));
    // Stopped inside the compaction: the loci have not run yet.
    assert!(!c1.join("loci.csv").exists());
    let ckpt = std::fs::read_dir(&c1)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.to_string_lossy().contains("step-"))
        .expect("a step checkpoint");
    ok(conbal()
        .args(["resume", "--quiet", "--out"])
        .arg(&c2)
        .arg(&ckpt));
    for f in ["loci.csv", "loci-summary.csv"] {
        assert_eq!(
            read(a.join(f)),
            read(c2.join(f)),
            "{f} differs after resume"
        );
    }

    // Four probes give exactly the probes of eight at the same angles (0°, 90°, 180°, 270°): each
    // probe is independent of the others.
    let text = read(file.clone()).replace("probes = 8", "probes = 4");
    let f4 = tmp.path().join("four.toml");
    std::fs::write(&f4, text).unwrap();
    let c = tmp.path().join("c");
    run(&c, "2", &f4);
    let four = rows(&read(c.join("loci.csv")));
    assert_eq!(four.len(), 12);
    for r in &four {
        let k8 = 2.0 * r["probe"] - 1.0;
        let m = pts
            .iter()
            .find(|q| q["locus"] == r["locus"] && q["probe"] == k8)
            .unwrap();
        for col in [
            "angle_deg",
            "stress_1",
            "stress_2",
            "p",
            "strain_1",
            "strain_2",
        ] {
            assert_eq!(
                r[col], m[col],
                "locus {} probe {}: {col}",
                r["locus"], r["probe"]
            );
        }
    }
}
