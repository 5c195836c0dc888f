//! The `conbal` command: bad input, determinism across thread counts, checkpoint + resume.

use std::path::Path;

use crate::common;
use common::{conbal, here, ok, read, run_file};

/// The message a bad file must produce: its first line, `# expect: ...`.
fn expected_message(text: &str) -> &str {
    text.lines()
        .next()
        .unwrap()
        .strip_prefix("# expect: ")
        .expect("first line gives the message")
        .trim()
}

/// `conbal ARGS [--out TMP/o] FILE` fails with exit code 2 and the file's expected message,
/// without a panic and without writing `product` (e.g. `history.csv`) into the output folder.
fn assert_rejected(args: &[&str], with_out: bool, path: &Path, product: &str) {
    let text = std::fs::read_to_string(path).unwrap();
    let expect = expected_message(&text);
    let tmp = tempfile::tempdir().unwrap();
    let mut cmd = conbal();
    cmd.args(args);
    if with_out {
        cmd.arg("--out").arg(tmp.path().join("o"));
    }
    let out = cmd.arg(path).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{}: {err}", path.display());
    // A parser error at line 1 would quote the `# expect` line itself: not a match.
    let err = err.replace(text.lines().next().unwrap(), "");
    assert!(
        err.contains(expect),
        "{}: expected {expect:?} in {err:?}",
        path.display()
    );
    assert!(!err.contains("panicked"), "{}: {err}", path.display());
    assert!(
        !tmp.path().join("o").join(product).exists(),
        "nothing runs on bad input"
    );
}

/// The data rows of a history after `step`.
fn rows_after(history: &str, step: u64) -> Vec<String> {
    history
        .lines()
        .skip(1)
        .filter(|l| l.split(',').nth(1).unwrap().parse::<u64>().unwrap() > step)
        .map(String::from)
        .collect()
}

