//! The progress bar of a run: one bar per stage with its fraction done (strain-target stages) or
//! the closeness of p to the target (stress-target stages), and the state in brief.

use conbal_core::math::{gamma_invariant, mean_normal};
use conbal_core::program::Run;
use indicatif::{ProgressBar, ProgressStyle};

/// A progress bar on the terminal, or nothing when quiet.
pub struct Bar {
    bar: Option<ProgressBar>,
    /// The stage the bar shows.
    stage: usize,
    /// Step and time at which the current bar started (for the rate in steps/s).
    start: (u64, std::time::Instant),
    quiet: bool,
}

impl Bar {
    /// A bar that shows nothing until the first update (never, when `quiet`).
    pub fn new(quiet: bool) -> Bar {
        Bar {
            bar: None,
            stage: usize::MAX,
            start: (0, std::time::Instant::now()),
            quiet,
        }
    }

    /// Shows the progress of the current stage of `run` (a new bar at each stage).
    pub fn update(&mut self, run: &Run) {
        if self.quiet || run.finished() {
            return;
        }
        if self.stage != run.progress.stage {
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
            b.set_prefix(format!("{} {}", run.number(run.progress.stage), st.name));
            self.bar = Some(b);
            self.stage = run.progress.stage;
            self.start = (run.world.step, std::time::Instant::now());
        }
        if let Some(b) = &self.bar {
            let w = &run.world;
            let dim = w.dim();
            let p = mean_normal(&w.measures.stress, dim);
            let frac = run.stage_fraction().unwrap_or(0.0);
            b.set_position((frac * 1000.0) as u64);
            let secs = self.start.1.elapsed().as_secs_f64();
            let rate = if secs > 0.0 {
                (w.step - self.start.0) as f64 / secs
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

    /// Whether the bar stays hidden (`--quiet`, the points of a study).
    pub fn quiet(&self) -> bool {
        self.quiet
    }

    /// Prints `msg` on stderr above the bar (or alone, without one).
    pub fn println(&self, msg: &str) {
        match &self.bar {
            Some(b) => b.println(msg),
            None => eprintln!("{msg}"),
        }
    }

    /// Clears the bar from the terminal.
    pub fn finish(&mut self) {
        if let Some(b) = self.bar.take() {
            b.finish_and_clear();
        }
    }
}

/// The process's peak resident memory so far (bytes): `VmHWM` of `/proc/self/status` on Linux,
/// `None` where the system does not say.
pub fn peak_memory() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

thread_local! {
    /// Where a run on this thread publishes the fraction of it done (a study's display).
    static SHARE: std::cell::RefCell<Option<std::sync::Arc<std::sync::atomic::AtomicU64>>> =
        const { std::cell::RefCell::new(None) };
}

/// Runs `f` with the runs it starts on this thread publishing their fraction done (0–1, as the
/// bits of an f64) into `to`: how a study shows the progress of the points it runs.
pub fn sharing<T>(to: std::sync::Arc<std::sync::atomic::AtomicU64>, f: impl FnOnce() -> T) -> T {
    SHARE.with(|s| *s.borrow_mut() = Some(to));
    let out = f();
    SHARE.with(|s| *s.borrow_mut() = None);
    out
}

/// The fraction sink of this thread's runs, if a study set one ([`sharing`]).
pub fn share() -> Option<std::sync::Arc<std::sync::atomic::AtomicU64>> {
    SHARE.with(|s| s.borrow().clone())
}

/// The fraction of `run` done: its stages done plus the current one's fraction, over the stages.
pub fn run_fraction(run: &Run) -> f64 {
    let n = run.stages.len().max(1) as f64;
    let k = run.progress.stage.min(run.stages.len()) as f64;
    ((k + run.stage_fraction().unwrap_or(0.0)) / n).clamp(0.0, 1.0)
}
