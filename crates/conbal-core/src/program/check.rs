//! Structural validation of a run read from outside (a checkpoint): the world's
//! ([`World::check`](crate::state::World::check)), and the programme's position in its stages.

use super::{Run, StageKind};
use crate::state::InvalidState;

fn fail(msg: String) -> Result<(), InvalidState> {
    Err(InvalidState(msg))
}

impl Run {
    /// Checks the structure of the whole run: the world, and the programme's position in its
    /// stages.
    pub fn check(&self) -> Result<(), InvalidState> {
        self.world.check()?;
        let pr = &self.progress;
        if pr.stage > self.stages.len() {
            return fail(format!(
                "at stage {} of a programme of {}",
                pr.stage + 1,
                self.stages.len()
            ));
        }
        for (k, st) in self.stages.iter().enumerate() {
            let ok = st.max_rate.is_finite()
                && st.max_rate >= 0.0
                && st.gain.is_finite()
                && st.integral_gain.is_finite()
                && match &st.kind {
                    StageKind::YieldLocus(l) => l.probes >= 1 && l.rate > 0.0,
                    StageKind::Cyclic(c) => c.cycles >= 1,
                    _ => true,
                };
            if !ok {
                return fail(format!("stage {}: invalid parameters", self.number(k)));
            }
        }
        if let Some(StageKind::Cyclic(c)) = self.stages.get(pr.stage).map(|s| &s.kind) {
            if pr.leg > 2 * c.cycles as usize || !pr.reversal_strain.is_finite() {
                return fail(format!(
                    "cyclic stage at leg {} of {}",
                    pr.leg,
                    2 * c.cycles
                ));
            }
        }
        Ok(())
    }
}
