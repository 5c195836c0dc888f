//! The outputs of a run as it goes: `history.csv` rows, checkpoints (with their VTK files),
//! statistics at stage ends, `summary.json`, and the progress bar.

use super::checkpoint::{self, CheckpointRef};
use super::loci::{write_loci, LociSink};
use super::stats::write_stats;
use super::write_atomic;
use crate::progress::Bar;
use anyhow::{Context, Result};
use conbal_core::math::{mean_normal, tau_invariant, Dim};
use conbal_core::program::locus::{Locus, LocusObserver};
use conbal_core::program::{Flow, Observer, Run};
use conbal_scenario::OutputConfig;
use conbal_stats::history;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Writes outputs as the run goes. In a run spread over ranks every rank drives its own writer
/// through the same calls (each output's sums and pieces are collective); the rank that holds
/// the folder (rank 0, or the only process) writes the files.
pub struct Writer {
    /// Output folder.
    pub dir: PathBuf,
    /// Output settings.
    pub cfg: OutputConfig,
    /// Scenario name.
    pub name: String,
    /// Scenario text.
    pub scenario: String,
    /// `history.csv`, open on the rank that writes the folder; `None` on the others.
    history: Option<std::io::BufWriter<std::fs::File>>,
    bar: Bar,
    /// When the last wall-time checkpoint was written (or the writer made).
    last_autosave: std::time::Instant,
    /// The wall-time checkpoints written, oldest first (the last two are kept).
    autosaves: std::collections::VecDeque<PathBuf>,
    /// Stop after this step (tests of resume).
    pub stop_at: Option<u64>,
    loci: LociSink,
    /// Under mpirun: what each rank held and spent at the end (`summary.json` `rank_load`).
    pub rank_load: Option<Vec<crate::ranks::Load>>,
    /// Where the fraction of the run done goes, for a study's display ([`crate::progress::sharing`]).
    share: Option<std::sync::Arc<std::sync::atomic::AtomicU64>>,
}

type BoxError = Box<dyn std::error::Error + Send + Sync>;

/// Whether `mine` holds on any rank of the run of `w` (itself in one process). Collective.
fn any(w: &conbal_core::state::World, mine: bool) -> bool {
    w.part.as_ref().map_or(mine, |p| p.any(mine))
}

/// How every rank goes on after an output call that gave `mine` on this one: an error on any
/// rank is an error on every rank (with this rank's message where it failed here), a stop on
/// any rank stops every rank. Collective.
fn settle(w: &conbal_core::state::World, mine: Result<Flow, BoxError>) -> Result<Flow, BoxError> {
    let code = match &mine {
        Ok(Flow::Continue) => 0,
        Ok(Flow::Stop) => 1,
        Err(_) => 2,
    };
    let all = w.part.as_ref().map_or(code, |p| p.max_u8(code));
    match (all, mine) {
        (_, Err(e)) => Err(e),
        (2, Ok(_)) => Err("another rank could not write the outputs (rank 0 says why)".into()),
        (1, Ok(_)) => Ok(Flow::Stop),
        (_, Ok(f)) => Ok(f),
    }
}