/// Every file in tests/bad is rejected by `conbal check` and `conbal run` with exit code 2 and the
/// message on its first line (`# expect: ...`), without a panic.
#[test]
fn bad_scenarios_are_rejected_with_their_message() {
    let mut n = 0;
    for entry in std::fs::read_dir(here("bad")).unwrap() {
        let path = entry.unwrap().path();
        assert_rejected(&["check"], false, &path, "history.csv");
        assert_rejected(&["run", "--quiet"], true, &path, "history.csv");
        n += 1;
    }
    assert!(n >= 15);
    let out = conbal()
        .args(["check", "no/such/file.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let out = conbal()
        .args(["resume", "no/such/file.ckpt"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}

/// `conbal bench` rejects options it cannot measure with, before it builds anything: exit code 2
/// and a message naming the option.
#[test]
fn bench_options_are_checked() {
    for (args, expect) in [
        (&["--steps", "0"][..], "--steps 0"),
        (&["--repeat", "0"], "--repeat 0"),
        (&["--threads", "1,0"], "--threads"),
        (&["--particles", "1"], "--particles 1"),
        (&["--law", "linear"], "--law \"linear\""),
        (&["--skin=-1"], "--skin -1"),
        (
            &["--law", "mindlin-deresiewicz", "--cells", "7"],
            "--cells 7",
        ),
        (&["--cells", "32"], "--cells 32"),
        (&["--no-sliding-pairs"], "--no-sliding-pairs"),
        (&["--tile", "0"], "--tile 0"),
        (&["--particles", "1000003"], "--particles 1000003"),
    ] {
        let out = conbal().arg("bench").args(args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains(expect),
            "{args:?}: expected {expect:?} in {err:?}"
        );
        assert!(
            !err.contains("panicked") && !err.contains("compacting"),
            "{args:?}: {err}"
        );
    }
}

fn run(dir: &Path, threads: &str, extra: &[&str]) {
    run_file(dir, threads, extra, &here("tiny.toml"));
}

/// tiny.toml edited by `edit` (which must change it): 1 and 2 threads, and checkpoint +
/// resume, give identical rows; returns the history.
fn determinism_and_resume_of(edit: impl Fn(&str) -> String) -> String {
    let tmp = tempfile::tempdir().unwrap();
    let base = std::fs::read_to_string(here("tiny.toml")).unwrap();
    let text = edit(&base);
    assert_ne!(text, base);
    let file = tmp.path().join("tiny-edited.toml");
    std::fs::write(&file, text).unwrap();
    let (a, b, c, d) = (
        tmp.path().join("a"),
        tmp.path().join("b"),
        tmp.path().join("c"),
        tmp.path().join("d"),
    );
    run_file(&a, "1", &[], &file);
    run_file(&b, "2", &[], &file);
    let ha = std::fs::read_to_string(a.join("history.csv")).unwrap();
    let hb = std::fs::read_to_string(b.join("history.csv")).unwrap();
    assert!(ha.lines().count() > 20);
    assert_eq!(ha, hb, "history differs between 1 and 2 threads");
    run_file(&c, "2", &["--stop-at", "3000"], &file);
    ok(conbal()
        .args(["resume", "--quiet", "--threads", "1", "--out"])
        .arg(&d)
        .arg(c.join("step-3000.ckpt")));
    let hd = std::fs::read_to_string(d.join("history.csv")).unwrap();
    let (la, ld) = (rows_after(&ha, 3000), rows_after(&hd, 3000));
    assert!(!la.is_empty());
    assert_eq!(la, ld, "resumed rows differ");
    ha
}

/// The same with `mindlin-deresiewicz`, whose histories (cells, lazy prefix) live in the
/// checkpoint.
#[test]
fn determinism_and_resume_mindlin_deresiewicz() {
    determinism_and_resume_of(|t| {
        t.replace("law = \"hertz-mindlin\"", "law = \"mindlin-deresiewicz\"")
    });
}

/// The same with rolling resistance and a rolling dashpot on `mindlin-deresiewicz`: the
/// moments live in the pair histories through rebuilds and the checkpoint, and do work
/// (`d_rolling` grows).
#[test]
fn determinism_and_resume_with_rolling_resistance() {
    let h = determinism_and_resume_of(|t| {
        t.replace(
            "law = \"hertz-mindlin\"",
            "law = \"mindlin-deresiewicz\"\nrolling_resistance = 0.2\nrolling_damping = 0.1",
        )
    });
    let header: Vec<&str> = h.lines().next().unwrap().split(',').collect();
    let k = header.iter().position(|c| *c == "d_rolling").unwrap();
    let last: f64 = h
        .lines()
        .last()
        .unwrap()
        .split(',')
        .nth(k)
        .unwrap()
        .parse()
        .unwrap();
    assert!(last > 0.0, "no rolling slip: d_rolling = {last}");
}

/// 1 and 2 threads give bit-identical history.csv; checkpoint + resume equals the uninterrupted run.
#[test]
fn determinism_and_resume() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        tmp.path().join("a"),
        tmp.path().join("b"),
        tmp.path().join("c"),
    );
    run(&a, "1", &[]);
    run(&b, "2", &[]);
    let ha = std::fs::read_to_string(a.join("history.csv")).unwrap();
    let hb = std::fs::read_to_string(b.join("history.csv")).unwrap();
    assert!(ha.lines().count() > 20);
    assert_eq!(ha, hb, "history differs between 1 and 2 threads");
    for f in [
        "summary.json",
        "stage-1-isotropic.ckpt",
        "stage-2-shear.ckpt",
    ] {
        assert!(a.join(f).exists(), "{f} missing");
    }
    // Statistics of the final state.
    let st = tmp.path().join("st");
    ok(conbal()
        .arg("stats")
        .arg(a.join("stage-2-shear.ckpt"))
        .arg("--out")
        .arg(&st));
    let sj: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(st.join("stats.json")).unwrap()).unwrap();
    for k in [
        "contacts",
        "cn",
        "cn_mech",
        "fabric",
        "contact_angle",
        "mobilized",
        "normal_force",
    ] {
        assert!(sj.get(k).is_some(), "stats.json lacks {k}");
    }
    for f in [
        "contact_angle.csv",
        "mobilized_angle.csv",
        "normal_force.csv",
        "coordination.csv",
    ] {
        assert!(st.join(f).exists(), "{f} missing");
    }
    // Force-chain pictures; a wrong extension is bad input.
    for name in ["chains.svg", "chains.png"] {
        ok(conbal()
            .arg("picture")
            .arg(a.join("stage-2-shear.ckpt"))
            .arg("--out")
            .arg(st.join(name)));
        assert!(std::fs::metadata(st.join(name)).unwrap().len() > 1000);
    }
    let out = conbal()
        .arg("picture")
        .arg(a.join("stage-2-shear.ckpt"))
        .arg("--out")
        .arg(st.join("chains.jpg"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("must end in .svg or .png"));
    // Plots of the run.
    ok(conbal().arg("plot").arg(&a));
    for f in [
        "tau_gamma",
        "ev_gamma",
        "stress_path",
        "p_gamma",
        "cn_gamma",
    ] {
        for ext in ["png", "svg"] {
            assert!(
                a.join("plots").join(format!("{f}.{ext}")).exists(),
                "{f}.{ext}"
            );
        }
    }
    let out = conbal().arg("plot").arg(tmp.path()).output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(2),
        "a folder without outputs is bad input"
    );
    // The run report: self-contained, with the plots and the state of each stage.
    ok(conbal().arg("report").arg(&a));
    let html = std::fs::read_to_string(a.join("report.html")).unwrap();
    assert!(
        html.matches("<svg").count() >= 5 + 2 * 3,
        "plots, pictures and statistics"
    );
    for s in ["End of stage 0", "End of stage 2", "Summary", "Scenario"] {
        assert!(html.contains(s), "report lacks {s}");
    }
    assert!(
        !html.contains("src=\"report-files"),
        "nothing outside the file"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("summary.json")).unwrap()).unwrap();
    for k in [
        "particles",
        "contacts",
        "porosity",
        "p",
        "cn",
        "steps",
        "time_step",
        "wall_seconds",
    ] {
        assert!(summary.get(k).is_some(), "summary lacks {k}");
    }
    // The engine's own cost: every step of this fresh run, within its wall time.
    let st = &summary["stepping"];
    assert_eq!(st["steps"], summary["steps"]);
    let (secs, wall) = (
        st["seconds"].as_f64().unwrap(),
        summary["wall_seconds"].as_f64().unwrap(),
    );
    assert!(secs > 0.0 && secs <= wall, "stepping {secs} s of {wall} s");
    let cs = st["contact_steps"].as_f64().unwrap();
    let us = st["us_per_contact_step"].as_f64().unwrap();
    assert!(cs > 0.0 && ((us * cs / 1e6) / secs - 1.0).abs() < 1e-9);

    // Interrupted at step 3000 (mid-compaction), resumed from its checkpoint into another folder.
    run(&c, "2", &["--stop-at", "3000"]);
    let ck = c.join("step-3000.ckpt");
    assert!(ck.exists());
    let d = tmp.path().join("d");
    ok(conbal()
        .args(["resume", "--quiet", "--threads", "1", "--out"])
        .arg(&d)
        .arg(&ck));
    // The new folder holds the whole history: the rows before the checkpoint from its own
    // folder, then the resumed ones, which equal the uninterrupted run's.
    let hd = std::fs::read_to_string(d.join("history.csv")).unwrap();
    assert_eq!(
        hd, ha,
        "the resumed folder's history differs from the uninterrupted run's"
    );
    assert!(!rows_after(&ha, 3000).is_empty());

    // Resume in place: the folder's history is kept up to the checkpoint and continued.
    ok(conbal().args(["resume", "--quiet"]).arg(&ck));
    let hc = std::fs::read_to_string(c.join("history.csv")).unwrap();
    assert_eq!(hc, ha);
}

