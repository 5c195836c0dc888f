//! The void-ratio limits of a packing's grains, found by conbal's own compactions (the usual DEM
//! stand-in for the laboratory's e_min and e_max tests, which differ and are named apart): the
//! generated loose gas compacted to the preparation's pressure **frictionless** gives the densest
//! state e_min, and compacted with the high friction [`LOOSE_FRICTION`] (rolling resistance, if
//! the law has it, kept) the loosest e_max. Both run on copies of the state before the
//! preparation, which then aims at its relative density between them.

use super::stages::{Compact, Density};
use super::{run_copy, Flow, Observer, Progress, Run, RunError, Stage, StageKind, Stop};
use crate::packing::VoidRatioLimits;
use crate::step::Pipeline;

/// Contact friction of the compaction that finds e_max: a sliding resistance well above any
/// mineral's (quartz ≈ 0.5), so that the packing locks as soon as grains touch.
pub const LOOSE_FRICTION: f64 = 1.0;

struct Quiet;
impl Observer for Quiet {
    fn step(&mut self, _: &Run) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        Ok(Flow::Continue)
    }
}

/// Whether stage `index` of `run` is a compaction to a relative density whose world has no
/// void-ratio limits yet.
pub fn needs_limits(run: &Run, index: usize) -> bool {
    let relative = matches!(
        run.stages.get(index).map(|s| &s.kind),
        Some(StageKind::Compact(Compact {
            target: Some(Density::Relative(_)),
            ..
        }))
    );
    relative && run.world.params.void_ratio_limits.is_none()
}

/// The void ratio of the world of `run` after compaction stage `index` run on a copy with
/// friction `mu` and no density target.
fn compacted(run: &Run, index: usize, mu: f64, stop: Stop) -> Result<f64, RunError> {
    let st = &run.stages[index];
    let StageKind::Compact(c) = st.kind else {
        unreachable!("needs_limits checked the stage")
    };
    let mut copy = Run {
        world: run.world.clone(),
        stages: vec![Stage {
            name: format!("limits at friction {mu}"),
            kind: StageKind::Compact(Compact {
                friction: mu,
                target: None,
                ..c
            }),
            ..st.clone()
        }],
        progress: Progress::default(),
    };
    run_copy(&mut copy, &mut Pipeline::new(), &mut Quiet, stop)?;
    Ok(copy.world.void_ratio())
}

/// Finds the void-ratio limits for compaction stage `index` of `run` (see the module docs), on
/// copies of its world; [`RunError::Stopped`] when `stop` asks for it.
pub fn find_limits(run: &Run, index: usize, stop: Stop) -> Result<VoidRatioLimits, RunError> {
    let e_min = compacted(run, index, 0.0, stop)?;
    let e_max = compacted(run, index, LOOSE_FRICTION, stop)?;
    Ok(VoidRatioLimits {
        e_min,
        e_max,
        simulated: true,
    })
}
