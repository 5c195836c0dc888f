//! `conbal`: discrete element simulation of granular soil in a periodic cell (TRUBAL + CONTACT).

mod bench;
mod output;
mod report;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use conbal_core::step::Pipeline;
use output::{read_checkpoint, Writer};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// The built-in quick start (the same text as `scenarios/quickstart.toml`).
const QUICKSTART: &str = include_str!("../../../scenarios/quickstart.toml");

#[derive(Parser)]
#[command(
    name = "conbal",
    version,
    about = "Discrete element simulation of granular soil: periodic cells, stress paths, Hertz–Mindlin contacts"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a scenario (without one: the built-in 2D quick start).
    Run {
        /// Scenario file (TOML).
        scenario: Option<PathBuf>,
        /// Output folder (default: a folder named after the scenario).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Worker threads (default: all cores). Results do not depend on it.
        #[arg(long)]
        threads: Option<usize>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// Stop after this step, leaving a checkpoint (for testing resume).
        #[arg(long, hide = true)]
        stop_at: Option<u64>,
    },
    /// Drive one contact along a path of segments (the single-contact laboratory).
    Contact {
        /// Laboratory file (TOML).
        path: PathBuf,
        /// Output folder for `contact.csv` (default: a folder named after the file).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Micromechanical statistics of a checkpointed state: stats.json and one CSV per distribution.
    Stats {
        /// Checkpoint file (`*.ckpt`).
        checkpoint: PathBuf,
        /// Output folder (default: `stats` beside the checkpoint).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Force-chain picture of a checkpointed state (2D; a mid-plane slice of a 3D state).
    Picture {
        /// Checkpoint file (`*.ckpt`).
        checkpoint: PathBuf,
        /// Picture file, `.svg` or `.png`.
        #[arg(long)]
        out: PathBuf,
        /// Pixels on the longer side.
        #[arg(long, default_value_t = 1000)]
        size: u32,
        /// Draw sliding contacts in red.
        #[arg(long)]
        sliding: bool,
        /// Fill spheres by size (light grey smallest to light blue largest).
        #[arg(long)]
        sizes: bool,
    },
    /// Plots of a run folder (`history.csv`) or of a laboratory folder (`contact.csv`), as PNG and
    /// SVG in `DIR/plots`.
    Plot {
        /// Run or laboratory output folder.
        dir: PathBuf,
    },
    /// VTK XML files for ParaView: particles and contacts of each checkpoint, and `run.pvd`.
    Vtk {
        /// Checkpoint files (`*.ckpt`), in the order of the animation.
        #[arg(required = true)]
        checkpoints: Vec<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// A self-contained `report.html` of a run folder: summary, plots, pictures and statistics.
    Report {
        /// Run output folder.
        dir: PathBuf,
    },
    /// Validate a scenario without running it.
    Check {
        /// Scenario file (TOML).
        scenario: PathBuf,
    },
    /// Continue a run from a checkpoint.
    Resume {
        /// Checkpoint file (`*.ckpt`).
        checkpoint: PathBuf,
        /// Output folder (default: the checkpoint's folder; its history is kept up to the checkpoint).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Worker threads.
        #[arg(long)]
        threads: Option<usize>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Speed benchmark: µs per contact-step on the reference 3D triaxial problem and the 2D quick start.
    Bench(bench::BenchArgs),
}

/// Bad user input: exit code 2.
#[derive(Debug)]
struct InputError(String);
impl std::fmt::Display for InputError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for InputError {}

fn load(path: Option<&Path>) -> Result<(conbal_scenario::Scenario, String)> {
    let (text, file, base) = match path {
        None => (
            QUICKSTART.to_string(),
            "quickstart.toml".to_string(),
            PathBuf::from("."),
        ),
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| {
                InputError(format!("{}: cannot read the scenario ({e})", p.display()))
            })?;
            let base = p.parent().map(Path::to_path_buf).unwrap_or_default();
            (text, p.display().to_string(), base)
        }
    };
    let sc = conbal_scenario::parse(&text, &file, &base).map_err(|e| InputError(e.to_string()))?;
    Ok((sc, text))
}

fn threads(n: Option<usize>) -> Result<usize> {
    let n = match n {
        Some(0) => {
            return Err(InputError("--threads 0: the number of threads must be ≥ 1".into()).into())
        }
        Some(n) => n,
        None => std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1),
    };
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build_global()
        .ok();
    Ok(n)
}

