//! Running a scenario, for `conbal run`, `resume` and `check` and for every study or
//! calibration point: a scenario (or the built-in quick start) validated, built and run with its
//! outputs; a run continued from a checkpoint.

use crate::io::checkpoint::read_checkpoint;
use crate::io::writer::Writer;
use crate::io::{folder, write_atomic};
use crate::InputError;
use anyhow::{Context, Result};
use conbal_core::step::Pipeline;
use std::path::{Path, PathBuf};

/// The built-in quick start (the same text as `scenarios/quickstart.toml`).
pub const QUICKSTART: &str = include_str!("../../../scenarios/quickstart.toml");

/// Parses scenario `text` (`file` names it in messages, `base` resolves its relative paths); an
/// invalid scenario is an [`InputError`] with the message the command line prints.
pub fn parse_scenario(text: &str, file: &str, base: &Path) -> Result<conbal_scenario::Scenario> {
    Ok(conbal_scenario::parse(text, file, base).map_err(|e| InputError(e.to_string()))?)
}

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
    let sc = parse_scenario(&text, &file, &base)?;
    Ok((sc, text))
}

/// The number of worker threads: `n`, or every core; 0 is refused.
pub fn thread_count(n: Option<usize>) -> Result<usize> {
    Ok(match n {
        Some(0) => {
            return Err(InputError("--threads 0: the number of threads must be ≥ 1".into()).into())
        }
        Some(n) => n,
        // Read once: on Linux it reads the cgroup's CPU quota, some 20 µs per call.
        None => {
            static CORES: std::sync::OnceLock<usize> = std::sync::OnceLock::new();
            *CORES.get_or_init(|| {
                std::thread::available_parallelism()
                    .map(|n| n.get())
                    .unwrap_or(1)
            })
        }
    })
}

fn threads(n: Option<usize>) -> Result<usize> {
    let n = thread_count(n)?;
    rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build_global()
        .ok();
    Ok(n)
}

/// Writes the packing of `run` as CSV to `path`, atomically and streamed; for a part of a world
/// spread over ranks, collective (`root`: this rank writes the file).
fn write_packing(path: &Path, run: &conbal_core::program::Run, root: bool) -> Result<()> {
    use conbal_core::dist::stream::write_packing_csv;
    if !root {
        write_packing_csv(&run.world, None::<&mut std::fs::File>)?;
        return Ok(());
    }
    let mut pieces_taken = false;
    let r = crate::io::write_atomic_with(path, |f| {
        pieces_taken = true;
        Ok(write_packing_csv(&run.world, Some(f))?)
    });
    if !pieces_taken {
        // The file could not be made: take the other ranks' pieces all the same.
        write_packing_csv(&run.world, None::<&mut std::fs::File>)?;
    }
    r
}

/// `r` on this rank, agreed by every rank of the run of `w`: an error anywhere is an error
/// everywhere (this rank's message where it failed here). Collective.
fn agreed<T>(w: &conbal_core::state::World, r: Result<T>) -> Result<T> {
    match (w.ranks.any(r.is_err()), r) {
        (_, Err(e)) => Err(e),
        (false, Ok(v)) => Ok(v),
        (true, Ok(_)) => Err(anyhow::anyhow!(
            "another rank could not write the outputs (rank 0 says why)"
        )),
    }
}

