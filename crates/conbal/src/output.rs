//! Outputs of a run: `history.csv`, `summary.json`, checkpoints (atomic), the progress bar.

use anyhow::{bail, Context, Result};
use conbal_core::math::{gamma_invariant, get, mean_normal, tau_invariant, Dim};
use conbal_core::program::{Flow, Observer, Run};
use conbal_scenario::OutputConfig;
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Columns of `history.csv`, in order.
pub const COLUMNS: &str = "stage,step,time,e11,e22,e33,e12,e13,e23,s11,s22,s33,s12,s13,s23,p,tau_oct,gamma_oct,ev,porosity,contacts,cn,cn_mech,sliding_fraction,unbalanced,dt,w_boundary,e_elastic,e_kinetic,d_friction,d_damping,d_viscous";

const MAGIC: &[u8; 8] = b"CONBALCK";
/// Checkpoint format; bumped whenever the serialized state changes. The benchmark's cached states
/// carry it in their file names, so a changed state is never decoded from a stale cache.
pub(crate) const FORMAT: u32 = 7;

/// What a checkpoint file holds.
#[derive(Serialize, Deserialize)]
pub struct Checkpoint {
    /// Scenario name.
    pub name: String,
    /// Output settings of the run.
    pub output: OutputConfig,
    /// The scenario text the run came from.
    pub scenario: String,
    /// The run.
    pub run: Run,
}

/// Writes `bytes` to `path` atomically: a temporary file in the same folder, fsync, rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    {
        let mut f = std::fs::File::create(&tmp)
            .with_context(|| format!("cannot write {}", tmp.display()))?;
        f.write_all(bytes)?;
        f.sync_all()?;
    }
    std::fs::rename(&tmp, path)
        .with_context(|| format!("cannot rename {} to {}", tmp.display(), path.display()))?;
    Ok(())
}

/// Serializes a checkpoint.
pub fn encode_checkpoint(c: &Checkpoint) -> Result<Vec<u8>> {
    let mut out = MAGIC.to_vec();
    out.extend_from_slice(&FORMAT.to_le_bytes());
    out.extend(postcard::to_stdvec(c).context("cannot encode checkpoint")?);
    Ok(out)
}

/// Reads a checkpoint file.
pub fn read_checkpoint(path: &Path) -> Result<Checkpoint> {
    let bytes = std::fs::read(path)
        .with_context(|| format!("cannot read checkpoint {}", path.display()))?;
    if bytes.len() < 12 || &bytes[..8] != MAGIC {
        bail!("{} is not a conbal checkpoint", path.display());
    }
    let v = u32::from_le_bytes(bytes[8..12].try_into().unwrap_or([0; 4]));
    if v != FORMAT {
        bail!(
            "{}: checkpoint format {v}, this conbal reads format {FORMAT}",
            path.display()
        );
    }
    postcard::from_bytes(&bytes[12..])
        .with_context(|| format!("{}: corrupt checkpoint", path.display()))
}

/// Statistics of a state into `dir`: `stats.json`, one CSV per distribution, `stats.png`/`.svg`.
pub fn write_stats(w: &conbal_core::state::World, dir: &Path) -> Result<conbal_stats::Stats> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let st = conbal_stats::stats(w, &conbal_stats::Options::default());
    write_atomic(
        &dir.join("stats.json"),
        serde_json::to_string_pretty(&st)?.as_bytes(),
    )?;
    for (name, h) in [
        ("contact_angle.csv", &st.contact_angle),
        ("mobilized_angle.csv", &st.mobilized),
        ("normal_force.csv", &st.normal_force),
    ] {
        write_atomic(&dir.join(name), conbal_stats::histogram_csv(h).as_bytes())?;
    }
    let mut z = String::from("contacts,particles\n");
    for (k, n) in st.coordination.iter().enumerate() {
        z.push_str(&format!("{k},{n}\n"));
    }
    write_atomic(&dir.join("coordination.csv"), z.as_bytes())?;
    conbal_stats::figure::write(&st, dir).map_err(anyhow::Error::msg)?;
    Ok(st)
}

