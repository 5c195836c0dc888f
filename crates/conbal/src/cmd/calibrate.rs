//! `conbal calibrate CAL.toml`: the values of some keys of a base scenario that best fit a
//! laboratory curve or scalar targets, by a seeded bounded search whose candidates run in
//! parallel; `calibration.csv`, `best.toml`, `sensitivity.csv` and plots in the output folder.
//! Run again, it replays the search over the finished evaluations and goes on from there.

use crate::calibrate::Calibration;
use crate::study::batch;
use anyhow::Result;
use std::path::{Path, PathBuf};

/// `conbal calibrate`: calibrates by the file `path` into `out` (default: its name).
pub fn run(path: &Path, out: Option<PathBuf>, jobs: Option<usize>, quiet: bool) -> Result<()> {
    let t0 = std::time::Instant::now();
    let cal = Calibration::read(path)?;
    let out = out.unwrap_or_else(|| PathBuf::from(&cal.name));
    let opt = batch::Options::new(jobs, cal.widest(), quiet)?;
    let done = cal.run(&out, &opt)?;
    let outcomes: Vec<&batch::Outcome> = done.records.iter().map(|r| &r.outcome).collect();
    if !quiet {
        eprintln!(
            "{}",
            super::study::closing(
                &outcomes,
                "evaluations",
                t0.elapsed().as_secs_f64(),
                &done.out,
                "calibration.csv"
            )
        );
        match done.best {
            Some(b) => {
                let r = &done.records[b];
                let end = if done.trace.converged {
                    "the model expects no further improvement".to_string()
                } else {
                    format!("the {} evaluations are spent", done.records.len())
                };
                eprintln!(
                    "conbal: best fit {} (misfit {:.4}, modelled {:.4}, evaluation {}); {end}; \
                     its scenario is {}",
                    cal.said(&r.values),
                    r.misfit,
                    r.modelled,
                    r.number,
                    done.out.join("best.toml").display()
                );
            }
            None => eprintln!("conbal: no evaluation finished: no best fit"),
        }
    }
    let again = format!(
        "conbal calibrate {} --out {}",
        path.display(),
        out.display()
    );
    let stopped: Vec<&batch::Outcome> = outcomes
        .iter()
        .copied()
        .filter(|o| matches!(o.status, batch::Status::Interrupted | batch::Status::NotRun))
        .collect();
    if !stopped.is_empty() {
        return super::study::ending(&stopped, "evaluations", &again);
    }
    if done.best.is_none() {
        return Err(anyhow::anyhow!(
            "no evaluation finished (their messages are in calibration.csv's `error` column)"
        ));
    }
    Ok(())
}
