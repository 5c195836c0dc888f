//! The outputs of yield-locus stages: the history of every branch and the states at its points
//! (`loci/locus-N/`), `loci.csv` and `loci-summary.csv` (schema in
//! [`conbal_stats::history::loci`]) and the loci figure drawn from them.

use super::checkpoint::{self, CheckpointRef};
use super::stats::write_stats;
use super::{read_table, write_atomic};
use anyhow::{Context, Result};
use conbal_core::math::Dim;
use conbal_core::program::locus::{Locus, LocusObserver};
use conbal_core::program::{Flow, Observer, Run};
use conbal_scenario::OutputConfig;
use conbal_stats::{history, plot};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Where the branches of yield-locus stages write: `loci/locus-N/NAME.csv` (history rows every
/// `every` steps and at the end) and `loci/locus-N/stats-LABEL/` (statistics at points 1, 2, O
/// and every yield point).
pub struct LociSink {
    pub(super) dir: PathBuf,
    pub(super) every: u64,
    pub(super) stats: bool,
    /// What the point checkpoints carry besides the state.
    pub(super) name: String,
    pub(super) output: OutputConfig,
    pub(super) scenario: String,
    /// Whether this rank writes the files (rank 0, or the only process); the others take part
    /// in the collective sums and pieces of the parts' outputs.
    pub(super) root: bool,
}

impl LociSink {
    /// The sink of the run folder `dir` (its `loci/`), with the run's output settings, name and
    /// scenario text; `root`: this rank writes the files.
    pub fn new(dir: &Path, cfg: &OutputConfig, name: &str, scenario: &str, root: bool) -> LociSink {
        LociSink {
            dir: dir.join("loci"),
            every: cfg.every.clamp(1, 10),
            stats: cfg.stats,
            name: name.to_string(),
            output: cfg.clone(),
            scenario: scenario.to_string(),
            root,
        }
    }
}

struct BranchWriter {
    path: PathBuf,
    every: u64,
    out: Option<std::io::BufWriter<std::fs::File>>,
    /// Whether the first row was made (on every rank: a part's rows are collective).
    started: bool,
    root: bool,
}

impl BranchWriter {
    fn write(&mut self, run: &Run) -> Result<()> {
        self.started = true;
        let row = history::row(run);
        if !self.root {
            return Ok(());
        }
        if self.out.is_none() {
            if let Some(d) = self.path.parent() {
                std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
            }
            let f = std::fs::File::create(&self.path)
                .with_context(|| format!("cannot write {}", self.path.display()))?;
            let mut w = std::io::BufWriter::new(f);
            writeln!(w, "{}", history::header())?;
            self.out = Some(w);
        }
        if let Some(w) = self.out.as_mut() {
            w.write_all(row.as_bytes())?;
        }
        Ok(())
    }
}

impl Observer for BranchWriter {
    fn step(&mut self, run: &Run) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        if !self.started || run.progress.stage_steps.is_multiple_of(self.every) {
            self.write(run)?;
        }
        Ok(Flow::Continue)
    }
    fn stage_end(
        &mut self,
        run: &Run,
        _: usize,
    ) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        self.write(run)?;
        if let Some(w) = self.out.as_mut() {
            w.flush()?;
        }
        Ok(Flow::Continue)
    }
}

impl LocusObserver for LociSink {
    fn branch(&self, locus: usize, name: &str) -> Box<dyn Observer + Send> {
        Box::new(BranchWriter {
            path: self
                .dir
                .join(format!("locus-{locus}"))
                .join(format!("{name}.csv")),
            every: self.every,
            out: None,
            started: false,
            root: self.root,
        })
    }
    fn point(
        &self,
        locus: usize,
        label: &str,
        run: &Run,
    ) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
        let here = self.dir.join(format!("locus-{locus}"));
        if self.stats {
            write_stats(&run.world, &here.join(format!("stats-{label}")), self.root)
                .map_err(|e| e.to_string())?;
        }
        // The states at points 1, 2 and O′, for pictures (`conbal picture`) and later analysis.
        if matches!(label, "1" | "2" | "O") {
            if self.root {
                std::fs::create_dir_all(&here).map_err(|e| e.to_string())?;
            }
            let c = CheckpointRef {
                name: &self.name,
                output: &self.output,
                scenario: &self.scenario,
                run,
            };
            let path = here.join(format!("point-{label}.ckpt"));
            checkpoint::write(&path, &c, self.root).map_err(|e| e.to_string())?;
        }
        Ok(())
    }
}

/// Rewrites `path` (header `header`) keeping the rows of loci before `first` and appending `rows`.
fn merge_loci(path: &Path, header: &str, first: usize, rows: &str) -> Result<()> {
    let mut text = format!("{header}\n");
    if let Ok(old) = std::fs::read_to_string(path) {
        for line in old.lines().skip(1) {
            let id: Option<usize> = line.split(',').next().and_then(|v| v.parse().ok());
            if id.is_some_and(|i| i < first) {
                text.push_str(line);
                text.push('\n');
            }
        }
    }
    text.push_str(rows);
    write_atomic(path, text.as_bytes())
}

/// Appends the loci of a stage to `loci.csv` and `loci-summary.csv` and redraws `loci.png`/`.svg`.
pub fn write_loci(dir: &Path, dim: Dim, loci: &[Locus]) -> Result<()> {
    let Some(first) = loci.first().map(|l| l.id) else {
        return Ok(());
    };
    let (mut rows, mut summary) = (String::new(), String::new());
    for l in loci {
        let level = l.level.unwrap_or(0.0);
        let d = l.direction.unwrap_or([0.0, 0.0]);
        for y in &l.points {
            rows.push_str(&format!(
                "{},{level},{},{},{},{},{},{},{},{},{}\n",
                l.id,
                d[0],
                d[1],
                y.probe + 1,
                y.angle.to_degrees(),
                y.strain[0],
                y.strain[1],
                y.stress[0],
                y.stress[1],
                y.p
            ));
        }
        let (p1, p2) = l.reference.unwrap_or((l.origin, l.origin));
        let (wa, wc) = l.widths();
        summary.push_str(&format!(
            "{},{level},{},{},{},{},{},{},{},{},{wa},{wc}\n",
            l.id, d[0], d[1], l.origin[0], l.origin[1], p1[0], p1[1], p2[0], p2[1]
        ));
    }
    let path = dir.join("loci.csv");
    merge_loci(&path, &history::loci::POINTS.join(","), first, &rows)?;
    merge_loci(
        &dir.join("loci-summary.csv"),
        &history::loci::SUMMARY.join(","),
        first,
        &summary,
    )?;
    if let Some(fig) = loci_figure(dir, dim)? {
        plot::write(&fig, dir)?;
    }
    Ok(())
}

/// The loci figure of a run folder from its `loci.csv`, if it has one; errors name the file.
pub fn loci_figure(dir: &Path, dim: Dim) -> Result<Option<plot::Figure>> {
    let f = dir.join("loci.csv");
    if !f.exists() {
        return Ok(None);
    }
    let t = read_table(&f)?;
    let fig = plot::loci_figure(&t, dim).with_context(|| f.display().to_string())?;
    Ok(Some(fig))
}