/// Runs `run` (the whole world, or this rank's part of one spread over ranks) with its outputs
/// through `writer` (every rank drives its own; rank 0's writes the files): the run-folder
/// files, the interrupt and failure checkpoints; `announce` prints the closing line.
fn execute(
    mut run: conbal_core::program::Run,
    mut writer: Writer,
    threads: usize,
    announce: bool,
) -> Result<()> {
    let t0 = std::time::Instant::now();
    if run.world.step == 0 {
        let r = initial_outputs(&mut writer, &run);
        agreed(&run.world, r)?;
    }
    let mut pipe = Pipeline::new();
    crate::interrupt::install();
    if writer.is_root()
        && !writer.quiet()
        && conbal_core::program::density::needs_limits(&run, run.progress.stage)
        && !writer_quiet()
    {
        eprintln!(
            "conbal: finding the void-ratio limits of these grains first (two compactions of the \
             loose packing, without progress rows); give `packing.void_ratio_limits` to skip it"
        );
    }
    let res = run.run(&mut pipe, &mut writer);
    let wall = t0.elapsed().as_secs_f64();
    let ranks = run.world.ranks.part().map(|p| p.ranks());
    if let Some(part) = run.world.ranks.part() {
        writer.rank_load = Some(crate::ranks::loads(
            &**part.comm(),
            &run.world,
            &pipe.profile,
        ));
    }
    let signal = crate::interrupt::received();
    let interrupted = !run.finished() && run.world.ranks.any(signal.is_some());
    if interrupted {
        let sig = signal.unwrap_or(libc_sigterm());
        // After a whole step (or, inside a yield-locus stage, at its start): resumable.
        let r = writer.checkpoint(&run, "interrupted.ckpt");
        let path = agreed(&run.world, r)?;
        let r = writer.summary(&run, wall, threads, &pipe.profile, true);
        agreed(&run.world, r)?;
        if writer.is_root() {
            let at = match run.stages.get(run.progress.stage) {
                Some(st) if run.progress.stage_steps == 0 && st.kind.is_experiment() => format!(
                    "in stage {} ({}), an experiment on copies of the state, which `conbal \
                     resume` redoes from its start",
                    run.number(run.progress.stage),
                    st.name
                ),
                _ => format!("at step {}", run.world.step),
            };
            eprintln!(
                "conbal: interrupted {at} (signal {sig}); the state is in {}; continue with `conbal resume {}`",
                path.display(),
                path.display()
            );
        }
        return Err(crate::interrupt::Interrupted(sig).into());
    }
    if let Err(e) = res {
        let path = writer.checkpoint(&run, "failed.ckpt");
        let path = agreed(&run.world, path).ok();
        let r = writer.summary(&run, wall, threads, &pipe.profile, false);
        agreed(&run.world, r).ok();
        return Err(anyhow::anyhow!("{e}")).with_context(|| {
            format!(
                "run stopped at step {}{}",
                run.world.step,
                path.map(|p| format!("; state saved in {}", p.display()))
                    .unwrap_or_default()
            )
        });
    }
    let r = if run.finished() {
        write_packing(
            &writer.folder.dir.join("packing-final.csv"),
            &run,
            writer.is_root(),
        )
    } else {
        writer
            .checkpoint(&run, &format!("step-{}.ckpt", run.world.step))
            .map(|_| ())
    };
    agreed(&run.world, r)?;
    // A state this run went past (it was resumed from there, or continued beyond it).
    let stale = writer.folder.dir.join("interrupted.ckpt");
    let r = if writer.is_root() && stale.exists() {
        std::fs::remove_file(&stale)
            .with_context(|| format!("cannot remove the stale {}", stale.display()))
    } else {
        Ok(())
    };
    agreed(&run.world, r)?;
    let r = writer.summary(&run, wall, threads, &pipe.profile, false);
    agreed(&run.world, r)?;
    if announce && writer.is_root() && !writer_quiet() {
        let ranks = ranks.map(|n| format!(" on {n} ranks")).unwrap_or_default();
        eprintln!(
            "conbal: {} steps in {:.1} s{ranks}; outputs in {}",
            run.world.step,
            wall,
            writer.folder.dir.display()
        );
    }
    Ok(())
}

/// SIGTERM's number: the signal a rank that saw none reports when another rank was signalled.
fn libc_sigterm() -> i32 {
    15
}

/// The first history row and `packing-initial.csv` of a run that starts at step 0 (collective
/// for a part).
fn initial_outputs(writer: &mut Writer, run: &conbal_core::program::Run) -> Result<()> {
    let row = writer.row(run);
    let packing = write_packing(
        &writer.folder.dir.join("packing-initial.csv"),
        run,
        writer.is_root(),
    );
    row.and(packing)
}

fn writer_quiet() -> bool {
    std::env::var_os("CONBAL_QUIET").is_some()
}

/// `conbal check`: validates the scenario and builds its packing, as `run` would.
pub fn check(scenario: &Path) -> Result<()> {
    let (sc, _) = load(Some(scenario))?;
    let run = sc.build().map_err(|e| InputError(e.to_string()))?;
    println!(
        "{}: ok ({}D, {} stages)",
        scenario.display(),
        sc.dim.n(),
        run.stages.len()
    );
    Ok(())
}

