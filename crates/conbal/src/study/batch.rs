//! Many runs at once: the points of a study or the candidates of a calibration, each a scenario
//! text run into its own folder, `jobs` of them at a time in this process (each on a pool of its
//! own threads), under one progress display. A folder that already holds the finished run of
//! the same scenario is reused, an unfinished one with a checkpoint is resumed, anything else
//! is run afresh; a point that fails is recorded with its message and the others go on.

use crate::io::folder;
use crate::{interrupt, InputError};
use anyhow::Result;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// One run of a batch.
#[derive(Clone, Debug)]
pub struct Point {
    /// Its name on the display (the varied values).
    pub label: String,
    /// Its run folder.
    pub dir: PathBuf,
    /// Its scenario text (written as the folder's `scenario.toml`).
    pub text: String,
    /// The folder its relative paths are relative to (the base scenario's).
    pub base: PathBuf,
}

/// How a point ended.
#[derive(Clone, Debug, PartialEq)]
pub enum Status {
    /// Run (or resumed) to its end now.
    Done,
    /// Found finished from an earlier call.
    Reused,
    /// Refused or stopped with this message.
    Failed(String),
    /// Stopped by an interrupt, resumable from its checkpoint.
    Interrupted,
    /// Not started (the batch was interrupted first).
    NotRun,
}

impl Status {
    /// Its name in `study.csv` and `calibration.csv`.
    pub fn name(&self) -> &'static str {
        match self {
            Status::Done => "done",
            Status::Reused => "reused",
            Status::Failed(_) => "failed",
            Status::Interrupted => "interrupted",
            Status::NotRun => "not-run",
        }
    }

    /// Whether the point's folder holds a finished run.
    pub fn finished(&self) -> bool {
        matches!(self, Status::Done | Status::Reused)
    }

    /// The failure's message, empty otherwise.
    pub fn error(&self) -> &str {
        match self {
            Status::Failed(e) => e,
            _ => "",
        }
    }
}

/// A point's end: its status and the wall time it took now (s; 0 when reused).
#[derive(Clone, Debug)]
pub struct Outcome {
    /// How it ended.
    pub status: Status,
    /// Wall-clock seconds spent on it in this call.
    pub seconds: f64,
}

/// How a batch runs.
#[derive(Clone, Debug)]
pub struct Options {
    /// Points run at the same time (processes' worth of work; ≥ 1).
    pub jobs: usize,
    /// Threads of each point's run (≥ 1); results do not depend on it.
    pub threads: usize,
    /// No progress display and no closing line.
    pub quiet: bool,
}

impl Options {
    /// `jobs` (default: every core, at most `points`) and the threads of each (the cores
    /// shared among the jobs, at least one each); `--jobs 0` is refused.
    pub fn new(jobs: Option<usize>, points: usize, quiet: bool) -> Result<Options> {
        let cores = crate::run::thread_count(None)?;
        let jobs = match jobs {
            Some(0) => {
                return Err(
                    InputError("--jobs 0: the number of parallel runs must be ≥ 1".into()).into(),
                )
            }
            Some(j) => j,
            None => cores.min(points.max(1)),
        };
        Ok(Options {
            jobs,
            threads: (cores / jobs).max(1),
            quiet,
        })
    }
}

/// What a point's folder holds now, for this scenario text.
enum Found {
    /// The finished run of this text.
    Finished,
    /// An unfinished run of this text, resumable from this checkpoint.
    Resumable(PathBuf),
    /// Nothing of use (empty, another scenario, no checkpoint).
    Nothing,
}

fn found(dir: &Path, text: &str) -> Found {
    let same = std::fs::read_to_string(dir.join("scenario.toml")).is_ok_and(|t| t == text);
    if !same {
        return Found::Nothing;
    }
    if folder::finished(dir) {
        return Found::Finished;
    }
    let earlier = folder::earlier_run(dir);
    // A failed run's last state would fail again: start such a point afresh.
    let resumable = earlier
        .iter()
        .filter(|p| !p.ends_with("failed.ckpt"))
        .cloned()
        .collect::<Vec<_>>();
    match folder::latest_checkpoint(&resumable) {
        Some(c) => Found::Resumable(c.clone()),
        None => Found::Nothing,
    }
}

/// Refuses `out` as a study's or calibration's folder (`what`) when it holds a run itself.
pub fn own_folder(out: &Path, what: &str) -> Result<()> {
    if out.join("scenario.toml").exists() {
        return Err(InputError(format!(
            "{}: holds a run, not a {what}; choose another folder with `--out`",
            out.display()
        ))
        .into());
    }
    Ok(())
}

/// Whether the point in `dir` is the finished run of `text` (to be reused as it is).
pub fn is_finished(dir: &Path, text: &str) -> bool {
    matches!(found(dir, text), Found::Finished)
}

/// Runs (or resumes) one point on `threads` threads of the current pool.
fn run_one(p: &Point, threads: usize) -> Result<()> {
    match found(&p.dir, &p.text) {
        Found::Finished => Ok(()),
        Found::Resumable(ck) => {
            crate::run::resume_into(&ck, Some(p.dir.clone()), threads, true, None, false)
                .map(|_| ())
        }
        Found::Nothing => {
            let file = p.dir.join("scenario.toml").display().to_string();
            let sc = crate::run::parse_scenario(&p.text, &file, &p.base)?;
            crate::run::run_scenario(
                &sc,
                &p.text,
                Some(p.dir.clone()),
                threads,
                true,
                true,
                None,
                false,
            )
            .map(|_| ())
        }
    }
}

/// The message of a panic's payload.
fn panic_message(e: &(dyn std::any::Any + Send)) -> String {
    e.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| e.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic".into())
}

