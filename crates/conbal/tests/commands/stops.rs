//! A signal stops every stage type promptly: the experiment stages (dynamic properties,
//! stiffness, yield loci), which run on copies of the state, as well as the stepped ones (a
//! cyclic stage here; shear in `cli.rs`). Each run is signalled once its stage is under way; it
//! must exit with 130 / 143 within two seconds, leave `interrupted.ckpt`, and resuming from it
//! must give the outputs of the run that was never stopped, byte for byte.

use std::path::Path;
use std::time::{Duration, Instant};

use crate::common;
use common::{conbal, ok, read, run_file};

/// The 2D packing of 120 spheres at 100 kPa every case starts from, then `stage`.
fn scenario(name: &str, stage: &str) -> String {
    format!(
        r#"version = 1
name = "{name}"
dimension = 2
seed = 9
[material]
preset = "glass-beads"
[contact]
law = "hertz-mindlin"
[packing]
count = 120
radii = ["0.5 mm", "0.75 mm"]
fractions = [0.5, 0.5]
compaction_friction = 0.1
[output]
every = 50
[[stage]]
type = "isotropic"
stress = "100 kPa"
[[stage]]
{stage}
"#
    )
}

/// Starts the run of `file` into `dir`, sends `signal` half a second after the stage after the
/// isotropic one started (its checkpoint written), and returns the exit code and the time the
/// run took to stop.
fn signalled(dir: &Path, file: &Path, signal: i32) -> (Option<i32>, Duration) {
    let mut child = conbal()
        .args(["run", "--quiet", "--threads", "2", "--out"])
        .arg(dir)
        .arg(file)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let checkpoints = || {
        std::fs::read_dir(dir)
            .map(|d| {
                d.flatten()
                    .filter(|e| e.file_name().to_string_lossy().ends_with(".ckpt"))
                    .count()
            })
            .unwrap_or(0)
    };
    // The compaction's and the isotropic stage's checkpoints.
    while checkpoints() < 2 {
        assert!(t0.elapsed().as_secs() < 120, "the stage never started");
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before the stage started"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        child.try_wait().unwrap().is_none(),
        "the stage ended before the signal: make it longer"
    );
    common::signal(&child, signal);
    let t1 = Instant::now();
    let code = child.wait().unwrap().code();
    (code, t1.elapsed())
}

/// Runs one case: the whole run, then a signalled one resumed, and compares `files`.
fn stops_and_resumes(name: &str, stage: &str, signal: i32, files: &[&str]) {
    let tmp = tempfile::tempdir().unwrap();
    let file = tmp.path().join(format!("{name}.toml"));
    std::fs::write(&file, scenario(name, stage)).unwrap();
    let whole = tmp.path().join("whole");
    run_file(&whole, "2", &[], &file);
    let dir = tmp.path().join("stopped");
    let (code, took) = signalled(&dir, &file, signal);
    assert_eq!(code, Some(128 + signal), "{name}: exit code");
    assert!(
        took < Duration::from_secs(2),
        "{name}: {took:?} from the signal to the exit"
    );
    let ck = common::assert_interrupted(&dir, name);
    ok(conbal()
        .args(["resume", "--quiet", "--threads", "2"])
        .arg(&ck));
    for f in files {
        assert_eq!(
            read(dir.join(f)),
            read(whole.join(f)),
            "{name}: {f} of the resumed run differs from the uninterrupted one"
        );
    }
}

#[test]
fn a_dynamic_properties_stage_stops_on_sigint() {
    stops_and_resumes(
        "dynamic",
        "type = \"dynamic-properties\"\namplitudes = [1e-6, 1e-5, 1e-4, 1e-3]\ncycles = 4",
        common::SIGINT,
        &[
            "history.csv",
            "dynamic_properties.csv",
            "dynamic_loops.csv",
            "packing-final.csv",
        ],
    );
}

#[test]
fn a_stiffness_stage_stops_on_sigterm() {
    stops_and_resumes(
        "stiffness",
        "type = \"stiffness\"\nincrement = 1e-3\nunbalanced = 1e-7\nmax_steps = 300000",
        common::SIGTERM,
        &["history.csv", "stiffness.csv", "packing-final.csv"],
    );
}

#[test]
fn a_yield_locus_stage_stops_on_sigint() {
    stops_and_resumes(
        "locus",
        "type = \"yield-locus\"\nprobes = 8\nprestrain = { direction = \"compression\", levels = [\"1 %\", \"3 %\"] }",
        common::SIGINT,
        &["history.csv", "loci.csv", "packing-final.csv"],
    );
}

#[test]
fn a_cyclic_stage_stops_on_sigterm() {
    stops_and_resumes(
        "cyclic",
        "type = \"cyclic\"\ndirection = \"shear\"\namplitude = \"0.5 %\"\ncycles = 6",
        common::SIGTERM,
        &["history.csv", "packing-final.csv"],
    );
}

/// A study interrupted while its two points shear: exit 130 within two seconds, `study.csv`
/// with the points stopped `interrupted` (each either that or, had it just ended, `done`); the
/// same command resumes them, and each point's history equals the run of its scenario never
/// stopped, byte for byte.
#[test]
fn a_study_stops_on_sigint_and_the_next_call_resumes_its_points() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::copy(
        common::here("study/base.toml"),
        tmp.path().join("base.toml"),
    )
    .unwrap();
    let sweep = tmp.path().join("sweep.toml");
    std::fs::write(
        &sweep,
        "version = 1\nscenario = \"base.toml\"\n[vary]\n\"material.friction\" = [0.25, 0.45]\n\
         \"stage.shear.strain\" = [\"30 %\"]\n",
    )
    .unwrap();
    let out = tmp.path().join("s");
    let mut child = conbal()
        .args(["study", "--quiet", "--jobs", "2", "--out"])
        .arg(&out)
        .arg(&sweep)
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let started = |p: &str| {
        out.join("points")
            .join(p)
            .join("stage-1-isotropic.ckpt")
            .exists()
    };
    while !(started("friction=0.25_strain=30_pct") && started("friction=0.45_strain=30_pct")) {
        assert!(t0.elapsed().as_secs() < 120, "the points never got going");
        assert!(child.try_wait().unwrap().is_none(), "the study ended first");
        std::thread::sleep(Duration::from_millis(10));
    }
    common::signal(&child, common::SIGINT);
    let t1 = Instant::now();
    let code = child.wait().unwrap().code();
    assert_eq!(code, Some(130));
    assert!(t1.elapsed() < Duration::from_secs(2), "{:?}", t1.elapsed());
    let csv = read(out.join("study.csv"));
    let stopped = csv.matches(",interrupted,").count();
    assert!(
        stopped >= 1 && stopped + csv.matches(",done,").count() == 2,
        "{csv}"
    );
    ok(conbal()
        .args(["study", "--quiet", "--out"])
        .arg(&out)
        .arg(&sweep));
    let csv = read(out.join("study.csv"));
    assert_eq!(
        csv.matches(",done,").count() + csv.matches(",reused,").count(),
        2,
        "{csv}"
    );
    assert_eq!(csv.matches(",done,").count(), stopped, "{csv}");
    for p in ["friction=0.25_strain=30_pct", "friction=0.45_strain=30_pct"] {
        let dir = out.join("points").join(p);
        let whole = tmp.path().join(format!("whole-{p}"));
        run_file(&whole, "1", &[], &dir.join("scenario.toml"));
        assert_eq!(
            read(dir.join("history.csv")),
            read(whole.join("history.csv")),
            "{p}"
        );
    }
}
