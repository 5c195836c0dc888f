//! `history.csv` as the run goes: a row every `output.every` steps (and, in a cyclic stage, at
//! every fraction of a cycle asked for), and the row that closes each stage.

use super::write_atomic;
use super::writer::{Folder, Output};
use anyhow::{Context, Result};
use conbal_core::program::{Run, StageKind};
use conbal_scenario::OutputConfig;
use conbal_stats::history;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The open `history.csv` (on the rank that writes the folder; nothing on the others).
pub struct HistoryFile {
    file: Option<std::io::BufWriter<std::fs::File>>,
}

impl HistoryFile {
    /// Opens `DIR/history.csv`; when resuming at step `s` with `(s, from)`, it starts with the
    /// rows of the history file `from` up to that step (the folder's own, or the checkpoint's
    /// folder's when resuming into a new one).
    pub fn open(dir: &Path, resume: Option<(u64, PathBuf)>) -> Result<HistoryFile> {
        let path = dir.join("history.csv");
        let mut kept = String::new();
        if let Some((step, from)) = resume {
            if let Ok(old) = std::fs::read_to_string(&from) {
                for (i, line) in old.lines().enumerate() {
                    if i == 0 {
                        continue;
                    }
                    let st: Option<u64> = line.split(',').nth(1).and_then(|v| v.parse().ok());
                    if st.is_some_and(|s| s <= step) {
                        kept.push_str(line);
                        kept.push('\n');
                    }
                }
            }
        }
        // The kept rows replace the file atomically: a crash here leaves the old history.
        let mut start = format!("{}\n", history::header());
        start.push_str(&kept);
        write_atomic(&path, start.as_bytes())?;
        let f = std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .with_context(|| format!("cannot write {}", path.display()))?;
        Ok(HistoryFile {
            file: Some(std::io::BufWriter::new(f)),
        })
    }

    /// The history of a rank that does not write the folder: it takes part in every row's sums
    /// and writes nothing.
    pub fn follower() -> HistoryFile {
        HistoryFile { file: None }
    }

    /// Whether this rank writes the file.
    pub fn is_open(&self) -> bool {
        self.file.is_some()
    }

    /// Writes a row of the current state now (its sums are collective).
    pub fn row(&mut self, run: &Run) -> Result<()> {
        self.write(&history::row(run))
    }

    fn write(&mut self, text: &str) -> Result<()> {
        if let Some(h) = self.file.as_mut() {
            h.write_all(text.as_bytes())?;
        }
        Ok(())
    }
}

/// Whether this step writes a history row: every `output.every` steps, and in a cyclic stage
/// whenever the cycle count crossed a multiple of 1 / `output.rows_per_cycle` (so at every
/// reversal too, with a multiple of 4). Decided from the state alone, so that a resumed run
/// writes the rows of the run that never stopped.
fn row_due(cfg: &OutputConfig, run: &Run) -> bool {
    if run.world.step.is_multiple_of(cfg.every) {
        return true;
    }
    let per = cfg.rows_per_cycle as f64;
    let cyclic = matches!(
        run.stages.get(run.progress.stage).map(|s| &s.kind),
        Some(StageKind::Cyclic(_))
    );
    let (before, now) = run.progress.cycles;
    per > 0.0 && cyclic && (now * per).floor() > (before * per).floor()
}

impl Output for HistoryFile {
    fn step(&mut self, run: &Run, f: &Folder) -> Result<()> {
        if row_due(&f.cfg, run) {
            self.row(run)?;
        }
        Ok(())
    }

    fn stage_end(&mut self, run: &Run, index: usize, _f: &Folder) -> Result<()> {
        // The row of a stage's final state is labelled with that stage.
        self.write(&history::row_of_stage(run, index))
    }

    fn flush(&mut self) -> Result<()> {
        if let Some(h) = self.file.as_mut() {
            h.flush()?;
        }
        Ok(())
    }
}