impl Writer {
    /// Opens the history; when resuming at step `s` with `(s, from)`, it starts with the rows of
    /// the history file `from` up to that step (the folder's own, or the checkpoint's folder's
    /// when resuming into a new one).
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
        let history = Some(std::io::BufWriter::new(f));
        let loci = LociSink::new(dir, &cfg, &name, &scenario, true);
        Ok(Writer {
            dir: dir.to_path_buf(),
            cfg,
            name,
            scenario,
            history,
            bar: Bar::new(quiet),
            share: crate::progress::share(),
            last_autosave: std::time::Instant::now(),
            autosaves: std::collections::VecDeque::new(),
            stop_at: None,
            loci,
            rank_load: None,
        })
    }

    /// The writer of a rank that does not write the folder `dir` of a run spread over ranks: it
    /// takes part in every output (their sums and pieces are collective) and writes nothing.
    pub fn follower(dir: &Path, cfg: OutputConfig, name: String, scenario: String) -> Writer {
        let loci = LociSink::new(dir, &cfg, &name, &scenario, false);
        Writer {
            dir: dir.to_path_buf(),
            cfg,
            name,
            scenario,
            history: None,
            bar: Bar::new(true),
            share: None,
            last_autosave: std::time::Instant::now(),
            autosaves: std::collections::VecDeque::new(),
            stop_at: None,
            loci,
            rank_load: None,
        }
    }

    /// Whether this rank writes the folder.
    pub fn is_root(&self) -> bool {
        self.history.is_some()
    }

    /// Prints `msg` on the rank that writes the folder (under the progress bar).
    pub fn println(&self, msg: &str) {
        if self.is_root() {
            self.bar.println(msg);
        }
    }

    /// Whether the run is quiet (no progress bar, no notices on the terminal).
    pub fn quiet(&self) -> bool {
        self.bar.quiet()
    }

    /// Whether this step writes a history row: every `output.every` steps, and in a cyclic
    /// stage whenever the cycle count crossed a multiple of 1 / `output.rows_per_cycle` (so at
    /// every reversal too, with a multiple of 4). Decided from the state alone, so that a
    /// resumed run writes the rows of the run that never stopped.
    fn row_due(&self, run: &Run) -> bool {
        if run.world.step.is_multiple_of(self.cfg.every) {
            return true;
        }
        let per = self.cfg.rows_per_cycle as f64;
        let cyclic = matches!(
            run.stages.get(run.progress.stage).map(|s| &s.kind),
            Some(conbal_core::program::StageKind::Cyclic(_))
        );
        let (before, now) = run.progress.cycles;
        per > 0.0 && cyclic && (now * per).floor() > (before * per).floor()
    }

    /// Writes a history row now (its sums are collective).
    pub fn row(&mut self, run: &Run) -> Result<()> {
        let text = history::row(run);
        if let Some(h) = self.history.as_mut() {
            h.write_all(text.as_bytes())?;
        }
        Ok(())
    }

    /// Writes a checkpoint `file` in the output folder (and its VTK pair); for a part,
    /// collective, streamed through rank 0.
    pub fn checkpoint(&mut self, run: &Run, file: &str) -> Result<PathBuf> {
        if let Some(h) = self.history.as_mut() {
            h.flush()?;
        }
        let c = CheckpointRef {
            name: &self.name,
            output: &self.cfg,
            scenario: &self.scenario,
            run,
        };
        let path = self.dir.join(file);
        if run.world.part.is_some() {
            checkpoint::write_part(&path, &c, self.is_root())?;
        } else {
            checkpoint::write_ref(&path, &c)?;
        }
        if self.cfg.vtk {
            self.vtk(run, file.trim_end_matches(".ckpt"))?;
        }
        Ok(path)
    }

    /// The VTK pair of the current state in `vtk/`, and `vtk/run.pvd` listing every pair so far
    /// (entries of an earlier, resumed run are kept up to the current time).
    fn vtk(&mut self, run: &Run, stem: &str) -> Result<()> {
        let dir = self.dir.join("vtk");
        if self.is_root() {
            std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        let [pp, pc] = conbal_stats::vtk::write_state(&run.world, &dir, stem, self.is_root())?;
        if !self.is_root() {
            return Ok(());
        }
        let pvd = dir.join("run.pvd");
        let t = run.world.time;
        let mut entries: Vec<(f64, String, String)> = Vec::new();
        if let Ok(old) = std::fs::read_to_string(&pvd) {
            let attr = |l: &str, k: &str| -> Option<String> {
                let i = l.find(&format!("{k}=\""))? + k.len() + 2;
                Some(l[i..].split('"').next()?.to_string())
            };
            let mut parts: Vec<(f64, String)> = Vec::new();
            for l in old.lines().filter(|l| l.contains("<DataSet")) {
                if let (Some(ts), Some(f)) = (attr(l, "timestep"), attr(l, "file")) {
                    if let Ok(ts) = ts.parse::<f64>() {
                        parts.push((ts, f));
                    }
                }
            }
            let this = format!("{stem}-particles.vtp");
            for pair in parts.chunks(2) {
                if pair.len() == 2 && pair[0].0 <= t && pair[0].1 != this {
                    entries.push((pair[0].0, pair[0].1.clone(), pair[1].1.clone()));
                }
            }
        }
        let name = |p: &Path| {
            p.file_name()
                .unwrap_or_default()
                .to_string_lossy()
                .into_owned()
        };
        entries.push((t, name(&pp), name(&pc)));
        write_atomic(&pvd, conbal_stats::vtk::pvd(&entries).as_bytes())
    }

    /// A checkpoint `autosave-STEP.ckpt` when `checkpoint_minutes` of wall time have passed since
    /// the last one; the two most recent are kept.
    fn autosave(&mut self, run: &Run) -> Result<()> {
        let every = self.cfg.checkpoint_minutes * 60.0;
        if every <= 0.0 {
            return Ok(());
        }
        // Due on every rank when due on any (each rank's clock).
        let due = self.last_autosave.elapsed().as_secs_f64() >= every;
        if !any(&run.world, due) {
            return Ok(());
        }
        let path = self.checkpoint(run, &format!("autosave-{}.ckpt", run.world.step))?;
        self.autosaves.push_back(path);
        while self.autosaves.len() > 2 {
            if let Some(old) = self.autosaves.pop_front().filter(|_| self.is_root()) {
                std::fs::remove_file(&old).ok();
            }
        }
        self.last_autosave = std::time::Instant::now();
        Ok(())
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
        if let Some(h) = self.history.as_mut() {
            h.flush()?;
        }
        self.bar.finish();
        let w = &run.world;
        let dim = w.dim();
        // The collective sums first, on every rank; then rank 0 alone writes.
        let totals = w.contact_totals();
        let (cn, cn_mech) = (totals.cn(), totals.cn_mech());
        let grading = conbal_stats::grading(w);
        if !self.is_root() {
            return Ok(());
        }
        let ranks = crate::ranks::comm().map_or(1, |c| c.size());
        // The triaxial stages' peaks and critical states come from their rows of history.csv.
        let table = std::fs::read_to_string(self.dir.join("history.csv"))
            .ok()
            .and_then(|t| conbal_stats::plot::Table::parse(&t, "history.csv").ok());
        let mut stages: Vec<_> = run
            .progress
            .ended
            .iter()
            .enumerate()
            .map(|(i, e)| {
                let mut j = stage_info(&run.stages[i]);
                j["number"] = serde_json::json!(run.number(i));
                j["name"] = serde_json::json!(e.name);
                j["ended_by"] = serde_json::json!(format!("{:?}", e.reason));
                j["steps"] = serde_json::json!(e.steps);
                j["void_ratio"] = serde_json::json!(e.void_ratio);
                if let Some(l) = &w.void_ratio_limits {
                    j["relative_density"] = serde_json::json!(l.relative_density(e.void_ratio));
                }
                stage_results(&run.stages[i], e, w, &mut j);
                if let (conbal_core::program::StageKind::Triaxial(t), Some(table)) =
                    (&run.stages[i].kind, &table)
                {
                    if let Ok(Some(s)) = conbal_stats::critical::triaxial(
                        table,
                        run.number(i),
                        t.extension,
                        t.lateral == conbal_core::program::Lateral::Undrained,
                    ) {
                        j["peak"] = serde_json::json!(s.peak);
                        j["critical_state"] = serde_json::json!(s.critical_state);
                    }
                }
                j
            })
            .collect();
        if interrupted {
            if let Some(st) = run.stages.get(run.progress.stage) {
                let mut j = stage_info(st);
                j["number"] = serde_json::json!(run.number(run.progress.stage));
                j["name"] = serde_json::json!(st.name);
                j["ended_by"] = serde_json::json!("Interrupted");
                j["steps"] = serde_json::json!(run.progress.stage_steps);
                stages.push(j);
            }
        }
        let en = &w.energy;
        let j = serde_json::json!({
            "name": self.name,
            "dimension": dim.n(),
            "particles": w.whole().count,
            "contacts": w.measures.contacts,
            "porosity": w.porosity(),
            "void_ratio": w.void_ratio(),
            "void_ratio_limits": w.void_ratio_limits,
            "grading": grading,
            "p": mean_normal(&w.measures.stress, dim),
            "tau_oct": tau_invariant(&w.measures.stress, dim),
            "cn": cn,
            "cn_mech": cn_mech,
            "steps": w.step,
            "time": w.time,
            "time_step": w.dt,
            "wall_seconds": wall,
            "threads": threads,
            "ranks": ranks,
            "neighbour_rebuilds": w.nb.rebuilds,
            "peak_memory_bytes": crate::progress::peak_memory(),
            "stepping": {
                "steps": profile.steps,
                "seconds": profile.total(),
                "contact_steps": profile.contact_steps,
                "us_per_contact_step": profile.us_per_contact_step(),
            },
            "rank_load": self.rank_load,
            "thickness": if dim == Dim::Two { Some(w.cell.thickness) } else { None },
            "stress_volume": w.cell.volume(),
            "finished": run.finished(),
            "stages": stages,
            "energy": {
                "boundary_work": en.boundary_work,
                "elastic": totals.elastic_energy,
                "kinetic": en.kinetic,
                "friction": en.friction,
                "local_damping": en.local_damping,
                "viscous": en.viscous,
                "rolling": en.rolling,
            },
        });
        let text = serde_json::to_string_pretty(&j)? + "\n";
        write_atomic(&self.dir.join("summary.json"), text.as_bytes())
    }
}

