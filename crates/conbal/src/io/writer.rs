//! The outputs of a run as it goes, each its own small type behind [`Output`]: `history.csv`
//! ([`HistoryFile`]), the terminal ([`Terminal`]), the statistics at stage ends
//! ([`StageStats`]); the checkpoints with their VTK files ([`Checkpoints`]), which the others
//! make durable first; the loci; `summary.json` at the end. When the run stops is decided
//! apart, by [`crate::control`].

use super::checkpoints::{stage_stem, Checkpoints};
use super::history::HistoryFile;
use super::loci::{write_loci, LociSink};
use super::stats::write_stats;
use super::summary::{self, RunFacts};
use super::terminal::Terminal;
use crate::control::{fail_point, settle, BoxError, RunControl};
use anyhow::{Context, Result};
use conbal_core::program::locus::{Locus, LocusObserver};
use conbal_core::program::{Flow, Observer, Run};
use conbal_scenario::OutputConfig;
use std::path::{Path, PathBuf};

/// Where a run's outputs go and what they are told: the folder, the output settings, the
/// scenario's name and text, and whether this rank writes the folder (rank 0, or the only
/// process).
pub struct Folder {
    /// Output folder.
    pub dir: PathBuf,
    /// Output settings.
    pub cfg: OutputConfig,
    /// Scenario name.
    pub name: String,
    /// Scenario text.
    pub scenario: String,
    /// This rank writes the files.
    pub root: bool,
}

/// One of a run's outputs. In a run spread over ranks every rank calls it alike (its sums and
/// pieces are collective); the rank that writes the folder writes the files.
pub trait Output {
    /// After every step.
    fn step(&mut self, _run: &Run, _f: &Folder) -> Result<()> {
        Ok(())
    }
    /// At the end of stage `index`.
    fn stage_end(&mut self, _run: &Run, _index: usize, _f: &Folder) -> Result<()> {
        Ok(())
    }
    /// Makes what it wrote durable, before a checkpoint records the state it belongs to.
    fn flush(&mut self) -> Result<()> {
        Ok(())
    }
}

/// The statistics folder of each finished stage (`output.stats`).
pub struct StageStats;

impl Output for StageStats {
    fn stage_end(&mut self, run: &Run, index: usize, f: &Folder) -> Result<()> {
        if f.cfg.stats {
            let dir = f.dir.join(format!("stats-{}", stage_stem(run, index)));
            write_stats(&run.world, &dir, f.root)?;
        }
        Ok(())
    }
}

/// A run's outputs and its control, driven by the programme as an [`Observer`].
pub struct Writer {
    /// Where the outputs go.
    pub folder: Folder,
    history: HistoryFile,
    terminal: Terminal,
    stats: StageStats,
    checkpoints: Checkpoints,
    loci: LociSink,
    /// When the run stops besides its programme.
    pub control: RunControl,
    /// Under mpirun: what each rank held and spent at the end (`summary.json` `rank_load`).
    pub rank_load: Option<Vec<crate::ranks::Load>>,
}

impl Writer {
    /// Opens the outputs in `dir`; when resuming at step `s` with `(s, from)`, the history
    /// starts with the rows of the history file `from` up to that step.
    pub fn new(
        dir: &Path,
        cfg: OutputConfig,
        name: String,
        scenario: String,
        resume: Option<(u64, PathBuf)>,
        quiet: bool,
    ) -> Result<Writer> {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create output folder {}", dir.display()))?;
        let history = HistoryFile::open(dir, resume)?;
        Ok(Writer::with(dir, cfg, name, scenario, history, quiet))
    }

    /// The writer of a rank that does not write the folder `dir` of a run spread over ranks: it
    /// takes part in every output (their sums and pieces are collective) and writes nothing.
    pub fn follower(dir: &Path, cfg: OutputConfig, name: String, scenario: String) -> Writer {
        Writer::with(dir, cfg, name, scenario, HistoryFile::follower(), true)
    }

    fn with(
        dir: &Path,
        cfg: OutputConfig,
        name: String,
        scenario: String,
        history: HistoryFile,
        quiet: bool,
    ) -> Writer {
        let root = history.is_open();
        let loci = LociSink::new(dir, &cfg, &name, &scenario, root);
        let folder = Folder {
            dir: dir.to_path_buf(),
            cfg,
            name,
            scenario,
            root,
        };
        Writer {
            checkpoints: Checkpoints::new(&folder),
            folder,
            history,
            terminal: Terminal::new(root, quiet),
            stats: StageStats,
            loci,
            control: RunControl::default(),
            rank_load: None,
        }
    }

    /// Whether this rank writes the folder.
    pub fn is_root(&self) -> bool {
        self.folder.root
    }