/// Refuses a folder that holds an earlier run unless `force`, which removes that run's files.
fn take_folder(dir: &Path, force: bool) -> Result<()> {
    let earlier = folder::earlier_run(dir);
    if earlier.is_empty() {
        return Ok(());
    }
    if !force {
        let names: Vec<String> = earlier
            .iter()
            .take(4)
            .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
            .collect();
        let more = if earlier.len() > 4 { ", ..." } else { "" };
        let listed = format!("{}{more}", names.join(", "));
        let msg = match (folder::finished(dir), folder::latest_checkpoint(&earlier)) {
            (true, _) => format!(
                "{}: holds an earlier run, finished ({listed}); `--force` removes its files \
                 first to run again, or choose another folder with `--out`",
                dir.display()
            ),
            (false, Some(c)) => format!(
                "{}: holds an earlier run, not finished ({listed}); `conbal resume {}` \
                 continues it, `--force` removes its files first, or choose another folder \
                 with `--out`",
                dir.display(),
                c.display()
            ),
            (false, None) => format!(
                "{}: holds an earlier run ({listed}) with no checkpoint to resume from; \
                 `--force` removes its files first, or choose another folder with `--out`",
                dir.display()
            ),
        };
        return Err(InputError(msg).into());
    }
    folder::remove(&earlier)
}

/// `conbal run`: the scenario (default: the quick start) into `out`; a folder that holds an
/// earlier run is refused unless `force`.
pub fn run(
    scenario: Option<&Path>,
    out: Option<PathBuf>,
    t: Option<usize>,
    quiet: bool,
    force: bool,
    stop_at: Option<u64>,
) -> Result<()> {
    let (sc, text) = load(scenario)?;
    let n = threads(t)?;
    run_scenario(&sc, &text, out, n, quiet, force, stop_at, true).map(|_| ())
}

/// Runs the parsed scenario `sc` (of text `text`) into `out` (default: its name) on `threads`
/// threads of the current pool, as `conbal run` does; returns the output folder.
#[allow(clippy::too_many_arguments)]
pub fn run_scenario(
    sc: &conbal_scenario::Scenario,
    text: &str,
    out: Option<PathBuf>,
    threads: usize,
    quiet: bool,
    force: bool,
    stop_at: Option<u64>,
    announce: bool,
) -> Result<PathBuf> {
    let dir = out.unwrap_or_else(|| PathBuf::from(&sc.name));
    // Every rank makes its own part of the packing; every rank learns whether all could.
    let run = match crate::ranks::comm() {
        None => sc.build().map_err(|e| InputError(e.to_string()))?,
        Some(c) => {
            let run = sc
                .build_part(c.clone())
                .map_err(|e| InputError(e.to_string()).into());
            crate::ranks::agree_ok(&*c, run)?
        }
    };
    // Rank 0 alone owns the folder; every rank learns whether it could.
    let setup = || -> Result<Writer> {
        take_folder(&dir, force)?;
        let mut w = Writer::new(
            &dir,
            sc.output.clone(),
            sc.name.clone(),
            text.to_string(),
            None,
            quiet,
        )?;
        write_atomic(&dir.join("scenario.toml"), text.as_bytes())?;
        w.control.stop_at = stop_at;
        Ok(w)
    };
    let w = writers(setup, &dir, &sc.output, &sc.name, text)?;
    execute(run, w, threads, announce)?;
    Ok(dir)
}

/// This rank's writer of the run folder `dir`: made by `setup` on the rank that writes (every
/// rank learns whether it could); on the other ranks of a spread run, a follower.
fn writers(
    setup: impl FnOnce() -> Result<Writer>,
    dir: &Path,
    output: &conbal_scenario::OutputConfig,
    name: &str,
    scenario: &str,
) -> Result<Writer> {
    match crate::ranks::comm() {
        None => setup(),
        Some(c) => {
            let w = (c.rank() == 0).then(setup).transpose();
            let w = crate::ranks::agree_ok(&*c, w)?;
            Ok(w.unwrap_or_else(|| {
                Writer::follower(dir, output.clone(), name.to_string(), scenario.to_string())
            }))
        }
    }
}

/// What every rank of a resumed run needs of its checkpoint besides the state.
#[derive(serde::Serialize, serde::Deserialize)]
struct Meta {
    name: String,
    output: conbal_scenario::OutputConfig,
    scenario: String,
    step: u64,
    finished: bool,
}