/// What a compaction to a density target says at its end: the void-ratio limits it found (to be
/// reused), and whether it met its target.
fn compaction_report(run: &Run, index: usize) -> Option<String> {
    use conbal_core::program::StageKind;
    let StageKind::Compact(c) = &run.stages[index].kind else {
        return None;
    };
    let w = &run.world;
    let t = c.target_porosity(w)?;
    let target = t / (1.0 - t);
    let e = run.progress.ended.get(index)?.void_ratio;
    let mut out = Vec::new();
    if let Some(l) = w.void_ratio_limits.filter(|l| l.simulated) {
        out.push(format!(
            "conbal: void-ratio limits of these grains: e_min = {:.4} (frictionless compaction), \
             e_max = {:.4} (compaction at friction {}); reuse them with \
             `packing.void_ratio_limits = {{ e_min = {:.4}, e_max = {:.4} }}`",
            l.e_min,
            l.e_max,
            conbal_core::program::density::LOOSE_FRICTION,
            l.e_min,
            l.e_max
        ));
    }
    if (e - target).abs() > VOID_RATIO_TOLERANCE {
        let advice = if e < target {
            "denser than asked even at the starting friction: raise `packing.compaction_friction` \
             (or the initial porosity)"
        } else {
            "looser than asked even frictionless: lower the target"
        };
        out.push(format!(
            "conbal: warning: the preparation ended at void ratio {e:.4}, not the target \
             {target:.4} (±{VOID_RATIO_TOLERANCE}): {advice}"
        ));
    }
    (!out.is_empty()).then(|| out.join("\n"))
}