/// Every file in tests/bad-contact is rejected by `conbal contact` with exit code 2 and the
/// message on its first line; the shipped laboratory example runs and writes the exact columns.
#[test]
fn contact_laboratory_files() {
    let mut n = 0;
    for entry in std::fs::read_dir(here("bad-contact")).unwrap() {
        assert_rejected(&["contact"], true, &entry.unwrap().path(), "contact.csv");
        n += 1;
    }
    assert!(n >= 10);
    let tmp = tempfile::tempdir().unwrap();
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenarios/contact-cycle.toml");
    ok(conbal()
        .arg("contact")
        .arg(&example)
        .arg("--out")
        .arg(tmp.path()));
    let csv = std::fs::read_to_string(tmp.path().join("contact.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "segment,increment,overlap,disp_t1,disp_t2,fn,ft1,ft2,dissipated,roll1,roll2,mr1,mr2,twist,mt"
    );
    assert_eq!(lines.count(), 7100);
    ok(conbal().arg("plot").arg(tmp.path()));
    assert!(tmp.path().join("plots/t_delta.png").exists());
    assert!(tmp.path().join("plots/t_n.svg").exists());
}

/// `sliding_pairs` reaches the law: a laboratory path that slides 3 µm along t1 and then turns to
/// slide 3 µm along t2 gives other forces with the grid of pairs (default) than without, by less
/// than 5e-4 of μN (the pairs' error measured in docs/contact-law.md is 2.2e-4), and both keep |T| ≤ μN.
#[test]
fn sliding_pairs_option_reaches_the_law() {
    let tmp = tempfile::tempdir().unwrap();
    let lab = |extra: &str, name: &str| -> Vec<[f64; 3]> {
        let text = format!(
            r#"version = 1
law = "mindlin-deresiewicz"
friction = 0.32
{extra}
[sphere1]
radius = "1 mm"
shear_modulus = "30 GPa"
poisson_ratio = 0.15
[[segment]]
increments = 5
normal = {{ force = "1 N" }}
tangential = {{ force = ["0 N", "0 N"] }}
[[segment]]
increments = 300
normal = {{ force = "1 N" }}
tangential = {{ displacement = ["3 um", "0 um"] }}
[[segment]]
increments = 300
normal = {{ force = "1 N" }}
tangential = {{ displacement = ["3 um", "3 um"] }}
"#
        );
        let file = tmp.path().join(format!("{name}.toml"));
        std::fs::write(&file, text).unwrap();
        let out = tmp.path().join(name);
        ok(conbal().arg("contact").arg(&file).arg("--out").arg(&out));
        let csv = std::fs::read_to_string(out.join("contact.csv")).unwrap();
        csv.lines()
            .skip(1)
            .map(|l| {
                let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
                [v[5], v[6], v[7]]
            })
            .collect()
    };
    let (pairs, fine) = (lab("", "pairs"), lab("sliding_pairs = false", "fine"));
    assert_eq!(pairs.len(), fine.len());
    let mut most = 0.0f64;
    for (p, f) in pairs.iter().zip(&fine) {
        for r in [p, f] {
            assert!(r[1].hypot(r[2]) <= 0.32 * r[0] * (1.0 + 1e-12));
        }
        most = most.max((p[1] - f[1]).hypot(p[2] - f[2]) / (0.32 * f[0]));
    }
    assert!(most > 0.0, "the option changed nothing");
    assert!(most < 5e-4, "pairs and fine grid differ by {most:e} of μN");
}

/// `output.stats = true` writes the statistics of the final state of every stage;
/// `output.vtk = true` a VTK pair per checkpoint and `vtk/run.pvd`.
#[test]
fn statistics_at_every_stage_end() {
    let tmp = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(here("tiny.toml"))
        .unwrap()
        .replace("every = 50", "every = 50\nstats = true\nvtk = true");
    let file = tmp.path().join("tiny-stats.toml");
    std::fs::write(&file, text).unwrap();
    let a = tmp.path().join("a");
    run_file(&a, "2", &[], &file);
    for d in [
        "stats-stage-0-preparation",
        "stats-stage-1-isotropic",
        "stats-stage-2-shear",
    ] {
        for f in ["stats.json", "stats.png", "contact_angle.csv"] {
            assert!(a.join(d).join(f).exists(), "{d}/{f}");
        }
    }
    let pvd = std::fs::read_to_string(a.join("vtk/run.pvd")).unwrap();
    assert_eq!(
        pvd.matches("<DataSet").count(),
        6,
        "three states, two parts each"
    );
    assert!(a.join("vtk/stage-2-shear-contacts.vtp").exists());
}

/// A damaged checkpoint is refused with exit code 2 and a message, never a panic, never a run:
/// bytes flipped anywhere (header, length, checksum, contents) and truncations, read by
/// `resume`, `stats` and `picture`. The undamaged file resumes.
#[test]
fn damaged_checkpoints_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let a = tmp.path().join("a");
    ok(conbal()
        .args(["run", "--quiet", "--threads", "1", "--out"])
        .arg(&a)
        .arg(here("tiny.toml")));
    let good = std::fs::read(a.join("stage-1-isotropic.ckpt")).unwrap();
    let bad = tmp.path().join("bad.ckpt");
    let mut seed = 17u64;
    let mut offsets: Vec<usize> = (0..24).collect();
    for _ in 0..40 {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        offsets.push((seed >> 33) as usize % good.len());
    }
    let mut cases: Vec<Vec<u8>> = offsets
        .iter()
        .map(|&o| {
            let mut d = good.clone();
            d[o] ^= 0x5a;
            d
        })
        .collect();
    for cut in [0, 7, 12, 23, good.len() / 2, good.len() - 1] {
        cases.push(good[..cut].to_vec());
    }
    let mut longer = good.clone();
    longer.push(0);
    cases.push(longer);
    for (k, d) in cases.iter().enumerate() {
        std::fs::write(&bad, d).unwrap();
        let args: &[&str] = match k % 3 {
            0 => &["resume", "--quiet"],
            1 => &["stats"],
            _ => &["picture"],
        };
        let mut cmd = conbal();
        cmd.args(args).arg(&bad).arg("--out");
        cmd.arg(tmp.path().join(if k % 3 == 2 { "p.svg" } else { "o" }));
        let out = cmd.output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "case {k}: {err}");
        assert!(err.contains("not a usable checkpoint"), "case {k}: {err}");
        assert!(!err.contains("panicked"), "case {k}: {err}");
        assert!(
            !tmp.path().join("o").join("history.csv").exists(),
            "case {k} ran"
        );
    }
    std::fs::write(&bad, &good).unwrap();
    ok(conbal()
        .args(["resume", "--quiet", "--out"])
        .arg(tmp.path().join("r"))
        .arg(&bad));
}

