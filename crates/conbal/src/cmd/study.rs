//! `conbal study STUDY.toml`: a base scenario run at every combination of the values of some
//! of its keys, in parallel; `study.csv` and the plots in the output folder. A second call
//! reuses the finished points and runs only what is missing, interrupted or failed.

use crate::interrupt;
use crate::study::{batch, Study};
use anyhow::Result;
use std::path::{Path, PathBuf};

/// What a study or calibration command says at its end (`what`: "points", "evaluations").
pub fn closing(
    outcomes: &[&batch::Outcome],
    what: &str,
    seconds: f64,
    out: &Path,
    file: &str,
) -> String {
    let count = |s: &str| outcomes.iter().filter(|o| o.status.name() == s).count();
    let mut parts = vec![format!("{} run", count("done"))];
    for (s, said) in [
        ("reused", "reused"),
        ("failed", "failed"),
        ("interrupted", "interrupted"),
        ("not-run", "not started"),
    ] {
        if count(s) > 0 {
            parts.push(format!("{} {said}", count(s)));
        }
    }
    format!(
        "conbal: {} {what} ({}) in {seconds:.1} s; {} in {}",
        outcomes.len(),
        parts.join(", "),
        file,
        out.display()
    )
}

/// The error a batch that was interrupted or had failures ends the command with (after its
/// files are written), if any.
pub fn ending(outcomes: &[&batch::Outcome], what: &str, again: &str) -> Result<()> {
    if outcomes
        .iter()
        .any(|o| matches!(o.status, batch::Status::Interrupted | batch::Status::NotRun))
    {
        let sig = interrupt::received().unwrap_or(2);
        eprintln!("conbal: interrupted; `{again}` continues where it stopped");
        return Err(interrupt::Interrupted(sig).into());
    }
    let failed = outcomes.iter().filter(|o| !o.status.finished()).count();
    if failed > 0 {
        return Err(anyhow::anyhow!(
            "{failed} of {} {what} failed (their messages are in the `error` column); `{again}` \
             runs them again",
            outcomes.len()
        ));
    }
    Ok(())
}

/// `conbal study`: runs the study file `path` into `out` (default: its name).
pub fn run(path: &Path, out: Option<PathBuf>, jobs: Option<usize>, quiet: bool) -> Result<()> {
    let t0 = std::time::Instant::now();
    let study = Study::read(path)?;
    let out = out.unwrap_or_else(|| PathBuf::from(&study.name));
    let points = study.combinations().len();
    let opt = batch::Options::new(jobs, points, quiet)?;
    let done = study.run(&out, &opt)?;
    let outcomes: Vec<&batch::Outcome> = done.table.rows.iter().map(|(_, o, _)| o).collect();
    if !quiet {
        eprintln!(
            "{}",
            closing(
                &outcomes,
                "points",
                t0.elapsed().as_secs_f64(),
                &done.out,
                "study.csv"
            )
        );
    }
    ending(
        &outcomes,
        "points",
        &format!("conbal study {} --out {}", path.display(), out.display()),
    )
}