fn execute(mut run: conbal_core::program::Run, mut writer: Writer, threads: usize) -> Result<()> {
    let t0 = std::time::Instant::now();
    if run.world.step == 0 {
        writer.row(&run)?;
        let pk = conbal_core::packing::to_csv(&run.world.cell, &run.world.particles);
        output::write_atomic(&writer.dir.join("packing-initial.csv"), pk.as_bytes())?;
    }
    let mut pipe = Pipeline::new();
    let res = run.run(&mut pipe, &mut writer);
    let wall = t0.elapsed().as_secs_f64();
    if let Err(e) = res {
        let path = writer.checkpoint(&run, "failed.ckpt").ok();
        writer.summary(&run, wall, threads).ok();
        return Err(anyhow::anyhow!("{e}")).with_context(|| {
            format!(
                "run stopped at step {}{}",
                run.world.step,
                path.map(|p| format!("; state saved in {}", p.display()))
                    .unwrap_or_default()
            )
        });
    }
    if run.finished() {
        let pk = conbal_core::packing::to_csv(&run.world.cell, &run.world.particles);
        output::write_atomic(&writer.dir.join("packing-final.csv"), pk.as_bytes())?;
    } else {
        writer.checkpoint(&run, &format!("step-{}.ckpt", run.world.step))?;
    }
    writer.summary(&run, wall, threads)?;
    if !writer_quiet() {
        eprintln!(
            "conbal: {} steps in {:.1} s; outputs in {}",
            run.world.step,
            wall,
            writer.dir.display()
        );
    }
    Ok(())
}

fn writer_quiet() -> bool {
    std::env::var_os("CONBAL_QUIET").is_some()
}

fn real_main(cli: Cli) -> Result<()> {
    match cli.cmd {
        Cmd::Check { scenario } => {
            let (sc, _) = load(Some(&scenario))?;
            let run = sc.build().map_err(|e| InputError(e.to_string()))?;
            println!(
                "{}: ok ({}D, {} stages)",
                scenario.display(),
                sc.dim.n(),
                run.stages.len()
            );
            Ok(())
        }
        Cmd::Run {
            scenario,
            out,
            threads: t,
            quiet,
            stop_at,
        } => {
            let (sc, text) = load(scenario.as_deref())?;
            let n = threads(t)?;
            let run = sc.build().map_err(|e| InputError(e.to_string()))?;
            let dir = out.unwrap_or_else(|| PathBuf::from(&sc.name));
            let mut w = Writer::new(
                &dir,
                sc.output.clone(),
                sc.name.clone(),
                text.clone(),
                None,
                quiet,
            )?;
            output::write_atomic(&dir.join("scenario.toml"), text.as_bytes())?;
            w.stop_at = stop_at;
            execute(run, w, n)
        }
        Cmd::Resume {
            checkpoint,
            out,
            threads: t,
            quiet,
        } => {
            let ck = read_checkpoint(&checkpoint).map_err(|e| InputError(format!("{e:#}")))?;
            let n = threads(t)?;
            let dir = out.unwrap_or_else(|| {
                checkpoint
                    .parent()
                    .map(Path::to_path_buf)
                    .unwrap_or_default()
            });
            let w = Writer::new(
                &dir,
                ck.output.clone(),
                ck.name.clone(),
                ck.scenario.clone(),
                Some(ck.run.world.step),
                quiet,
            )?;
            execute(ck.run, w, n)
        }
        Cmd::Bench(args) => bench::run(args),
        Cmd::Contact { path, out } => contact(&path, out),
        Cmd::Picture {
            checkpoint,
            out,
            size,
            sliding,
            sizes,
        } => {
            let ck = read_checkpoint(&checkpoint).map_err(|e| InputError(format!("{e:#}")))?;
            if !(100..=20000).contains(&size) {
                return Err(InputError(format!("--size {size}: pixels in [100, 20000]")).into());
            }
            let ext = out.extension().and_then(|e| e.to_str()).unwrap_or("");
            if !matches!(ext, "svg" | "png") {
                return Err(InputError(format!(
                    "--out {}: the picture must end in .svg or .png",
                    out.display()
                ))
                .into());
            }
            let scene = conbal_stats::picture::scene(&ck.run.world);
            let style = conbal_stats::picture::Style { sliding, sizes };
            conbal_stats::picture::draw_with(&scene, &out, size, &style)
                .map_err(anyhow::Error::msg)?;
            println!(
                "conbal picture: {} spheres, {} bars; {}",
                scene.discs.len(),
                scene.bars.len(),
                out.display()
            );
            Ok(())
        }
        Cmd::Plot { dir } => {
            use conbal_stats::plot;
            let (figs, src) = if dir.join("history.csv").exists() {
                let f = dir.join("history.csv");
                let t = report::read_table(&f).map_err(InputError)?;
                let (dim, names) = report::run_meta(&dir, &t);
                let mut figs = plot::run_figures(&t, dim, &names)
                    .map_err(|e| InputError(format!("{}: {e}", f.display())))?;
                figs.extend(report::loci_figure(&dir, dim).map_err(InputError)?);
                (figs, f)
            } else if dir.join("contact.csv").exists() {
                let f = dir.join("contact.csv");
                let t = report::read_table(&f).map_err(InputError)?;
                let figs = plot::contact_figures(&t)
                    .map_err(|e| InputError(format!("{}: {e}", f.display())))?;
                (figs, f)
            } else {
                return Err(InputError(format!(
                    "{}: neither history.csv nor contact.csv is there",
                    dir.display()
                ))
                .into());
            };
            let out = dir.join("plots");
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let mut n = 0;
            for f in &figs {
                n += plot::write(f, &out).map_err(anyhow::Error::msg)?.len();
            }
            println!(
                "conbal plot: {n} files from {}; {}",
                src.display(),
                out.display()
            );
            Ok(())
        }
        Cmd::Report { dir } => {
            if !dir.join("history.csv").exists() {
                return Err(InputError(format!(
                    "{}: not a run folder (no history.csv)",
                    dir.display()
                ))
                .into());
            }
            let out = report::write(&dir)?;
            println!("conbal report: {}", out.display());
            Ok(())
        }
        Cmd::Vtk { checkpoints, out } => {
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let mut entries = Vec::new();
            for ck in &checkpoints {
                let c = read_checkpoint(ck).map_err(|e| InputError(format!("{e:#}")))?;
                let stem = ck
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_else(|| "state".into());
                let [pp, pc] = conbal_stats::vtk::write_state(&c.run.world, &out, &stem)
                    .map_err(anyhow::Error::msg)?;
                let name = |p: &Path| {
                    p.file_name()
                        .unwrap_or_default()
                        .to_string_lossy()
                        .into_owned()
                };
                entries.push((c.run.world.time, name(&pp), name(&pc)));
            }
            output::write_atomic(
                &out.join("run.pvd"),
                conbal_stats::vtk::pvd(&entries).as_bytes(),
            )?;
            println!(
                "conbal vtk: {} states; open {} in ParaView",
                entries.len(),
                out.join("run.pvd").display()
            );
            Ok(())
        }
        Cmd::Stats { checkpoint, out } => {
            let ck = read_checkpoint(&checkpoint).map_err(|e| InputError(format!("{e:#}")))?;
            let dir = out.unwrap_or_else(|| {
                checkpoint
                    .parent()
                    .map(Path::to_path_buf)
                    .unwrap_or_default()
                    .join("stats")
            });
            let st = output::write_stats(&ck.run.world, &dir)?;
            println!(
                "conbal stats: {} contacts, cn {:.3}, cn_mech {:.3}, sliding {:.3}; {}",
                st.contacts,
                st.cn,
                st.cn_mech,
                st.sliding_fraction,
                dir.display()
            );
            Ok(())
        }
    }
}

