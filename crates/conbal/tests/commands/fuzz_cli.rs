//! Mutated inputs through the command line: scenarios (`conbal check`), laboratory files
//! (`conbal contact`) and checkpoints (`conbal stats`, `conbal resume`) with values replaced by
//! extreme or ill-typed ones, bytes changed, or truncated. Every case ends within a time bound
//! with exit 0 (a valid file) or exit 2 and a message; never a panic, a signal or a hang.
//! `PROPTEST_CASES` sets the number of cases per property (default 24; the slow suite 1000).

use crate::common;
use common::*;
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

#[path = "../../../conbal-scenario/tests/scenario/common/mutate.rs"]
mod mutate;
use mutate::{replace_value, EXTREMES, LAB, SCENARIOS};

/// Longest a rejected or checked input may take (s): parsing and validation are immediate, a
/// valid scenario's check generates its packing (at most 2000 spheres here).
const BOUND: Duration = Duration::from_secs(60);

fn cases() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(24)
}

/// Runs `cmd` within [`BOUND`]; returns the exit code and the error output. Fails on a signal,
/// a panic or a timeout.
fn bounded(mut cmd: Command, what: &str) -> Result<(i32, String), TestCaseError> {
    let mut child = cmd
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            if let Some(mut e) = child.stderr.take() {
                std::io::Read::read_to_string(&mut e, &mut err).unwrap();
            }
            prop_assert!(!err.contains("panicked"), "{what}: a panic\n{err}");
            let code = status.code();
            prop_assert!(code.is_some(), "{what}: ended by a signal\n{err}");
            return Ok((code.unwrap_or(-1), err));
        }
        if start.elapsed() > BOUND {
            let _ = child.kill();
            return Err(TestCaseError::fail(format!(
                "{what}: no answer in {BOUND:?}"
            )));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Exit 0, or exit 2 with a message naming the problem.
fn valid_or_rejected(code: i32, err: &str, what: &str) -> Result<(), TestCaseError> {
    prop_assert!(code == 0 || code == 2, "{what}: exit {code}\n{err}");
    if code == 2 {
        prop_assert!(err.trim().len() > 10, "{what}: exit 2 without a message");
    }
    Ok(())
}

fn mutate(base: &str, line: usize, v: usize, changes: &[(usize, u8)], cut: usize) -> String {
    let mut text = replace_value(base, line, EXTREMES[v % EXTREMES.len()]);
    if !changes.is_empty() {
        let mut bytes = text.into_bytes();
        for &(at, b) in changes {
            let i = at % bytes.len();
            bytes[i] = b;
        }
        text = String::from_utf8_lossy(&bytes).into_owned();
    }
    let end = cut % (text.len() + 1);
    if cut.is_multiple_of(3) && text.is_char_boundary(end) {
        text.truncate(end);
    }
    text
}

#[test]
fn mutated_scenarios_and_laboratory_files_through_the_cli() {
    let tmp = tempfile::tempdir().unwrap();
    let mut runner = TestRunner::new(Config::with_cases(cases()));
    let strategy = (
        0..SCENARIOS.len() + 1,
        0usize..200,
        0usize..EXTREMES.len(),
        proptest::collection::vec((0usize..100_000, any::<u8>()), 0..4),
        0usize..100_000,
    );
    runner
        .run(&strategy, |(which, line, v, changes, cut)| {
            let lab = which == SCENARIOS.len();
            let base = if lab { LAB } else { SCENARIOS[which] };
            let text = mutate(base, line, v, &changes, cut);
            let file = tmp.path().join("case.toml");
            std::fs::write(&file, &text).unwrap();
            let mut cmd = conbal();
            if lab {
                // A valid laboratory file runs its path; only rejected ones go through the CLI.
                if conbal_scenario::contact::parse_contact(&text, "case.toml").is_ok() {
                    return Ok(());
                }
                cmd.args(["contact", "--out"])
                    .arg(tmp.path().join("lab"))
                    .arg(&file);
            } else {
                cmd.arg("check").arg(&file);
            }
            let (code, err) = bounded(cmd, &text)?;
            valid_or_rejected(code, &err, &text)?;
            if lab {
                prop_assert_eq!(code, 2);
            }
            Ok(())
        })
        .unwrap();
}

#[test]
fn mutated_checkpoints_through_the_cli() {
    let tmp = tempfile::tempdir().unwrap();
    let a = tmp.path().join("a");
    run_file(&a, "1", &[], &here("tiny.toml"));
    let good = std::fs::read(a.join("stage-1-isotropic.ckpt")).unwrap();
    let mut runner = TestRunner::new(Config::with_cases(cases()));
    let strategy = (
        proptest::collection::vec((0usize..1 << 30, any::<u8>()), 1..6),
        0usize..1 << 30,
        any::<bool>(),
    );
    runner
        .run(&strategy, |(changes, cut, truncate)| {
            let mut d = good.clone();
            for (at, b) in changes {
                let i = at % d.len();
                d[i] = if d[i] == b { b ^ 0xff } else { b };
            }
            if truncate {
                d.truncate(cut % d.len());
            }
            if d == good {
                // Two changes of one byte that restore it.
                return Ok(());
            }
            let file = tmp.path().join("case.ckpt");
            std::fs::write(&file, &d).unwrap();
            let mut stats = conbal();
            stats
                .arg("stats")
                .arg(&file)
                .arg("--out")
                .arg(tmp.path().join("s"));
            let (code, err) = bounded(stats, "stats")?;
            prop_assert_eq!(code, 2, "{}", err);
            let mut resume = conbal();
            resume
                .args(["resume", "--quiet", "--out"])
                .arg(tmp.path().join("r"))
                .arg(&file);
            let (code, err) = bounded(resume, "resume")?;
            prop_assert_eq!(code, 2, "{}", err);
            prop_assert!(err.contains("not a usable checkpoint"), "{}", err);
            Ok(())
        })
        .unwrap();
    assert!(Path::new(&a).join("history.csv").exists());
}
