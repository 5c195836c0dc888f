//! Helpers shared by the command-line tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The `conbal` binary under test.
pub fn conbal() -> Command {
    Command::new(env!("CARGO_BIN_EXE_conbal"))
}

/// A file in `crates/conbal/tests/`.
pub fn here(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests").join(p)
}

/// Runs `cmd`, which must succeed (its error output is shown otherwise).
pub fn ok(cmd: &mut Command) -> Output {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// `conbal run --quiet --threads THREADS --out DIR EXTRA FILE`, which must succeed.
pub fn run_file(dir: &Path, threads: &str, extra: &[&str], file: &Path) {
    ok(conbal()
        .args(["run", "--quiet", "--threads", threads, "--out"])
        .arg(dir)
        .args(extra)
        .arg(file));
}

/// A file's text, or a panic naming it.
pub fn read(p: PathBuf) -> String {
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// Checks that the run in `dir` was stopped by a signal as documented: `interrupted.ckpt` is
/// there, `summary.json` says the run is not finished and its last stage ended `Interrupted`.
/// Returns the checkpoint.
pub fn assert_interrupted(dir: &Path, what: &str) -> PathBuf {
    let ck = dir.join("interrupted.ckpt");
    assert!(ck.exists(), "{what}: no interrupted.ckpt");
    let summary: serde_json::Value = serde_json::from_str(&read(dir.join("summary.json"))).unwrap();
    assert_eq!(summary["finished"], false, "{what}");
    let last = &summary["stages"].as_array().unwrap().last().unwrap()["ended_by"];
    assert_eq!(last, "Interrupted", "{what}: {summary}");
    ck
}

/// SIGINT's number.
pub const SIGINT: i32 = 2;
/// SIGTERM's number.
pub const SIGTERM: i32 = 15;

/// Sends signal `signal` to the child process `child` (with the system's `kill`).
pub fn signal(child: &std::process::Child, signal: i32) {
    let done = Command::new("kill")
        .arg(format!("-{signal}"))
        .arg(child.id().to_string())
        .status()
        .expect("kill runs");
    assert!(done.success(), "kill -{signal} {}", child.id());
}