/// `conbal contact`: parse, drive, write `contact.csv` atomically.
fn contact(path: &Path, out: Option<PathBuf>) -> Result<()> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| InputError(format!("{}: cannot read the file ({e})", path.display())))?;
    let file = path.display().to_string();
    let lab = conbal_scenario::contact::parse_contact(&text, &file)
        .map_err(|e| InputError(e.to_string()))?;
    let rows = conbal_core::lab::run(&lab.law, &lab.pair, &lab.segments)
        .map_err(|e| InputError(format!("{file}: {e}")))?;
    let dir = out.unwrap_or_else(|| {
        PathBuf::from(
            path.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "contact".into()),
        )
    });
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut csv = String::from("segment,increment,overlap,disp_t1,disp_t2,fn,ft1,ft2,dissipated\n");
    for r in &rows {
        csv.push_str(&format!(
            "{},{},{:e},{:e},{:e},{:e},{:e},{:e},{:e}\n",
            r.segment,
            r.increment,
            r.overlap,
            r.disp_t[0],
            r.disp_t[1],
            r.fn_,
            r.ft[0],
            r.ft[1],
            r.dissipated
        ));
    }
    output::write_atomic(&dir.join("contact.csv"), csv.as_bytes())?;
    println!(
        "conbal contact: {} increments; {}",
        rows.len(),
        dir.join("contact.csv").display()
    );
    Ok(())
}

fn main() -> ExitCode {
    // Output piped into a program that stops reading (`conbal bench | head`) ends conbal quietly,
    // as for other command-line tools, instead of a panic on the failed write.
    #[cfg(unix)]
    // SAFETY: restoring the default action of SIGPIPE before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    match real_main(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("conbal: error: {e:#}");
            if e.downcast_ref::<InputError>().is_some() {
                ExitCode::from(2)
            } else {
                ExitCode::from(1)
            }
        }
    }
}
