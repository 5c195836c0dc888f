//! Everything conbal writes and reads back: atomic writes, checkpoints, the run's outputs (one
//! module each, driven by [`writer::Writer`]: `history.csv` from the schema in
//! [`conbal_stats::history`], which the plots read by too; the terminal; the checkpoints and
//! their VTK series; `summary.json`), the loci tables and the statistics folders.

pub mod checkpoint;
pub mod checkpoints;
pub mod experiment;
pub mod folder;
pub mod history;
pub mod loci;
pub mod stats;
pub mod summary;
pub mod terminal;
pub mod vtk;
pub mod writer;

use anyhow::{Context, Result};
use conbal_core::math::Dim;
use conbal_stats::history::Column;
use conbal_stats::plot;
use std::io::Write;
use std::path::Path;

/// Writes `bytes` to `path` atomically: a temporary file in the same folder, fsync, rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |f| Ok(f.write_all(bytes)?))
}

/// Writes `path` atomically with `fill`, which writes the contents into the open temporary file
/// (streaming them; it may seek); then fsync and rename. On an error the temporary file is
/// removed and whatever `path` held before is untouched.
pub fn write_atomic_with(
    path: &Path,
    fill: impl FnOnce(&mut std::fs::File) -> Result<()>,
) -> Result<()> {
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    let done = (|| -> Result<()> {
        let mut f = std::fs::File::create(&tmp)
            .with_context(|| format!("cannot write {}", tmp.display()))?;
        fill(&mut f).with_context(|| format!("cannot write {}", tmp.display()))?;
        f.sync_all()?;
        Ok(())
    })();
    if let Err(e) = done {
        std::fs::remove_file(&tmp).ok();
        return Err(e);
    }
    std::fs::rename(&tmp, path)
        .with_context(|| format!("cannot rename {} to {}", tmp.display(), path.display()))?;
    Ok(())
}

/// Reads a CSV output (`history.csv`, `contact.csv`, `loci.csv`) as a table; errors name the file.
pub fn read_table(path: &Path) -> Result<plot::Table> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    Ok(plot::Table::parse(&text, &path.display().to_string())?)
}

/// Dimension and stage names of a run folder, from its `summary.json`; without one, a run is
/// 2D when its history has no out-of-plane stress.
pub fn run_meta(dir: &Path, t: &plot::Table) -> (Dim, Vec<plot::StageInfo>) {
    let summary: Option<serde_json::Value> = std::fs::read_to_string(dir.join("summary.json"))
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok());
    let two_d = match summary.as_ref().and_then(|s| s["dimension"].as_u64()) {
        Some(d) => d == 2,
        None => t
            .history(Column::S33)
            .map(|c| c.iter().all(|v| *v == 0.0))
            .unwrap_or(false),
    };
    let stages = summary
        .as_ref()
        .and_then(|s| s["stages"].as_array().cloned())
        .unwrap_or_default()
        .iter()
        .enumerate()
        .filter_map(|(i, st)| {
            let name = st["name"].as_str()?.to_string();
            // Summaries before stages were numbered as in the file: the preparation first.
            let number = st["number"].as_u64().map_or(i, |n| n as usize);
            let mut info = plot::StageInfo::named(number, &name);
            info.kind = st["type"].as_str().unwrap_or("").to_string();
            if let Some(d) = st["direction"].as_array() {
                let v: Vec<f64> = d.iter().filter_map(|x| x.as_f64()).collect();
                if let Ok(a) = <[f64; 6]>::try_from(v) {
                    info.direction = Some(a);
                }
            }
            info.reversal = if let Some(a) = st["amplitude"].as_f64() {
                Some(plot::Reversal::Strain(a))
            } else if let Some(t) = st["stress_amplitude"].as_f64() {
                Some(plot::Reversal::Stress(t))
            } else if let Some(c) = st["cyclic_stress_ratio"].as_f64() {
                Some(plot::Reversal::StressRatio(c))
            } else {
                st["mean_stress_ratio"]
                    .as_f64()
                    .map(plot::Reversal::MeanStressRatio)
            };
            Some(info)
        })
        .collect();
    (if two_d { Dim::Two } else { Dim::Three }, stages)
}
