//! Run control, apart from the outputs: when a run stops (the step a test asked for, a signal),
//! and how the ranks of a run agree on a stop or a failure so that none is left waiting.

use conbal_core::program::{Flow, Run};
use conbal_core::state::World;

/// A boxed error that crosses the programme's observer calls.
pub type BoxError = Box<dyn std::error::Error + Send + Sync>;

/// What stops a run besides its programme.
#[derive(Debug, Default, Clone, Copy)]
pub struct RunControl {
    /// Stop after this step (tests of resume).
    pub stop_at: Option<u64>,
}

impl RunControl {
    /// Whether the run stops after this step: the step `stop_at` asked for was reached, or a
    /// signal came (on any rank: agreed by [`settle`]).
    pub fn flow(&self, run: &Run) -> Flow {
        if self.stop_at.is_some_and(|s| run.world.step >= s)
            || crate::interrupt::received().is_some()
        {
            Flow::Stop
        } else {
            Flow::Continue
        }
    }
}

/// Whether `mine` holds on any rank of the run of `w` (itself in one process). Collective.
pub fn any(w: &World, mine: bool) -> bool {
    w.ranks.any(mine)
}

/// How every rank goes on after a call that gave `mine` on this one: an error on any rank is an
/// error on every rank (with this rank's message where it failed here), a stop on any rank stops
/// every rank. Collective.
pub fn settle(w: &World, mine: Result<Flow, BoxError>) -> Result<Flow, BoxError> {
    let code = match &mine {
        Ok(Flow::Continue) => 0,
        Ok(Flow::Stop) => 1,
        Err(_) => 2,
    };
    let all = w.ranks.max_u8(code);
    match (all, mine) {
        (_, Err(e)) => Err(e),
        (2, Ok(_)) => Err("another rank could not write the outputs (rank 0 says why)".into()),
        (1, Ok(_)) => Ok(Flow::Stop),
        (_, Ok(f)) => Ok(f),
    }
}

/// The test suite's fault on one rank alone: with `CONBAL_TEST_FAIL_RANK=R` (the MPI tests
/// only), rank R panics after step 100, so that a failure the other ranks do not share can be
/// checked to end every rank instead of leaving them waiting.
pub fn fail_point(run: &Run) {
    static RANK: std::sync::OnceLock<Option<usize>> = std::sync::OnceLock::new();
    let ranks = &run.world.ranks;
    if ranks.part().is_none() {
        return;
    }
    let fail = RANK.get_or_init(|| {
        std::env::var("CONBAL_TEST_FAIL_RANK")
            .ok()
            .and_then(|v| v.parse().ok())
    });
    if *fail == Some(ranks.rank()) && run.world.step > 100 {
        panic!(
            "CONBAL_TEST_FAIL_RANK: a failure on rank {} alone",
            ranks.rank()
        );
    }
}
