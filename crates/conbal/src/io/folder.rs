//! Run folders: what belongs to a run, so that a new run never mixes its files with an earlier
//! one's, and `--force` removes exactly the earlier run's files (nothing else in the folder).

use anyhow::{Context, Result};
use std::path::{Path, PathBuf};

/// Whether a folder entry named `name` is something a run writes.
fn is_run_output(name: &str, is_dir: bool) -> bool {
    const FILES: [&str; 11] = [
        "history.csv",
        "summary.json",
        "scenario.toml",
        "packing-initial.csv",
        "packing-final.csv",
        "loci.csv",
        "loci-summary.csv",
        "loci.png",
        "loci.svg",
        "report.html",
        "interrupted.ckpt",
    ];
    const DIRS: [&str; 6] = [
        "plots",
        "loci",
        "vtk",
        "report-files",
        ".report-work",
        "stats",
    ];
    if is_dir {
        DIRS.contains(&name) || name.starts_with("stats-stage-")
    } else {
        FILES.contains(&name)
            || name.ends_with(".ckpt")
            || name.ends_with(".ckpt.tmp")
            || ["dynamic_properties", "dynamic_loops", "stiffness"]
                .iter()
                .any(|b| name.starts_with(b) && (name.ends_with(".csv") || name.ends_with(".json")))
    }
}

/// The entries of `dir` that an earlier run wrote, sorted (none when `dir` does not exist).
pub fn earlier_run(dir: &Path) -> Vec<PathBuf> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut v: Vec<PathBuf> = rd
        .flatten()
        .filter(|e| {
            let is_dir = e.file_type().map(|t| t.is_dir()).unwrap_or(false);
            is_run_output(&e.file_name().to_string_lossy(), is_dir)
        })
        .map(|e| e.path())
        .collect();
    v.sort();
    v
}

/// Whether the run in `dir` is finished, as its `summary.json` says.
pub fn finished(dir: &Path) -> bool {
    std::fs::read_to_string(dir.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .is_some_and(|j| j["finished"] == true)
}

/// The most recent checkpoint among `entries` (by modification time), to resume from.
pub fn latest_checkpoint(entries: &[PathBuf]) -> Option<&PathBuf> {
    entries
        .iter()
        .filter(|p| p.extension().is_some_and(|e| e == "ckpt"))
        .max_by_key(|p| std::fs::metadata(p).and_then(|m| m.modified()).ok())
}

/// Removes `entries` (files and folders of an earlier run).
pub fn remove(entries: &[PathBuf]) -> Result<()> {
    for p in entries {
        if p.is_dir() {
            std::fs::remove_dir_all(p)
        } else {
            std::fs::remove_file(p)
        }
        .with_context(|| format!("cannot remove {} of the earlier run", p.display()))?;
    }
    Ok(())
}
