//! SIGINT and SIGTERM during a run: the handler only records the signal; the run's observer sees
//! it after the current step, stops the run cleanly, and the caller writes `interrupted.ckpt` and
//! `summary.json` and exits with 128 + the signal (130, 143).

use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, LazyLock, OnceLock};
use std::time::{Duration, Instant};

/// The signal received, 0 for none (set by the handlers signal-hook installs).
static SIGNAL: LazyLock<Arc<AtomicUsize>> = LazyLock::new(|| Arc::new(AtomicUsize::new(0)));

/// A run ended by a signal: exit code 128 + `0`.
#[derive(Debug)]
pub struct Interrupted(pub i32);

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "interrupted by signal {}", self.0)
    }
}

impl std::error::Error for Interrupted {}

/// Installs the handlers for SIGINT and SIGTERM (the run stops after its current step): each
/// only stores the signal's number (signal-hook's flag handlers, async-signal-safe). A host
/// that polls its own interrupts ([`set_poll`]: the Python module) keeps its handlers: signal-hook
/// would run them as well, and the host would see the signal twice (a second KeyboardInterrupt
/// after the one the interrupted call raises).
pub fn install() {
    if POLL.get().is_some() {
        return;
    }
    #[cfg(unix)]
    {
        use signal_hook::consts::{SIGINT, SIGTERM};
        static ONCE: std::sync::Once = std::sync::Once::new();
        ONCE.call_once(|| {
            for sig in [SIGINT, SIGTERM] {
                // A handler that cannot be installed leaves that signal's default action.
                signal_hook::flag::register_usize(sig, SIGNAL.clone(), sig as usize).ok();
            }
        });
    }
}

/// Output piped into a program that stops reading (`conbal bench | head`) ends conbal quietly,
/// as for other command-line tools, instead of a panic on the failed write: SIGPIPE takes its
/// default action again (Rust's runtime ignores it).
pub fn end_on_broken_pipe() {
    #[cfg(unix)]
    {
        let always = Arc::new(std::sync::atomic::AtomicBool::new(true));
        signal_hook::flag::register_conditional_default(signal_hook::consts::SIGPIPE, always).ok();
    }
}

/// A host's own check for an interrupt (the Python module: a pending KeyboardInterrupt), asked
/// at most every [`POLL_EVERY`] by [`received`]; `true` counts as SIGINT.
static POLL: OnceLock<fn() -> bool> = OnceLock::new();
/// When [`POLL`] was last asked (µs since [`START`]).
static LAST_POLL: AtomicU64 = AtomicU64::new(0);
static START: OnceLock<Instant> = OnceLock::new();
/// The longest time between two polls of the host (20 ms: Ctrl-C answered promptly, at a cost
/// of one clock read per step otherwise).
pub const POLL_EVERY: Duration = Duration::from_millis(20);

/// Sets the host's interrupt check (once per process).
pub fn set_poll(f: fn() -> bool) {
    let _ = POLL.set(f);
}

/// Forgets a signal received earlier (a host that goes on after an interrupted call).
pub fn clear() {
    SIGNAL.store(0, Ordering::SeqCst);
}

/// The check that experiment stages poll on their copies: a signal received (or the host's
/// interrupt).
pub const STOP: conbal_core::program::Stop = conbal_core::program::Stop(Some(stop_now));

fn stop_now() -> bool {
    received().is_some()
}

/// The signal received since [`install`] (or reported by the host's poll), if any.
pub fn received() -> Option<i32> {
    if let s @ 1.. = SIGNAL.load(Ordering::SeqCst) {
        return Some(s as i32);
    }
    let poll = POLL.get()?;
    let now = START.get_or_init(Instant::now).elapsed().as_micros() as u64;
    if now.saturating_sub(LAST_POLL.load(Ordering::Relaxed)) < POLL_EVERY.as_micros() as u64 {
        return None;
    }
    LAST_POLL.store(now, Ordering::Relaxed);
    if poll() {
        SIGNAL.store(2, Ordering::SeqCst);
        return Some(2);
    }
    None
}