/// One `history.csv` row of the current state.
pub fn history_row(run: &Run) -> String {
    let w = &run.world;
    let dim = w.dim();
    let e = &w.strain;
    let s = &w.measures.stress;
    let (cn, cn_mech) = conbal_stats::coordination(w);
    let contacts = w.measures.contacts;
    let ev = match dim {
        Dim::Three => e.x_axis.x + e.y_axis.y + e.z_axis.z,
        Dim::Two => e.x_axis.x + e.y_axis.y,
    };
    let stage = (run.progress.stage + 1).min(run.stages.len());
    let sliding = if contacts > 0 {
        w.measures.sliding as f64 / contacts as f64
    } else {
        0.0
    };
    let en = &w.energy;
    let mut row = format!("{stage},{},{}", w.step, w.time);
    for (a, b) in conbal_core::math::VOIGT {
        row.push_str(&format!(",{}", get(e, a, b)));
    }
    for (a, b) in conbal_core::math::VOIGT {
        row.push_str(&format!(",{}", get(s, a, b)));
    }
    row.push_str(&format!(
        ",{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
        mean_normal(s, dim),
        tau_invariant(s, dim),
        gamma_invariant(e, dim),
        ev,
        w.porosity(),
        contacts,
        cn,
        cn_mech,
        sliding,
        w.measures.unbalanced,
        w.dt,
        en.boundary_work,
        w.elastic_energy(),
        en.kinetic,
        en.friction,
        en.local_damping,
        en.viscous
    ));
    row
}

/// Writes outputs as the run goes.
pub struct Writer {
    /// Output folder.
    pub dir: PathBuf,
    /// Output settings.
    pub cfg: OutputConfig,
    /// Scenario name.
    pub name: String,
    /// Scenario text.
    pub scenario: String,
    history: std::io::BufWriter<std::fs::File>,
    bar: Option<ProgressBar>,
    bar_stage: usize,
    /// Step and time at which the current bar started (for the rate in steps/s).
    bar_start: (u64, std::time::Instant),
    quiet: bool,
    /// Stop after this step (tests of resume).
    pub stop_at: Option<u64>,
    loci: LociSink,
}