/// A run never mixes its files with an earlier run's: into a folder that holds one, `conbal run`
/// stops with exit code 2 naming `--force` and `conbal resume`, and writes nothing; with
/// `--force` the earlier run's files are removed first (a file of the user's stays).
#[test]
fn an_earlier_run_is_not_overwritten() {
    let tmp = tempfile::tempdir().unwrap();
    let a = tmp.path().join("a");
    ok(conbal()
        .args([
            "run",
            "--quiet",
            "--threads",
            "1",
            "--stop-at",
            "120",
            "--out",
        ])
        .arg(&a)
        .arg(here("tiny.toml")));
    assert!(a.join("step-120.ckpt").exists());
    let before = std::fs::read(a.join("history.csv")).unwrap();
    std::fs::write(a.join("notes.txt"), "mine").unwrap();
    let out = conbal()
        .args(["run", "--quiet", "--out"])
        .arg(&a)
        .arg(here("tiny.toml"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("holds an earlier run"), "{err}");
    assert!(
        err.contains("--force") && err.contains("conbal resume"),
        "{err}"
    );
    assert!(
        err.contains("step-120.ckpt"),
        "names the checkpoint to resume: {err}"
    );
    assert_eq!(std::fs::read(a.join("history.csv")).unwrap(), before);
    ok(conbal()
        .args(["run", "--quiet", "--threads", "1", "--force", "--out"])
        .arg(&a)
        .arg(here("tiny.toml")));
    assert!(
        !a.join("step-120.ckpt").exists(),
        "the earlier run's checkpoint is gone"
    );
    assert!(a.join("summary.json").exists());
    assert_eq!(
        std::fs::read_to_string(a.join("notes.txt")).unwrap(),
        "mine"
    );
}

/// The stage columns of `history.csv` against the other columns: strains since the start of the
/// row's stage (the row that closes a stage measured from that stage's start), q = σ11 − σ22
/// (2D), and ru = 1 − p / p0 near zero on a drained shear at constant p.
#[test]
fn history_stage_columns() {
    let tmp = tempfile::tempdir().unwrap();
    let a = tmp.path().join("a");
    run_file(&a, "1", &[], &here("tiny.toml"));
    let (names, rows) = history(&a);
    let col = |n: &str| names.iter().position(|c| c == n).unwrap();
    let (st, e11, e22, s11, s22, p) = (
        col("stage"),
        col("e11"),
        col("e22"),
        col("s11"),
        col("s22"),
        col("p"),
    );
    for stage in [1.0, 2.0] {
        let first = rows.iter().position(|r| r[st] == stage).unwrap();
        let start = &rows[first - 1]; // the row that closed the stage before: this stage's start
        for r in rows.iter().filter(|r| r[st] == stage) {
            for (c, s) in [(e11, "stage_e11"), (e22, "stage_e22")] {
                let want = r[c] - start[c];
                assert!(
                    (r[col(s)] - want).abs() <= 1e-15 + 1e-12 * want.abs(),
                    "{s}: {} vs {want}",
                    r[col(s)]
                );
            }
            let ev = r[col("stage_e11")] + r[col("stage_e22")];
            assert!((r[col("stage_ev")] - ev).abs() <= 1e-15);
            assert!((r[col("q")] - (r[s11] - r[s22])).abs() <= 1e-9 * r[s11].abs());
            let ru = 1.0 - r[p] / start[p];
            assert!(
                (r[col("ru")] - ru).abs() <= 1e-9,
                "ru {} vs {ru}",
                r[col("ru")]
            );
            if stage == 2.0 {
                assert!(
                    r[col("ru")].abs() < 0.01,
                    "a drained shear holds p: ru = {}",
                    r[col("ru")]
                );
            }
        }
    }
}

/// `conbal resume CKPT --out B` into a folder that holds another run stops with exit 2 and leaves
/// that run as it was; into an empty folder it resumes and writes the checkpoint's scenario.
#[test]
fn resume_does_not_mix_two_runs() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b, c) = (
        tmp.path().join("a"),
        tmp.path().join("b"),
        tmp.path().join("c"),
    );
    let stop = ["--stop-at", "120"];
    run_file(&a, "1", &stop, &here("tiny.toml"));
    let other = read(here("tiny.toml")).replace("seed = 9", "seed = 10");
    let other_file = tmp.path().join("other.toml");
    std::fs::write(&other_file, other).unwrap();
    run_file(&b, "1", &stop, &other_file);
    let before = std::fs::read(b.join("history.csv")).unwrap();
    let out = conbal()
        .args(["resume", "--quiet", "--out"])
        .arg(&b)
        .arg(a.join("step-120.ckpt"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("holds another run"), "{err}");
    assert_eq!(std::fs::read(b.join("history.csv")).unwrap(), before);
    ok(conbal()
        .args(["resume", "--quiet", "--threads", "1", "--out"])
        .arg(&c)
        .arg(a.join("step-120.ckpt")));
    assert_eq!(read(c.join("scenario.toml")), read(here("tiny.toml")));
    assert!(c.join("summary.json").exists());
    // Its own folder, and a folder of the same run, are accepted.
    ok(conbal()
        .args(["resume", "--quiet", "--threads", "1"])
        .arg(a.join("step-120.ckpt")));
}

