//! SIGINT and SIGTERM during a run: the handler only records the signal; the run's observer sees
//! it after the current step, stops the run cleanly, and the caller writes `interrupted.ckpt` and
//! `summary.json` and exits with 128 + the signal (130, 143).

use std::sync::atomic::{AtomicI32, Ordering};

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

/// The signal received since [`install`], if any.
pub fn received() -> Option<i32> {
    match SIGNAL.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s),
    }
}
