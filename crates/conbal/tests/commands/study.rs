//! `conbal study` and `conbal calibrate`: a sweep run once and reused, failures recorded, bad
//! files refused; calibrations that recover the parameter a hidden run was made with.

use crate::common::*;
use std::path::Path;

/// study.csv as rows of (column → cell).
fn table(path: &Path) -> Vec<std::collections::HashMap<String, String>> {
    let text = read(path.to_path_buf());
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    lines
        .map(|l| {
            // The tests' cells hold no commas except a quoted error, which is last-but-some:
            // split respecting quotes.
            let mut cells = Vec::new();
            let (mut cur, mut quoted) = (String::new(), false);
            for ch in l.chars() {
                match ch {
                    '"' => quoted = !quoted,
                    ',' if !quoted => cells.push(std::mem::take(&mut cur)),
                    c => cur.push(c),
                }
            }
            cells.push(cur);
            header.iter().cloned().zip(cells).collect()
        })
        .collect()
}

fn study(args: &[&str]) -> std::process::Output {
    conbal()
        .arg("study")
        .arg("--quiet")
        .args(args)
        .output()
        .unwrap()
}

/// A 2 × 2 sweep: every point done, its run bit-identical to `conbal run` of its own
/// scenario.toml, its end mean stress the one it was consolidated to (the shear holds p: 1 %);
/// run again, every point is reused untouched; a new value runs only its points, and a value
/// the scenario refuses fails its points alone (exit 1, the message in study.csv).
#[test]
fn a_sweep_runs_once_reuses_its_points_and_records_failures() {
    let tmp = tempfile::tempdir().unwrap();
    let sweep = tmp.path().join("sweep.toml");
    std::fs::copy(here("study/base.toml"), tmp.path().join("base.toml")).unwrap();
    std::fs::copy(here("study/sweep.toml"), &sweep).unwrap();
    let out = tmp.path().join("s");
    let o = study(&[
        "--jobs",
        "2",
        "--out",
        out.to_str().unwrap(),
        sweep.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = table(&out.join("study.csv"));
    assert_eq!(rows.len(), 4);
    for r in &rows {
        assert_eq!(r["status"], "done", "{r:?}");
        let p0: f64 = r["stage.1.stress"].parse().unwrap();
        assert!([1e5, 1.5e5].contains(&p0), "{r:?}");
        let p: f64 = r["shear.end.p"].parse().unwrap();
        assert!((p / p0 - 1.0).abs() < 0.01, "{r:?}");
        assert!(r["material.friction"] == "0.2" || r["material.friction"] == "0.4");
        assert!(r["preparation.void_ratio"].parse::<f64>().unwrap() > 0.0);
    }
    // The first point against a plain run of its scenario: the same history, byte for byte.
    let first = out.join(&rows[0]["folder"]);
    let alone = tmp.path().join("alone");
    run_file(&alone, "1", &[], &first.join("scenario.toml"));
    assert_eq!(
        read(first.join("history.csv")),
        read(alone.join("history.csv"))
    );
    assert!(
        out.join("plots").read_dir().unwrap().count() >= 2,
        "no plots"
    );
    // Again: everything reused, nothing rewritten.
    let stamp = std::fs::metadata(first.join("history.csv"))
        .unwrap()
        .modified()
        .unwrap();
    let o = study(&["--out", out.to_str().unwrap(), sweep.to_str().unwrap()]);
    assert!(o.status.success());
    let again = table(&out.join("study.csv"));
    assert!(again.iter().all(|r| r["status"] == "reused"), "{again:?}");
    assert_eq!(
        std::fs::metadata(first.join("history.csv"))
            .unwrap()
            .modified()
            .unwrap(),
        stamp
    );
    // A new friction value (one good, one refused): two points run, two fail, four reused.
    let text = read(sweep.clone()).replace("[0.2, 0.4]", "[0.2, 0.4, 0.3, -0.1]");
    std::fs::write(&sweep, text).unwrap();
    let o = study(&[
        "--jobs",
        "2",
        "--out",
        out.to_str().unwrap(),
        sweep.to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let rows = table(&out.join("study.csv"));
    let count = |s: &str| rows.iter().filter(|r| r["status"] == s).count();
    assert_eq!(
        (count("reused"), count("done"), count("failed")),
        (4, 2, 2),
        "{rows:?}"
    );
    for r in rows.iter().filter(|r| r["status"] == "failed") {
        assert!(r["error"].contains("friction"), "{r:?}");
        assert_eq!(r["material.friction"], "-0.1");
    }
}

/// Every file in tests/bad-study is refused by `conbal study` (`study_*`) or `conbal calibrate`
/// (`cal_*`) with exit 2 and the message on its first line (`# expect: ...`), before anything
/// runs.
#[test]
fn bad_study_and_calibration_files_are_refused() {
    let mut n = 0;
    for e in std::fs::read_dir(here("bad-study")).unwrap() {
        let path = e.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let cmd = match name.split('_').next() {
            Some("study") => "study",
            Some("cal") => "calibrate",
            _ => continue,
        };
        let text = read(path.clone());
        let expect = text
            .lines()
            .next()
            .unwrap()
            .strip_prefix("# expect: ")
            .unwrap()
            .trim();
        let tmp = tempfile::tempdir().unwrap();
        let out = conbal()
            .args([cmd, "--quiet", "--out"])
            .arg(tmp.path().join("o"))
            .arg(&path)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr).replace(text.lines().next().unwrap(), "");
        assert_eq!(out.status.code(), Some(2), "{name}: {err}");
        assert!(
            err.contains(expect),
            "{name}: expected {expect:?} in {err:?}"
        );
        assert!(!err.contains("panicked"), "{name}: {err}");
        assert!(
            !tmp.path().join("o").join("points").exists(),
            "{name}: something ran"
        );
        assert!(
            !tmp.path()
                .join("o")
                .join("evaluations")
                .join("0001")
                .exists(),
            "{name}: something ran"
        );
        n += 1;
    }
    assert!(n >= 10, "only {n} bad files");
}

/// A laboratory-style curve from every row of stage 2 of the run in `dir`: `strain` (from the
/// history's column `from`), the stress ratio `stress` / p and the stage's volumetric strain.
fn lab_curve(dir: &Path, strain: &str, from: &str, stress: &str) -> String {
    let h = read(dir.join("history.csv"));
    let head: Vec<&str> = h.lines().next().unwrap().split(',').collect();
    let col = |c: &str| head.iter().position(|h| *h == c).unwrap();
    let mut lab = format!("{strain},stress_ratio,volumetric_strain\n");
    for l in h.lines().skip(1) {
        let v: Vec<f64> = l
            .split(',')
            .map(|x| x.parse().unwrap_or(f64::NAN))
            .collect();
        if v[col("stage")] == 2.0 {
            let ratio = v[col(stress)] / v[col("p")];
            lab.push_str(&format!(
                "{},{ratio},{}\n",
                v[col(from)],
                v[col("stage_ev")]
            ));
        }
    }
    lab
}

/// Runs the scenario `hidden`, makes the laboratory curve `curve` of it ([`lab_curve`]), and
/// calibrates `base` to it with the calibration file's `[parameters]` and what follows (`rest`)
/// on two jobs; returns the folder holding it all and the calibration's output folder.
fn fit_hidden(
    base: &str,
    hidden: &str,
    curve: (&str, &str, &str),
    rest: &str,
) -> (tempfile::TempDir, std::path::PathBuf) {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("base.toml"), base).unwrap();
    std::fs::write(tmp.path().join("hidden.toml"), hidden).unwrap();
    let run = tmp.path().join("hidden");
    run_file(&run, "2", &[], &tmp.path().join("hidden.toml"));
    let (strain, from, stress) = curve;
    std::fs::write(
        tmp.path().join("lab.csv"),
        lab_curve(&run, strain, from, stress),
    )
    .unwrap();
    let cal = tmp.path().join("cal.toml");
    let text = format!("version = 1\nscenario = \"base.toml\"\n[parameters]\n{rest}");
    std::fs::write(&cal, text).unwrap();
    let out = tmp.path().join("c");
    ok(conbal()
        .args(["calibrate", "--quiet", "--jobs", "2", "--out"])
        .arg(&out)
        .arg(&cal));
    (tmp, out)
}

/// calibration.csv's column `name` of the row marked best.
fn best(out: &Path, name: &str) -> f64 {
    let rows = table(&out.join("calibration.csv"));
    let b = rows
        .iter()
        .find(|r| r["best"] == "yes")
        .expect("a best row");
    b[name].parse().unwrap()
}

/// A hidden consolidation stress recovered from a scalar target: the end mean stress of a run
/// consolidated to 130 kPa (a servo-held value, so the misfit is smooth) is found within 1.5 %
/// in 12 evaluations between 50 and 300 kPa; the second call replays the search over the
/// finished evaluations and changes nothing.
#[test]
fn a_calibration_recovers_a_hidden_stress_and_replays() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::copy(here("study/base.toml"), tmp.path().join("base.toml")).unwrap();
    let hidden = tmp.path().join("hidden");
    let text = read(here("study/base.toml")).replace("\"100 kPa\"", "\"130 kPa\"");
    std::fs::write(tmp.path().join("hidden.toml"), text).unwrap();
    run_file(&hidden, "2", &[], &tmp.path().join("hidden.toml"));
    let h = read(hidden.join("history.csv"));
    let head: Vec<&str> = h.lines().next().unwrap().split(',').collect();
    let last: Vec<&str> = h.lines().last().unwrap().split(',').collect();
    let p = last[head.iter().position(|c| *c == "p").unwrap()];
    let cal = tmp.path().join("cal.toml");
    std::fs::write(
        &cal,
        format!(
            "version = 1\nscenario = \"base.toml\"\n[parameters]\n\"stage.1.stress\" = {{ min = \"50 kPa\", max = \"300 kPa\", scale = \"log\" }}\n\
             [target.values]\n\"shear.end.p\" = {p}\n[search]\nevaluations = 12\nseed = 3\n"
        ),
    )
    .unwrap();
    let out = tmp.path().join("c");
    ok(conbal()
        .args(["calibrate", "--quiet", "--jobs", "2", "--out"])
        .arg(&out)
        .arg(&cal));
    let got = best(&out, "stage.1.stress");
    assert!(
        (got / 130.0 - 1.0).abs() < 0.015,
        "recovered {got} kPa for 130"
    );
    assert_eq!(table(&out.join("calibration.csv")).len(), 12);
    assert!(read(out.join("best.toml")).contains("stress = \""));
    assert!(out
        .join("plots")
        .join("misfit--stage.1.stress.png")
        .exists());
    let before = read(out.join("calibration.csv"));
    ok(conbal()
        .args(["calibrate", "--quiet", "--out"])
        .arg(&out)
        .arg(&cal));
    let after = read(out.join("calibration.csv"));
    let strip = |t: &str| -> Vec<String> {
        // Status and seconds differ (reused, 0 s); the candidates and misfits do not.
        t.lines()
            .skip(1)
            .map(|l| {
                let c: Vec<&str> = l.split(',').collect();
                format!("{},{},{}", c[0], c[6], c[9])
            })
            .collect()
    };
    assert_eq!(strip(&before), strip(&after));
    assert!(
        after.lines().skip(1).all(|l| l.contains(",reused,")),
        "{after}"
    );
}

/// A hidden interparticle friction recovered from a laboratory-style curve (τ/p and εv against
/// γ every 0.05 % of the hidden run): μ = 0.35 within 0.1 (the 120-disc sample's scatter between
/// neighbouring frictions is about that) in 12 evaluations between 0.1 and 0.8.
#[test]
fn a_calibration_recovers_a_hidden_friction_from_a_curve() {
    let base = read(here("study/base.toml"));
    let hidden = base.replace(
        "preset = \"glass-beads\"",
        "preset = \"glass-beads\"\nfriction = 0.35",
    );
    let (_tmp, out) = fit_hidden(
        &base,
        &hidden,
        ("shear_strain", "stage_gamma", "tau_oct"),
        "\"material.friction\" = { min = 0.1, max = 0.8 }\n\
         [target]\ncurve = \"lab.csv\"\nstage = \"shear\"\n[search]\nevaluations = 12\nseed = 1\n",
    );
    let got = best(&out, "material.friction");
    assert!((got - 0.35).abs() < 0.1, "recovered μ = {got} for 0.35");
    for f in [
        "fit-stress_ratio.png",
        "fit-volumetric_strain.png",
        "misfit--material.friction.png",
    ] {
        assert!(out.join("plots").join(f).exists(), "{f}");
    }
    assert!(read(out.join("sensitivity.csv")).starts_with("parameter,best,misfit,below"));
}

/// The slow suite (`CONBAL_SLOW=1`): the rolling resistance of a 3D graded sand (400 spheres,
/// drained triaxial to 12 %) recovered from its own curve at μr = 0.3, within 0.05, in 14
/// evaluations between 0.05 and 0.6 (about 3 minutes on two cores).
#[test]
fn slow_a_calibration_recovers_the_rolling_resistance_of_a_sand() {
    if std::env::var_os("CONBAL_SLOW").is_none() {
        return;
    }
    let hidden = read(here("sand-small.toml"));
    let base = hidden.replace("rolling_resistance = 0.3", "rolling_resistance = 0.1");
    let (_tmp, out) = fit_hidden(
        &base,
        &hidden,
        ("axial_strain", "stage_e11", "q"),
        "\"contact.rolling_resistance\" = { min = 0.05, max = 0.6 }\n\
         [target]\ncurve = \"lab.csv\"\n[search]\nevaluations = 14\nseed = 1\n",
    );
    let got = best(&out, "contact.rolling_resistance");
    assert!((got - 0.3).abs() < 0.05, "recovered μr = {got} for 0.3");
}