/// How close to its target void ratio a compaction must end for summary.json to call the target
/// met (and for `conbal run` not to warn).
pub const VOID_RATIO_TOLERANCE: f64 = 0.01;

/// What summary.json says of what a finished stage measured: `k0` (σ3/σ1 at its end) for a
/// consolidation stage, `cycles_to_liquefaction` for an undrained cyclic stage.
fn stage_results(
    st: &conbal_core::program::Stage,
    e: &conbal_core::program::Ended,
    w: &conbal_core::state::World,
    j: &mut serde_json::Value,
) {
    use conbal_core::program::StageKind;
    let dim = w.dim();
    if let StageKind::Compact(c) = &st.kind {
        if let Some(t) = c.target_porosity(w) {
            let target = t / (1.0 - t);
            j["target_void_ratio"] = serde_json::json!(target);
            j["target_met"] =
                serde_json::json!((e.void_ratio - target).abs() <= VOID_RATIO_TOLERANCE);
        }
    }
    if matches!(
        st.kind,
        StageKind::Oedometer(_) | StageKind::Anisotropic(_) | StageKind::Isotropic(_)
    ) {
        j["k0"] = serde_json::json!(conbal_core::math::principal_ratio(&e.stress, dim));
    }
    if let (StageKind::Cyclic(c), Some(l)) = (&st.kind, &e.liquefaction) {
        if c.undrained {
            use conbal_core::program::stages::{
                LIQUEFACTION_DOUBLE_AMPLITUDE, LIQUEFACTION_RU, LIQUEFACTION_SINGLE_AMPLITUDE,
            };
            j["cycles_to_liquefaction"] = serde_json::json!({
                "ru": l.ru,
                "double_amplitude": l.double_amplitude,
                "single_amplitude": l.single_amplitude,
                "criteria": {
                    "ru": LIQUEFACTION_RU,
                    "double_amplitude": LIQUEFACTION_DOUBLE_AMPLITUDE,
                    "single_amplitude": LIQUEFACTION_SINGLE_AMPLITUDE,
                },
            });
        }
    }
}