impl Writer {
    /// Opens the history (appending after `keep_until` rows when resuming).
    pub fn new(
        dir: &Path,
        cfg: OutputConfig,
        name: String,
        scenario: String,
        resume_step: Option<u64>,
        quiet: bool,
    ) -> Result<Writer> {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create output folder {}", dir.display()))?;
        let path = dir.join("history.csv");
        let mut kept = String::new();
        if let Some(step) = resume_step {
            if let Ok(old) = std::fs::read_to_string(&path) {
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
        let f = std::fs::File::create(&path)
            .with_context(|| format!("cannot write {}", path.display()))?;
        let mut history = std::io::BufWriter::new(f);
        writeln!(history, "{COLUMNS}")?;
        history.write_all(kept.as_bytes())?;
        let loci = LociSink {
            dir: dir.join("loci"),
            every: cfg.every.clamp(1, 10),
            stats: cfg.stats,
            name: name.clone(),
            output: cfg.clone(),
            scenario: scenario.clone(),
        };
        Ok(Writer {
            dir: dir.to_path_buf(),
            cfg,
            name,
            scenario,
            history,
            bar: None,
            bar_stage: usize::MAX,
            bar_start: (0, std::time::Instant::now()),
            quiet,
            stop_at: None,
            loci,
        })
    }

    /// Writes a history row now.
    pub fn row(&mut self, run: &Run) -> Result<()> {
        self.history.write_all(history_row(run).as_bytes())?;
        Ok(())
    }

    /// Writes a checkpoint `file` in the output folder.
    pub fn checkpoint(&mut self, run: &Run, file: &str) -> Result<PathBuf> {
        self.history.flush()?;
        let c = Checkpoint {
            name: self.name.clone(),
            output: self.cfg.clone(),
            scenario: self.scenario.clone(),
            run: run.clone(),
        };
        let path = self.dir.join(file);
        write_atomic(&path, &encode_checkpoint(&c)?)?;
        if self.cfg.vtk {
            self.vtk(run, file.trim_end_matches(".ckpt"))?;
        }
        Ok(path)
    }

    /// The VTK pair of the current state in `vtk/`, and `vtk/run.pvd` listing every pair so far
    /// (entries of an earlier, resumed run are kept up to the current time).
    fn vtk(&mut self, run: &Run, stem: &str) -> Result<()> {
        let dir = self.dir.join("vtk");
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let [pp, pc] =
            conbal_stats::vtk::write_state(&run.world, &dir, stem).map_err(anyhow::Error::msg)?;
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

    fn update_bar(&mut self, run: &Run) {
        if self.quiet || run.finished() {
            return;
        }
        if self.bar_stage != run.progress.stage {
            if let Some(b) = self.bar.take() {
                b.finish_and_clear();
            }
            let b = ProgressBar::new(1000);
            b.set_style(
                ProgressStyle::with_template(
                    "{prefix:>18} [{bar:30}] {percent:>3}% {msg} ({elapsed})",
                )
                .unwrap_or_else(|_| ProgressStyle::default_bar())
                .progress_chars("=> "),
            );
            let st = &run.stages[run.progress.stage];
            b.set_prefix(format!("{} {}", run.progress.stage + 1, st.name));
            self.bar = Some(b);
            self.bar_stage = run.progress.stage;
            self.bar_start = (run.world.step, std::time::Instant::now());
        }
        if let Some(b) = &self.bar {
            let w = &run.world;
            let dim = w.dim();
            let p = mean_normal(&w.measures.stress, dim);
            let frac = run.stage_fraction().unwrap_or_else(|| {
                // Stress-target stages: closeness of p to the target.
                match &run.stages[run.progress.stage].kind {
                    conbal_core::program::StageKind::Isotropic { stress }
                    | conbal_core::program::StageKind::Compact {
                        pressure: stress, ..
                    } => (p / stress).clamp(0.0, 1.0),
                    _ => 0.0,
                }
            });
            b.set_position((frac * 1000.0) as u64);
            let secs = self.bar_start.1.elapsed().as_secs_f64();
            let rate = if secs > 0.0 {
                (w.step - self.bar_start.0) as f64 / secs
            } else {
                0.0
            };
            b.set_message(format!(
                "step {} ({:.0}/s) p {:.1} kPa γ {:.3} % n {:.4} unbal {:.3}",
                w.step,
                rate,
                p / 1e3,
                100.0 * gamma_invariant(&run.stage_strain(), dim),
                w.porosity(),
                w.measures.unbalanced
            ));
        }
    }

    /// Writes `summary.json`.
    pub fn summary(&mut self, run: &Run, wall: f64, threads: usize) -> Result<()> {
        self.history.flush()?;
        if let Some(b) = self.bar.take() {
            b.finish_and_clear();
        }
        let w = &run.world;
        let dim = w.dim();
        let (cn, cn_mech) = conbal_stats::coordination(w);
        let stages: Vec<_> = run
            .progress
            .ended
            .iter()
            .map(|(n, r, s)| serde_json::json!({"name": n, "ended_by": format!("{r:?}"), "steps": s}))
            .collect();
        let en = &w.energy;
        let j = serde_json::json!({
            "name": self.name,
            "dimension": dim.n(),
            "particles": w.particles.len(),
            "contacts": w.measures.contacts,
            "porosity": w.porosity(),
            "p": mean_normal(&w.measures.stress, dim),
            "tau_oct": tau_invariant(&w.measures.stress, dim),
            "cn": cn,
            "cn_mech": cn_mech,
            "steps": w.step,
            "time": w.time,
            "time_step": w.dt,
            "wall_seconds": wall,
            "threads": threads,
            "thickness": if dim == Dim::Two { Some(w.cell.thickness) } else { None },
            "stress_volume": w.cell.volume(),
            "finished": run.finished(),
            "stages": stages,
            "energy": {
                "boundary_work": en.boundary_work,
                "elastic": w.elastic_energy(),
                "kinetic": en.kinetic,
                "friction": en.friction,
                "local_damping": en.local_damping,
                "viscous": en.viscous,
            },
        });
        let text = serde_json::to_string_pretty(&j)? + "\n";
        write_atomic(&self.dir.join("summary.json"), text.as_bytes())
    }
}

/// Where the branches of yield-locus stages write: `loci/locus-N/NAME.csv` (history rows every
/// `every` steps and at the end) and `loci/locus-N/stats-LABEL/` (statistics at points 1, 2, O
/// and every yield point).
pub struct LociSink {
    dir: PathBuf,
    every: u64,
    stats: bool,
    /// What the point checkpoints carry besides the state.
    name: String,
    output: OutputConfig,
    scenario: String,
}

struct BranchWriter {
    path: PathBuf,
    every: u64,
    out: Option<std::io::BufWriter<std::fs::File>>,
}

impl BranchWriter {
    fn write(&mut self, run: &Run) -> Result<()> {
        if self.out.is_none() {
            if let Some(d) = self.path.parent() {
                std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
            }
            let f = std::fs::File::create(&self.path)
                .with_context(|| format!("cannot write {}", self.path.display()))?;
            let mut w = std::io::BufWriter::new(f);
            writeln!(w, "{COLUMNS}")?;
            self.out = Some(w);
        }
        if let Some(w) = self.out.as_mut() {
            w.write_all(history_row(run).as_bytes())?;
        }
        Ok(())
    }
}

impl Observer for BranchWriter {
    fn step(&mut self, run: &Run) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        if self.out.is_none() || run.progress.stage_steps.is_multiple_of(self.every) {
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

impl conbal_core::program::locus::LocusObserver for LociSink {
    fn branch(&self, locus: usize, name: &str) -> Box<dyn Observer + Send> {
        Box::new(BranchWriter {
            path: self
                .dir
                .join(format!("locus-{locus}"))
                .join(format!("{name}.csv")),
            every: self.every,
            out: None,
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
            write_stats(&run.world, &here.join(format!("stats-{label}")))
                .map_err(|e| e.to_string())?;
        }
        // The states at points 1, 2 and O′, for pictures (`conbal picture`) and later analysis.
        if matches!(label, "1" | "2" | "O") {
            std::fs::create_dir_all(&here).map_err(|e| e.to_string())?;
            let c = Checkpoint {
                name: self.name.clone(),
                output: self.output.clone(),
                scenario: self.scenario.clone(),
                run: run.clone(),
            };
            write_atomic(
                &here.join(format!("point-{label}.ckpt")),
                &encode_checkpoint(&c).map_err(|e| e.to_string())?,
            )
            .map_err(|e| e.to_string())?;
        }
        Ok(())
    }
}

/// Header of `loci.csv`.
pub const LOCI_COLUMNS: &str =
    "locus,level,direction_1,direction_2,probe,angle_deg,strain_1,strain_2,stress_1,stress_2,p";
/// Header of `loci-summary.csv`.
pub const LOCI_SUMMARY_COLUMNS: &str = "locus,level,direction_1,direction_2,origin_1,origin_2,point1_1,point1_2,point2_1,point2_2,width_along,width_across";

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
pub fn write_loci(dir: &Path, dim: Dim, loci: &[conbal_core::program::locus::Locus]) -> Result<()> {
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
    merge_loci(&path, LOCI_COLUMNS, first, &rows)?;
    merge_loci(
        &dir.join("loci-summary.csv"),
        LOCI_SUMMARY_COLUMNS,
        first,
        &summary,
    )?;
    if let Some(fig) = crate::report::loci_figure(dir, dim).map_err(anyhow::Error::msg)? {
        conbal_stats::plot::write(&fig, dir).map_err(anyhow::Error::msg)?;
    }
    Ok(())
}

impl Observer for Writer {
    fn step(&mut self, run: &Run) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        let step = run.world.step;
        if step.is_multiple_of(self.cfg.every) {
            self.row(run)?;
        }
        if self.cfg.checkpoint_every > 0 && step.is_multiple_of(self.cfg.checkpoint_every) {
            self.checkpoint(run, &format!("step-{step}.ckpt"))?;
        }
        if step.is_multiple_of(100) {
            self.update_bar(run);
        }
        if self.stop_at.is_some_and(|s| step >= s) {
            return Ok(Flow::Stop);
        }
        Ok(Flow::Continue)
    }

    fn branches(&self) -> Option<&dyn conbal_core::program::locus::LocusObserver> {
        Some(&self.loci)
    }

    fn loci(
        &mut self,
        run: &Run,
        _index: usize,
        loci: &[conbal_core::program::locus::Locus],
    ) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
        write_loci(&self.dir, run.world.dim(), loci)?;
        Ok(())
    }

    fn stage_end(
        &mut self,
        run: &Run,
        index: usize,
    ) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        // The row of a stage's final state is labelled with that stage.
        let mut row = history_row(run);
        if let Some(pos) = row.find(',') {
            row.replace_range(..pos, &(index + 1).to_string());
        }
        self.history.write_all(row.as_bytes())?;
        let name = run.stages[index].name.replace(
            |c: char| !c.is_ascii_alphanumeric() && c != '-' && c != '_',
            "_",
        );
        self.checkpoint(run, &format!("stage-{}-{}.ckpt", index + 1, name))?;
        if self.cfg.stats {
            write_stats(
                &run.world,
                &self.dir.join(format!("stats-stage-{}-{}", index + 1, name)),
            )?;
        }
        if self.stop_at.is_some_and(|s| run.world.step >= s) {
            return Ok(Flow::Stop);
        }
        Ok(Flow::Continue)
    }
}