    /// Prints `msg` on the rank that writes the folder (under the progress bar).
    pub fn println(&self, msg: &str) {
        self.terminal.println(msg);
    }

    /// Whether the run is quiet (no progress bar, no notices on the terminal).
    pub fn quiet(&self) -> bool {
        self.terminal.quiet()
    }

    /// Writes a history row now (its sums are collective).
    pub fn row(&mut self, run: &Run) -> Result<()> {
        self.history.row(run)
    }

    fn outputs(&mut self) -> [&mut dyn Output; 3] {
        [&mut self.history, &mut self.terminal, &mut self.stats]
    }

    /// Writes a checkpoint `file` in the output folder (and its VTK pair), the other outputs
    /// flushed first; for a part, collective, streamed through rank 0.
    pub fn checkpoint(&mut self, run: &Run, file: &str) -> Result<PathBuf> {
        for o in self.outputs() {
            o.flush()?;
        }
        self.checkpoints.write(&self.folder, run, file)
    }

    /// Writes `summary.json`; `interrupted`: the run was stopped by a signal in its current stage.
    pub fn summary(
        &mut self,
        run: &Run,
        wall: f64,
        threads: usize,
        profile: &conbal_core::step::Profile,
        interrupted: bool,
    ) -> Result<()> {
        for o in self.outputs() {
            o.flush()?;
        }
        self.terminal.finish();
        let facts = RunFacts {
            wall,
            threads,
            profile,
            interrupted,
            rank_load: self.rank_load.as_deref(),
        };
        summary::write(&self.folder, run, &facts)
    }

    /// The outputs after a step.
    fn after_step(&mut self, run: &Run) -> Result<()> {
        self.history.step(run, &self.folder)?;
        if let Some(file) = Checkpoints::periodic(&self.folder, run) {
            self.checkpoint(run, &file)?;
        }
        self.terminal.step(run, &self.folder)
    }

    /// The outputs at the end of stage `index`.
    fn after_stage(&mut self, run: &Run, index: usize) -> Result<()> {
        self.history.stage_end(run, index, &self.folder)?;
        self.checkpoint(run, &Checkpoints::of_stage(run, index))?;
        self.terminal.stage_end(run, index, &self.folder)?;
        self.stats.stage_end(run, index, &self.folder)
    }

    /// A wall-time checkpoint when one is due (collective).
    fn autosave(&mut self, run: &Run) -> Result<()> {
        if self.checkpoints.autosave_due(&self.folder, run) {
            let path = self.checkpoint(run, &format!("autosave-{}.ckpt", run.world.step))?;
            self.checkpoints.autosaved(&self.folder, path);
        }
        Ok(())
    }

    /// `f` on the rank that writes the folder; then every rank agrees whether it succeeded.
    fn on_root(
        &mut self,
        run: &Run,
        f: impl FnOnce(&mut Writer) -> Result<(), BoxError>,
    ) -> Result<(), BoxError> {
        let r = if self.is_root() { f(self) } else { Ok(()) };
        settle(&run.world, r.map(|()| Flow::Continue)).map(|_| ())
    }
}

impl Observer for Writer {
    fn step(&mut self, run: &Run) -> Result<Flow, BoxError> {
        fail_point(run);
        let r = self.after_step(run).map_err(BoxError::from);
        let flow = r.map(|()| self.control.flow(run));
        if let Flow::Stop = settle(&run.world, flow)? {
            return Ok(Flow::Stop);
        }
        let r = self.autosave(run).map_err(BoxError::from);
        settle(&run.world, r.map(|()| Flow::Continue))
    }

    fn stop(&self) -> conbal_core::program::Stop {
        crate::interrupt::STOP
    }

    fn branches(&self) -> Option<&dyn LocusObserver> {
        Some(&self.loci)
    }

    fn loci(&mut self, run: &Run, _index: usize, loci: &[Locus]) -> Result<(), BoxError> {
        let dim = run.world.dim();
        self.on_root(run, |w| Ok(write_loci(&w.folder.dir, dim, loci)?))
    }

    fn experiment(
        &mut self,
        run: &Run,
        index: usize,
        result: &conbal_core::program::Experiment,
    ) -> Result<(), BoxError> {
        self.on_root(run, |w| {
            Ok(super::experiment::write(&w.folder.dir, run, index, result)?)
        })
    }

    fn stage_end(&mut self, run: &Run, index: usize) -> Result<Flow, BoxError> {
        let r = self.after_stage(run, index).map_err(BoxError::from);
        let flow = r.map(|()| self.control.flow(run));
        settle(&run.world, flow)
    }
}
