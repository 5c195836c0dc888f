//! `[output]`: how often history rows and checkpoints are written, and the optional outputs.

use super::RawOutput;
use crate::ctx::Ctx;
use crate::{OutputConfig, ScenarioError};

/// History rows a cyclic stage writes per cycle by default, besides those every `every` steps:
/// 40, a row every 9° of phase, so that a loop is drawn as a curve and not as a polygon of the
/// few rows `every` gives at the default rates (about 5 per cycle).
pub const DEFAULT_ROWS_PER_CYCLE: u32 = 40;

/// The output settings of `[output]`.
pub(crate) fn parse(cx: &Ctx, ro: &RawOutput) -> Result<OutputConfig, ScenarioError> {
    let every = ro.every.unwrap_or(100);
    if every < 1 {
        return Err(cx.bad("output.every", every, "a number of steps ≥ 1"));
    }
    let ck = ro.checkpoint_every.unwrap_or(0);
    if ck < 0 {
        return Err(cx.bad(
            "output.checkpoint_every",
            ck,
            "a number of steps ≥ 0 (0: only at stage ends)",
        ));
    }
    let minutes = cx.range(
        "output.checkpoint_minutes",
        ro.checkpoint_minutes.unwrap_or(10.0),
        0.0,
        1e6,
        "minutes of wall time between checkpoints, ≥ 0 (0: none)",
    )?;
    let per_cycle = ro.rows_per_cycle.unwrap_or(DEFAULT_ROWS_PER_CYCLE as i64);
    if !(0..=10_000).contains(&per_cycle) {
        return Err(cx.bad(
            "output.rows_per_cycle",
            per_cycle,
            "rows per cycle of a cyclic stage in [0, 10000] (0: every `every` steps only)",
        ));
    }
    Ok(OutputConfig {
        every: every as u64,
        rows_per_cycle: per_cycle as u32,
        checkpoint_every: ck as u64,
        stats: ro.stats.unwrap_or(false),
        vtk: ro.vtk.unwrap_or(false),
        checkpoint_minutes: minutes,
    })
}