impl Meta {
    fn of(ck: &crate::io::checkpoint::Checkpoint) -> Meta {
        Meta {
            name: ck.name.clone(),
            output: ck.output.clone(),
            scenario: ck.scenario.clone(),
            step: ck.run.world.step,
            finished: ck.run.finished(),
        }
    }
}

/// `conbal resume`: the run of `checkpoint` continued into `out` (default: its folder), up to
/// step `stop_at` if given.
pub fn resume(
    checkpoint: &Path,
    out: Option<PathBuf>,
    t: Option<usize>,
    quiet: bool,
    stop_at: Option<u64>,
) -> Result<()> {
    let n = threads(t)?;
    resume_into(checkpoint, out, n, quiet, stop_at, true).map(|_| ())
}

/// Continues the run of `checkpoint` into `out` (default: its folder) on `threads` threads of
/// the current pool, as `conbal resume` does (`announce`: the closing line); returns the output
/// folder.
pub fn resume_into(
    checkpoint: &Path,
    out: Option<PathBuf>,
    n: usize,
    quiet: bool,
    stop_at: Option<u64>,
    announce: bool,
) -> Result<PathBuf> {
    let read = || -> Result<crate::io::checkpoint::Checkpoint> {
        Ok(read_checkpoint(checkpoint).map_err(|e| InputError(format!("{e:#}")))?)
    };
    // Every rank reads its own part of the state (rank 0 checks the file's checksum first).
    let ck = match crate::ranks::comm() {
        None => read()?,
        Some(c) => {
            let verify = || -> Result<()> {
                Ok(crate::io::checkpoint::verify(checkpoint)
                    .map_err(|e| InputError(format!("{e:#}")))?)
            };
            crate::ranks::agree_ok(&*c, (c.rank() == 0).then(verify).transpose())?;
            let ck = crate::io::checkpoint::read_part(checkpoint, c.clone())
                .map_err(|e| InputError(format!("{e:#}")).into());
            crate::ranks::agree_ok(&*c, ck)?
        }
    };
    let meta = Meta::of(&ck);
    let home = checkpoint
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default();
    let dir = out.unwrap_or_else(|| home.clone());
    // Another run's folder is refused: its history would be cut and continued with this run.
    let own = std::fs::read_to_string(dir.join("scenario.toml")).ok();
    let canon = |p: &Path| {
        std::fs::canonicalize(if p.as_os_str().is_empty() {
            Path::new(".")
        } else {
            p
        })
        .ok()
    };
    let at_home = canon(&dir).is_some() && canon(&dir) == canon(&home);
    if !at_home
        && !folder::earlier_run(&dir).is_empty()
        && own.as_deref() != Some(meta.scenario.as_str())
    {
        return Err(InputError(format!(
            "{}: holds another run (its scenario.toml is not the one of {}); resume into the \
             checkpoint's own folder, or choose an empty folder with `--out`",
            dir.display(),
            checkpoint.display()
        ))
        .into());
    }
    if meta.finished {
        // Nothing to run: the folder stays as it is.
        if announce {
            eprintln!(
                "conbal: {} is the end of a finished run (step {}, every stage done); nothing \
                 to resume. `conbal run SCENARIO --force` runs it again",
                checkpoint.display(),
                meta.step
            );
        }
        return Ok(dir);
    }
    // The rows before the checkpoint: the folder's own history, or, in a new folder, the one
    // beside the checkpoint.
    let history = if dir.join("history.csv").exists() {
        dir.join("history.csv")
    } else {
        home.join("history.csv")
    };
    let setup = || -> Result<Writer> {
        let w = Writer::new(
            &dir,
            meta.output.clone(),
            meta.name.clone(),
            meta.scenario.clone(),
            Some((meta.step, history.clone())),
            quiet,
        )?;
        if own.is_none() {
            write_atomic(&dir.join("scenario.toml"), meta.scenario.as_bytes())?;
        }
        let mut w = w;
        w.control.stop_at = stop_at;
        Ok(w)
    };
    let w = writers(setup, &dir, &meta.output, &meta.name, &meta.scenario)?;
    execute(ck.run, w, n, announce)?;
    Ok(dir)
}
