//! `conbal`: discrete element simulation of granular soil in a periodic cell (TRUBAL + CONTACT).
//! The command line over the library's subcommands ([`conbal::cmd`]).

use anyhow::Result;
use clap::{Parser, Subcommand};
use conbal::{cmd, interrupt, InputError};
use std::path::PathBuf;
use std::process::ExitCode;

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
        /// Replace an earlier run in the output folder (its files are removed first).
        #[arg(long)]
        force: bool,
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
        /// 3D: cut at this fraction of the third cell vector, in [0, 1) (default 0.5, the
        /// mid-plane).
        #[arg(long)]
        slice: Option<f64>,
        /// Only the window S1FROM,S2FROM,S1TO,S2TO of the first two cell vectors, in fractions
        /// of them (e.g. 0,0,0.2,0.2: a fifth of each side), for readable pictures of large
        /// states.
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
        window: Option<Vec<f64>>,
    },
    /// Plots of a run folder (`history.csv`) or of a laboratory folder (`contact.csv`), as PNG and
    /// SVG in `DIR/plots`; with several run folders, also their critical states in one e–log p′
    /// figure in `--out`.
    Plot {
        /// Run or laboratory output folders.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Where the figure comparing several runs goes (needed with several folders).
        #[arg(long)]
        out: Option<PathBuf>,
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
        /// Stop after this step, leaving a checkpoint (for testing resume).
        #[arg(long, hide = true)]
        stop_at: Option<u64>,
    },
    /// A parameter study: a base scenario run at every combination of the values given to some
    /// of its keys (`[vary]`), in parallel; `study.csv` and plots in the output folder. Run
    /// again, it reuses the finished points and runs only what is missing or failed.
    Study {
        /// Study file (TOML: `version`, `scenario`, `[vary]`).
        study: PathBuf,
        #[command(flatten)]
        batch: BatchArgs,
    },
    /// A calibration: the values of some keys of a base scenario (`[parameters]`, with bounds)
    /// that best fit a laboratory curve or scalar targets (`[target]`), by a seeded bounded
    /// search run in parallel; `calibration.csv`, `best.toml` and plots in the output folder.
    /// Run again, it reuses the finished evaluations and goes on.
    Calibrate {
        /// Calibration file (TOML: `version`, `scenario`, `[parameters]`, `[target]`, `[search]`).
        calibration: PathBuf,
        #[command(flatten)]
        batch: BatchArgs,
    },
    /// Speed benchmark: µs per contact-step on the reference 3D triaxial problem and the 2D quick start.
    Bench(cmd::bench::BenchArgs),
}

/// The options of the commands that run many runs (`study`, `calibrate`).
#[derive(clap::Args)]
struct BatchArgs {
    /// Output folder (default: the file's `name`, else its stem).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Runs at the same time (default: one per core, at most as many as can run at once, each
    /// on cores / jobs threads). Results do not depend on it.
    #[arg(long)]
    jobs: Option<usize>,
    /// No progress display.
    #[arg(long)]
    quiet: bool,
}

fn real_main(cli: Cli) -> Result<()> {
    match cli.cmd {
        Cmd::Check { scenario } => conbal::run::check(&scenario),
        Cmd::Run {
            scenario,
            out,
            threads,
            quiet,
            force,
            stop_at,
        } => conbal::run::run(scenario.as_deref(), out, threads, quiet, force, stop_at),
        Cmd::Resume {
            checkpoint,
            out,
            threads,
            quiet,
            stop_at,
        } => conbal::run::resume(&checkpoint, out, threads, quiet, stop_at),
        Cmd::Bench(args) => cmd::bench::run(args),
        Cmd::Study { study, batch: b } => cmd::study::run(&study, b.out, b.jobs, b.quiet),
        Cmd::Calibrate {
            calibration,
            batch: b,
        } => cmd::calibrate::run(&calibration, b.out, b.jobs, b.quiet),
        Cmd::Contact { path, out } => cmd::contact::run(&path, out),
        Cmd::Picture {
            checkpoint,
            out,
            size,
            sliding,
            sizes,
            slice,
            window,
        } => cmd::picture::run(
            &checkpoint,
            &out,
            size,
            sliding,
            sizes,
            cmd::picture::ViewArgs { slice, window },
        ),
        Cmd::Plot { dirs, out } => cmd::plot::run_all(&dirs, out.as_deref()),
        Cmd::Report { dir } => cmd::report::run(&dir),
        Cmd::Vtk { checkpoints, out } => cmd::vtk::run(&checkpoints, &out),
        Cmd::Stats { checkpoint, out } => cmd::stats::run(&checkpoint, out),
    }
}

/// The rank count an MPI launcher (Open MPI's or MPICH's mpirun) gave this process, if any.
#[cfg(not(feature = "mpi"))]
fn launched_ranks() -> Option<usize> {
    ["OMPI_COMM_WORLD_SIZE", "PMI_SIZE"]
        .iter()
        .find_map(|v| std::env::var(v).ok()?.parse().ok())
}

fn main() -> ExitCode {
    // Output piped into a program that stops reading (`conbal bench | head`) ends conbal quietly,
    // as for other command-line tools, instead of a panic on the failed write.
    conbal::interrupt::end_on_broken_pipe();
    let cli = Cli::parse();
    // Under mpirun (the MPI build): every rank runs this program; MPI ends when `_mpi` drops.
    #[cfg(feature = "mpi")]
    let _mpi = match conbal::mpi_comm::start() {
        Some((universe, comm)) => {
            conbal::ranks::set_comm(Some(std::sync::Arc::new(comm)));
            Some(universe)
        }
        None => {
            eprintln!("conbal: error: MPI could not start");
            return ExitCode::from(1);
        }
    };
    // A build without MPI under mpirun would run independent copies over the same folder.
    #[cfg(not(feature = "mpi"))]
    if let Some(n) = launched_ranks().filter(|&n| n > 1) {
        eprintln!(
            "conbal: error: mpirun started {n} copies of a conbal built without MPI; build it \
             with `cargo build --release --features mpi` to run one simulation over {n} ranks"
        );
        return ExitCode::from(2);
    }
    let result = match conbal::ranks::comm() {
        Some(c)
            if !matches!(
                cli.cmd,
                Cmd::Run { .. } | Cmd::Resume { .. } | Cmd::Bench(_)
            ) =>
        {
            Err(InputError(format!(
                "under mpirun ({} ranks) conbal runs `run`, `resume` and `bench`; run the \
                 other subcommands in one process",
                c.size()
            ))
            .into())
        }
        _ => real_main(cli),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            if let Some(interrupt::Interrupted(sig)) = e.downcast_ref::<interrupt::Interrupted>() {
                return ExitCode::from((128 + sig.clamp(&0, &127)) as u8);
            }
            let input = e.downcast_ref::<InputError>().is_some();
            // Bad input is refused alike on every rank, and rank 0 says why; any other failure
            // may be one rank's alone, while the others wait for it: it says why and ends them.
            #[cfg(feature = "mpi")]
            if let (Some(c), false) = (conbal::ranks::comm(), input) {
                eprintln!("conbal: error: rank {}: {e:#}", c.rank());
                conbal::mpi_comm::abort(1);
            }
            if conbal::ranks::is_root() {
                eprintln!("conbal: error: {e:#}");
            }
            if input {
                ExitCode::from(2)
            } else {
                ExitCode::from(1)
            }
        }
    }
}