/// Runs every point of `points` as `opt` says; `what` names them on the display ("points",
/// "evaluations"). An interrupt stops the running points at their next step (each leaves a
/// checkpoint that the next call resumes) and starts no more: the outcomes say which.
pub fn run(points: &[Point], opt: &Options, what: &str) -> Vec<Outcome> {
    interrupt::install();
    let mut out: Vec<Option<Outcome>> = vec![None; points.len()];
    // Finished ones first: they cost nothing and the display starts from them.
    let mut todo = Vec::new();
    for (k, p) in points.iter().enumerate() {
        if is_finished(&p.dir, &p.text) {
            out[k] = Some(Outcome {
                status: Status::Reused,
                seconds: 0.0,
            });
        } else {
            todo.push(k);
        }
    }
    let reused = points.len() - todo.len();
    let bar = (!opt.quiet && !todo.is_empty()).then(|| {
        let b = ProgressBar::new(1000 * todo.len() as u64);
        b.set_style(
            ProgressStyle::with_template(
                "{prefix:>12} [{bar:30}] {msg} ({elapsed}, about {eta} left)",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        b.set_prefix(format!("{} {what}", todo.len()));
        if reused > 0 {
            b.println(format!(
                "conbal: {reused} of {} {what} found finished in their folders; running the \
                 other {}",
                points.len(),
                todo.len()
            ));
        }
        b
    });
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let live = AtomicUsize::new(opt.jobs);
    // The fraction done of each job's current point (f64 bits), and its label.
    let shares: Vec<Arc<AtomicU64>> = (0..opt.jobs).map(|_| Arc::new(AtomicU64::new(0))).collect();
    let running: Mutex<Vec<Option<String>>> = Mutex::new(vec![None; opt.jobs]);
    let results = Mutex::new(&mut out);
    let record = |k: usize, o: Outcome| {
        results.lock().unwrap_or_else(|e| e.into_inner())[k] = Some(o);
    };
    std::thread::scope(|s| {
        for (job, share) in shares.iter().enumerate() {
            let (next, done, live, running, record, todo, bar) =
                (&next, &done, &live, &running, &record, &todo, &bar);
            s.spawn(move || {
                work(
                    job,
                    share,
                    points,
                    todo,
                    opt,
                    next,
                    done,
                    running,
                    record,
                    bar.as_ref(),
                );
                live.fetch_sub(1, Ordering::SeqCst);
            });
        }
        // This thread polls for an interrupt (a host such as Python sees it here only) and
        // shows the points done plus the fractions of the running ones.
        while live.load(Ordering::SeqCst) > 0 {
            let _ = interrupt::received();
            if let Some(b) = &bar {
                let part: f64 = shares
                    .iter()
                    .map(|a| f64::from_bits(a.load(Ordering::Relaxed)))
                    .sum();
                let d = done.load(Ordering::SeqCst);
                b.set_position(((d as f64 + part) * 1000.0) as u64);
                let names: Vec<String> = running
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .iter()
                    .flatten()
                    .cloned()
                    .collect();
                b.set_message(format!(
                    "{d}/{} done; running {}",
                    todo.len(),
                    names.join(", ")
                ));
            }
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
    });
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    out.into_iter()
        .map(|o| {
            o.unwrap_or(Outcome {
                status: Status::NotRun,
                seconds: 0.0,
            })
        })
        .collect()
}

/// One job: takes the next point to run until none is left or an interrupt came.
#[allow(clippy::too_many_arguments)]
fn work(
    job: usize,
    share: &Arc<AtomicU64>,
    points: &[Point],
    todo: &[usize],
    opt: &Options,
    next: &AtomicUsize,
    done: &AtomicUsize,
    running: &Mutex<Vec<Option<String>>>,
    record: &(dyn Fn(usize, Outcome) + Sync),
    bar: Option<&ProgressBar>,
) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opt.threads)
        .build();
    loop {
        if interrupt::received().is_some() {
            return;
        }
        let i = next.fetch_add(1, Ordering::SeqCst);
        let Some(&k) = todo.get(i) else { return };
        let p = &points[k];
        share.store(0f64.to_bits(), Ordering::Relaxed);
        running.lock().unwrap_or_else(|e| e.into_inner())[job] = Some(p.label.clone());
        let t0 = Instant::now();
        let status = match &pool {
            Err(e) => Status::Failed(format!("cannot start {} threads: {e}", opt.threads)),
            Ok(pool) => {
                let res = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    pool.install(|| {
                        crate::progress::sharing(share.clone(), || run_one(p, opt.threads))
                    })
                }));
                match res {
                    Ok(Ok(())) => Status::Done,
                    Ok(Err(e)) if e.downcast_ref::<interrupt::Interrupted>().is_some() => {
                        Status::Interrupted
                    }
                    Ok(Err(e)) => Status::Failed(format!("{e:#}")),
                    Err(e) => Status::Failed(format!(
                        "internal error (please report it): {}",
                        panic_message(&*e)
                    )),
                }
            }
        };
        let seconds = t0.elapsed().as_secs_f64();
        running.lock().unwrap_or_else(|e| e.into_inner())[job] = None;
        share.store(0f64.to_bits(), Ordering::Relaxed);
        done.fetch_add(1, Ordering::SeqCst);
        if let Some(b) = bar {
            let said = match &status {
                Status::Done => format!("done in {seconds:.1} s"),
                Status::Failed(e) => format!("failed: {}", e.lines().next().unwrap_or("")),
                Status::Interrupted => "interrupted; the next call resumes it".into(),
                _ => String::new(),
            };
            b.println(format!("conbal: {} {said}", p.label));
        }
        record(k, Outcome { status, seconds });
    }
}
