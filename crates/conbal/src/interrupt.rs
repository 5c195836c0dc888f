//! SIGINT and SIGTERM during a run: the handler only records the signal; the run's observer sees
//! it after the current step, stops the run cleanly, and the caller writes `interrupted.ckpt` and
//! `summary.json` and exits with 128 + the signal (130, 143).

use std::sync::atomic::{AtomicI32, AtomicU64, Ordering};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// The signal received, 0 for none.
static SIGNAL: AtomicI32 = AtomicI32::new(0);

/// A run ended by a signal: exit code 128 + `0`.
#[derive(Debug)]
pub struct Interrupted(pub i32);

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "interrupted by signal {}", self.0)
    }
}

impl std::error::Error for Interrupted {}

#[cfg(unix)]
extern "C" fn record(sig: libc::c_int) {
    // Async-signal-safe: one atomic store.
    SIGNAL.store(sig, Ordering::SeqCst);
}

/// Installs the handlers for SIGINT and SIGTERM (the run stops after its current step).
pub fn install() {
    #[cfg(unix)]
    // SAFETY: `record` only stores to an atomic, which is async-signal-safe; installed before the
    // run's threads start their work.
    unsafe {
        let handler = record as extern "C" fn(libc::c_int) as libc::sighandler_t;
        libc::signal(libc::SIGINT, handler);
        libc::signal(libc::SIGTERM, handler);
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
        return Some(s);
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
