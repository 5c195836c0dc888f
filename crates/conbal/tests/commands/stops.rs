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
    // SAFETY: sending a signal to our own child process.
    unsafe { libc::kill(child.id() as i32, signal) };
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
        libc::SIGINT,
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
        libc::SIGTERM,
        &["history.csv", "stiffness.csv", "packing-final.csv"],
    );
}

#[test]
fn a_yield_locus_stage_stops_on_sigint() {
    stops_and_resumes(
        "locus",
        "type = \"yield-locus\"\nprobes = 8\nprestrain = { direction = \"compression\", levels = [\"1 %\", \"3 %\"] }",
        libc::SIGINT,
        &["history.csv", "loci.csv", "packing-final.csv"],
    );
}

#[test]
fn a_cyclic_stage_stops_on_sigterm() {
    stops_and_resumes(
        "cyclic",
        "type = \"cyclic\"\ndirection = \"shear\"\namplitude = \"0.5 %\"\ncycles = 6",
        libc::SIGTERM,
        &["history.csv", "packing-final.csv"],
    );
}