/// What summary.json says of a stage beside its end: its `type`, and for a cyclic stage its
/// direction (Voigt components of the unit direction) and what its legs reverse at, which the
/// plots read.
fn stage_info(st: &conbal_core::program::Stage) -> serde_json::Value {
    use conbal_core::program::{CyclicAmplitude, StageKind};
    let kind = match &st.kind {
        StageKind::Compact(_) => "compaction",
        StageKind::Isotropic(_) => "isotropic",
        StageKind::Anisotropic(_) => "anisotropic",
        StageKind::Oedometer(_) => "oedometer",
        StageKind::Shear(_) => "shear",
        StageKind::Triaxial(_) => "triaxial",
        StageKind::Strain(_) => "strain",
        StageKind::Cyclic(_) => "cyclic",
        StageKind::YieldLocus(_) => "yield-locus",
        StageKind::DynamicProperties(_) => "dynamic-properties",
        StageKind::Stiffness(_) => "stiffness",
    };
    let mut j = serde_json::json!({ "type": kind });
    if let StageKind::Cyclic(c) = &st.kind {
        let d: Vec<f64> = conbal_core::math::VOIGT
            .iter()
            .map(|&(a, b)| conbal_core::math::get(&c.direction, a, b))
            .collect();
        j["direction"] = serde_json::json!(d);
        j["drainage"] = serde_json::json!(if c.undrained { "undrained" } else { "drained" });
        let (control, key, v) = match c.amplitude {
            CyclicAmplitude::Strain(a) => ("strain", "amplitude", a),
            CyclicAmplitude::Stress(t) => ("stress", "stress_amplitude", t),
            CyclicAmplitude::StressRatio { ratio, .. } => ("stress", "cyclic_stress_ratio", ratio),
            CyclicAmplitude::MeanStressRatio(r) => ("stress", "mean_stress_ratio", r),
        };
        j["control"] = serde_json::json!(control);
        j[key] = serde_json::json!(v);
    }
    j
}

/// The test suite's fault on one rank alone: with `CONBAL_TEST_FAIL_RANK=R` (the MPI tests
/// only), rank R panics after step 100, so that a failure the other ranks do not share can be
/// checked to end every rank instead of leaving them waiting.
fn fail_point(run: &Run) {
    static RANK: std::sync::OnceLock<Option<usize>> = std::sync::OnceLock::new();
    let Some(part) = &run.world.part else { return };
    let fail = RANK.get_or_init(|| {
        std::env::var("CONBAL_TEST_FAIL_RANK")
            .ok()
            .and_then(|v| v.parse().ok())
    });
    if *fail == Some(part.rank()) && run.world.step > 100 {
        panic!(
            "CONBAL_TEST_FAIL_RANK: a failure on rank {} alone",
            part.rank()
        );
    }
}

impl Writer {
    /// Whether the run stops after this step: the step `stop_at` asked for was reached, or a
    /// signal came (on any rank: agreed by [`settle`]).
    fn stop_due(&self, run: &Run) -> bool {
        self.stop_at.is_some_and(|s| run.world.step >= s) || crate::interrupt::received().is_some()
    }

    /// The outputs after a step.
    fn after_step(&mut self, run: &Run) -> Result<()> {
        let step = run.world.step;
        if self.row_due(run) {
            self.row(run)?;
        }
        if self.cfg.checkpoint_every > 0 && step.is_multiple_of(self.cfg.checkpoint_every) {
            self.checkpoint(run, &format!("step-{step}.ckpt"))?;
        }
        if step.is_multiple_of(100) && self.is_root() {
            self.bar.update(run);
            if let Some(s) = &self.share {
                let f = crate::progress::run_fraction(run);
                s.store(f.to_bits(), std::sync::atomic::Ordering::Relaxed);
            }
        }
        Ok(())
    }

    /// The outputs at the end of stage `index`.
    fn after_stage(&mut self, run: &Run, index: usize) -> Result<()> {
        // The row of a stage's final state is labelled with that stage.
        let row = history::row_of_stage(run, index);
        if let Some(h) = self.history.as_mut() {
            h.write_all(row.as_bytes())?;
        }
        let name = run.stages[index].name.replace(
            |c: char| !c.is_ascii_alphanumeric() && c != '-' && c != '_',
            "_",
        );
        let number = run.number(index);
        self.checkpoint(run, &format!("stage-{number}-{name}.ckpt"))?;
        if let Some(msg) = compaction_report(run, index) {
            self.println(&msg);
        }
        if self.cfg.stats {
            write_stats(
                &run.world,
                &self.dir.join(format!("stats-stage-{number}-{name}")),
                self.is_root(),
            )?;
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
        let flow = r.map(|()| {
            if self.stop_due(run) {
                Flow::Stop
            } else {
                Flow::Continue
            }
        });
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
        self.on_root(run, |w| Ok(write_loci(&w.dir, dim, loci)?))
    }

    fn experiment(
        &mut self,
        run: &Run,
        index: usize,
        result: &conbal_core::program::Experiment,
    ) -> Result<(), BoxError> {
        self.on_root(run, |w| {
            Ok(super::experiment::write(&w.dir, run, index, result)?)
        })
    }

    fn stage_end(&mut self, run: &Run, index: usize) -> Result<Flow, BoxError> {
        let r = self.after_stage(run, index).map_err(BoxError::from);
        let flow = r.map(|()| {
            if self.stop_due(run) {
                Flow::Stop
            } else {
                Flow::Continue
            }
        });
        settle(&run.world, flow)
    }
}
