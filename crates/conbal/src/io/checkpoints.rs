//! The run's checkpoints: every `output.checkpoint_every` steps, at every stage end, and on wall
//! time (`output.checkpoint_minutes`, the two latest kept), each with its VTK pair when
//! `output.vtk` is on.

use super::checkpoint::{self, CheckpointRef};
use super::vtk::VtkSeries;
use super::writer::Folder;
use anyhow::Result;
use conbal_core::program::Run;
use std::path::PathBuf;

/// The checkpoints written and when the next is due.
pub struct Checkpoints {
    /// When the last wall-time checkpoint was written (or the run's outputs opened).
    last_autosave: std::time::Instant,
    /// The wall-time checkpoints written, oldest first (the last two are kept).
    autosaves: std::collections::VecDeque<PathBuf>,
    /// The VTK pairs listed so far.
    vtk: VtkSeries,
}

impl Checkpoints {
    /// The checkpoints of the folder `f` (its VTK series read back when resuming into it).
    pub fn new(f: &Folder) -> Checkpoints {
        Checkpoints {
            last_autosave: std::time::Instant::now(),
            autosaves: std::collections::VecDeque::new(),
            vtk: if f.root && f.cfg.vtk {
                VtkSeries::of(&f.dir)
            } else {
                VtkSeries::default()
            },
        }
    }

    /// Writes the checkpoint `file` in the folder (and its VTK pair); for a part, collective,
    /// streamed through rank 0. Returns its path.
    pub fn write(&mut self, f: &Folder, run: &Run, file: &str) -> Result<PathBuf> {
        let c = CheckpointRef {
            name: &f.name,
            output: &f.cfg,
            scenario: &f.scenario,
            run,
        };
        let path = f.dir.join(file);
        checkpoint::write(&path, &c, f.root)?;
        if f.cfg.vtk {
            self.vtk
                .write(&f.dir, run, file.trim_end_matches(".ckpt"), f.root)?;
        }
        Ok(path)
    }

    /// The name of the step's periodic checkpoint, when one is due.
    pub fn periodic(f: &Folder, run: &Run) -> Option<String> {
        let (every, step) = (f.cfg.checkpoint_every, run.world.step);
        (every > 0 && step.is_multiple_of(every)).then(|| format!("step-{step}.ckpt"))
    }

    /// The name of the checkpoint that closes stage `index`.
    pub fn of_stage(run: &Run, index: usize) -> String {
        format!("{}.ckpt", stage_stem(run, index))
    }

    /// Whether a wall-time checkpoint is due: `checkpoint_minutes` have passed since the last
    /// (on any rank's clock: collective).
    pub fn autosave_due(&self, f: &Folder, run: &Run) -> bool {
        let every = f.cfg.checkpoint_minutes * 60.0;
        let due = every > 0.0 && self.last_autosave.elapsed().as_secs_f64() >= every;
        every > 0.0 && crate::control::any(&run.world, due)
    }

    /// Records the wall-time checkpoint `path` just written; the two most recent are kept.
    pub fn autosaved(&mut self, f: &Folder, path: PathBuf) {
        self.autosaves.push_back(path);
        while self.autosaves.len() > 2 {
            if let Some(old) = self.autosaves.pop_front().filter(|_| f.root) {
                std::fs::remove_file(&old).ok();
            }
        }
        self.last_autosave = std::time::Instant::now();
    }
}

/// `stage-N-NAME`, the stem of the files that close stage `index` (its number in the file and
/// its name, characters other than letters, digits, `-` and `_` replaced by `_`).
pub fn stage_stem(run: &Run, index: usize) -> String {
    let name = run.stages[index].name.replace(
        |c: char| !c.is_ascii_alphanumeric() && c != '-' && c != '_',
        "_",
    );
    format!("stage-{}-{name}", run.number(index))
}