/// Runs `conbal run interrupt.toml` into `dir`, sends `signal` once the shear stage is under way,
/// and returns the exit code.
#[cfg(unix)]
fn interrupted_run(dir: &Path, signal: i32) -> Option<i32> {
    let mut child = conbal()
        .args(["run", "--quiet", "--threads", "2", "--out"])
        .arg(dir)
        .arg(here("interrupt.toml"))
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    loop {
        let h = std::fs::read_to_string(dir.join("history.csv")).unwrap_or_default();
        if h.lines().filter(|l| l.starts_with("2,")).count() > 20 {
            break;
        }
        assert!(
            t0.elapsed().as_secs() < 120,
            "the shear stage never started"
        );
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    common::signal(&child, signal);
    child.wait().unwrap().code()
}

/// SIGINT and SIGTERM end the current step: `interrupted.ckpt` and `summary.json` (the stage
/// ended by "Interrupted") are written, the exit code is 130 / 143, and resuming from
/// `interrupted.ckpt` gives the uninterrupted run's history.csv byte for byte.
#[cfg(unix)]
#[test]
fn interrupts_leave_a_resumable_state() {
    let tmp = tempfile::tempdir().unwrap();
    let whole = tmp.path().join("whole");
    run_file(&whole, "1", &[], &here("interrupt.toml"));
    for (signal, code) in [(common::SIGINT, 130), (common::SIGTERM, 143)] {
        let dir = tmp.path().join(format!("sig{signal}"));
        assert_eq!(interrupted_run(&dir, signal), Some(code));
        let ck = common::assert_interrupted(&dir, &format!("signal {signal}"));
        ok(conbal()
            .args(["resume", "--quiet", "--threads", "1"])
            .arg(&ck));
        assert_eq!(
            std::fs::read_to_string(dir.join("history.csv")).unwrap(),
            std::fs::read_to_string(whole.join("history.csv")).unwrap(),
            "signal {signal}: the resumed history differs from the uninterrupted one"
        );
    }
}

/// The columns of a history.csv by name, and its rows.
fn history(dir: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = read(dir.join("history.csv"));
    let mut lines = text.lines();
    let names = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    (names, rows)
}

/// `lateral = "constant"`, `axial_strain`: the cell pressure σ22 = σ33 stays at its stage-start
/// value (within 0.5 %, the servo's band on 200 spheres), so the stress path rises with slope
/// dp/dq = 1/3 (the closed form of a conventional test: p = σ3 + q/3), and the stage ends when
/// ε11 since its start reaches 0.5 % (within one step's increment).
#[test]
fn conventional_triaxial_holds_the_cell_pressure() {
    let tmp = tempfile::tempdir().unwrap();
    let a = tmp.path().join("a");
    run_file(&a, "1", &[], &here("triaxial-conventional.toml"));
    let (names, rows) = history(&a);
    let col = |n: &str| names.iter().position(|c| c == n).unwrap();
    let first = rows.iter().position(|r| r[col("stage")] == 2.0).unwrap();
    let start = rows[first - 1].clone();
    let stage: Vec<&Vec<f64>> = rows.iter().filter(|r| r[col("stage")] == 2.0).collect();
    for r in &stage {
        for s in ["s22", "s33"] {
            let rel = r[col(s)] / start[col(s)] - 1.0;
            assert!(
                rel.abs() < 5e-3,
                "{s} moved by {rel} at step {}",
                r[col("step")]
            );
        }
        let q = r[col("q")];
        if q > 0.2 * start[col("p")] {
            let slope = (r[col("p")] - start[col("p")]) / q;
            assert!((slope - 1.0 / 3.0).abs() < 0.01, "dp/dq = {slope}");
        }
    }
    let end = stage.last().unwrap()[col("stage_e11")];
    assert!((0.005..0.00502).contains(&end), "ended at ε11 = {end}");
    let summary = read(a.join("summary.json"));
    assert!(summary.contains("\"StrainTarget\""));
}

/// A stiffness and a dynamic-properties stage write their files with the documented columns; the
/// smallest amplitude's secant modulus (Gmax) and the probes' C66 are two measures of the same
/// elastic shear stiffness and agree within 5 % (a 120-sphere packing: the cycles run at constant
/// p, the probes in a fixed cell); G/Gmax falls and D rises with the amplitude; the main run is
/// not changed by either stage (the strain after them is the isotropic stage's).
#[test]
fn dynamic_properties_and_stiffness_outputs() {
    let tmp = tempfile::tempdir().unwrap();
    let a = tmp.path().join("a");
    run_file(&a, "2", &[], &here("dynamic-small.toml"));
    let (names, rows) = {
        let text = read(a.join("dynamic_properties.csv"));
        let mut lines = text.lines();
        let names: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
        let rows: Vec<Vec<f64>> = lines
            .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
            .collect();
        (names, rows)
    };
    assert_eq!(
        names.join(","),
        "amplitude,secant_modulus,g_over_gmax,damping_ratio,damping_ratio_friction,\
         damping_ratio_numerical,volumetric_strain,pore_pressure_ratio,cycles"
    );
    assert_eq!(rows.len(), 3);
    assert_eq!(rows[2][0], 1e-3);
    for w in rows.windows(2) {
        assert!(w[1][2] < w[0][2], "G/Gmax must fall: {w:?}");
        assert!(w[1][3] > w[0][3], "D must rise: {w:?}");
    }
    for r in &rows {
        assert!(
            (r[3] - r[4] - r[5]).abs() <= 1e-12 + 1e-9 * r[3],
            "split of D"
        );
    }
    let json: serde_json::Value =
        serde_json::from_str(&read(a.join("dynamic_properties.json"))).unwrap();
    assert_eq!(json["gmax"].as_f64().unwrap(), rows[0][1]);
    assert!(a.join("dynamic_loops.csv").exists());
    assert!(a.join("plots/dynamic_properties.png").exists());
    // `conbal plot` redraws it from the CSV.
    std::fs::remove_file(a.join("plots/dynamic_properties.png")).unwrap();
    ok(conbal().arg("plot").arg(&a));
    assert!(a.join("plots/dynamic_properties.png").exists());
    let stiff = read(a.join("stiffness.csv"));
    assert_eq!(stiff.lines().next().unwrap(), "component,e11,e22,e12");
    let sj: serde_json::Value = serde_json::from_str(&read(a.join("stiffness.json"))).unwrap();
    let c66 = sj["matrix"][2][2].as_f64().unwrap();
    let rel = rows[0][1] / c66 - 1.0;
    assert!(rel.abs() < 0.05, "Gmax {} against C66 {c66}", rows[0][1]);
    let (hn, hr) = history(&a);
    let col = |n: &str| hn.iter().position(|c| c == n).unwrap();
    let iso = hr.iter().rfind(|r| r[col("stage")] == 1.0).unwrap();
    let last = hr.last().unwrap();
    for c in ["e11", "e22", "e12"] {
        assert_eq!(
            iso[col(c)],
            last[col(c)],
            "{c} changed by an experiment stage"
        );
    }
}

/// `packing.tile` repeats an imported packing: `packing-initial.csv` holds copy (a, b) of the disc
/// labelled l as label l + N (a + 3 b), at its position plus a H1 + b H2 of the original cell,
/// in a cell whose vectors are 3 and 2 times the original's (values read from packing-4.csv).
#[test]
fn tiled_packing_file() {
    let tmp = tempfile::tempdir().unwrap();
    let a = tmp.path().join("a");
    run_file(&a, "1", &[], &here("tile-small.toml"));
    let nums = |text: &str| -> Vec<Vec<f64>> {
        text.lines()
            .filter(|l| !l.starts_with('#'))
            .map(|l| l.split(',').map(|v| v.trim().parse().unwrap()).collect())
            .collect()
    };
    let base = nums(&read(here("packing-4.csv")));
    let tiled = nums(&read(a.join("packing-initial.csv")));
    assert_eq!(tiled.len(), 3 + 6 * 4);
    assert_eq!(tiled[0], vec![6.0e-3, 0.0, 0.0]);
    assert_eq!(tiled[1], vec![0.0, 4.0e-3, 0.0]);
    for b in 0..2 {
        for a in 0..3 {
            for l in 0..4 {
                let (o, t) = (&base[3 + l], &tiled[3 + l + 4 * (a + 3 * b)]);
                let want = [
                    o[0] + 2.0e-3 * a as f64,
                    o[1] + 2.0e-3 * b as f64,
                    0.0,
                    o[3],
                ];
                for c in 0..4 {
                    assert!(
                        (t[c] - want[c]).abs() < 1e-15,
                        "copy ({a}, {b}) of {l}: {t:?}"
                    );
                }
            }
        }
    }
}
