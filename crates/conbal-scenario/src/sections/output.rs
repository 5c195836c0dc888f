//! `[output]`: how often history rows and checkpoints are written, and the optional outputs.

use super::RawOutput;
use crate::ctx::Ctx;
use crate::{OutputConfig, ScenarioError};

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
    Ok(OutputConfig {
        every: every as u64,
        checkpoint_every: ck as u64,
        stats: ro.stats.unwrap_or(false),
        vtk: ro.vtk.unwrap_or(false),
        checkpoint_minutes: minutes,
    })
}
