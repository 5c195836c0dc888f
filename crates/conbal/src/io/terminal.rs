//! What a run shows on the terminal: the progress bar (and the fraction done, for a study's
//! display), and the notices a stage leaves at its end.

use super::writer::{Folder, Output};
use crate::progress::Bar;
use anyhow::Result;
use conbal_core::program::Run;

/// The progress bar and the notices, on the rank that writes the folder.
pub struct Terminal {
    bar: Bar,
    /// Where the fraction of the run done goes, for a study's display
    /// ([`crate::progress::sharing`]).
    share: Option<std::sync::Arc<std::sync::atomic::AtomicU64>>,
    root: bool,
}

impl Terminal {
    /// The terminal of the rank that writes the folder (`root`; a bar unless `quiet`), or of
    /// another rank (nothing shown).
    pub fn new(root: bool, quiet: bool) -> Terminal {
        Terminal {
            bar: Bar::new(quiet || !root),
            share: if root { crate::progress::share() } else { None },
            root,
        }
    }

    /// Prints `msg` on the rank that writes the folder (under the progress bar).
    pub fn println(&self, msg: &str) {
        if self.root {
            self.bar.println(msg);
        }
    }

    /// Whether the run is quiet (no progress bar, no notices on the terminal).
    pub fn quiet(&self) -> bool {
        self.bar.quiet()
    }

    /// Clears the bar at the end of the run.
    pub fn finish(&mut self) {
        self.bar.finish();
    }
}

impl Output for Terminal {
    fn step(&mut self, run: &Run, _f: &Folder) -> Result<()> {
        if run.world.step.is_multiple_of(100) && self.root {
            self.bar.update(run);
            if let Some(s) = &self.share {
                let f = crate::progress::run_fraction(run);
                s.store(f.to_bits(), std::sync::atomic::Ordering::Relaxed);
            }
        }
        Ok(())
    }

    fn stage_end(&mut self, run: &Run, index: usize, _f: &Folder) -> Result<()> {
        if let Some(msg) = compaction_report(run, index) {
            self.println(&msg);
        }
        Ok(())
    }
}

/// What a compaction to a density target says at its end: the void-ratio limits it found (to be
/// reused), and whether it met its target.
fn compaction_report(run: &Run, index: usize) -> Option<String> {
    use conbal_core::program::StageKind;
    let StageKind::Compact(c) = &run.stages[index].kind else {
        return None;
    };
    let w = &run.world;
    let t = c.target_porosity(w)?;
    let target = t / (1.0 - t);
    let e = run.progress.ended.get(index)?.void_ratio;
    let mut out = Vec::new();
    if let Some(l) = w.params.void_ratio_limits.filter(|l| l.simulated) {
        out.push(format!(
            "conbal: void-ratio limits of these grains: e_min = {:.4} (frictionless compaction), \
             e_max = {:.4} (compaction at friction {}); reuse them with \
             `packing.void_ratio_limits = {{ e_min = {:.4}, e_max = {:.4} }}`",
            l.e_min,
            l.e_max,
            conbal_core::program::density::LOOSE_FRICTION,
            l.e_min,
            l.e_max
        ));
    }
    if (e - target).abs() > VOID_RATIO_TOLERANCE {
        let advice = if e < target {
            "denser than asked even at the starting friction: raise `packing.compaction_friction` \
             (or the initial porosity)"
        } else {
            "looser than asked even frictionless: lower the target"
        };
        out.push(format!(
            "conbal: warning: the preparation ended at void ratio {e:.4}, not the target \
             {target:.4} (±{VOID_RATIO_TOLERANCE}): {advice}"
        ));
    }
    (!out.is_empty()).then(|| out.join("\n"))
}

/// How close to its target void ratio a compaction must end for summary.json to call the target
/// met (and for `conbal run` not to warn).
pub const VOID_RATIO_TOLERANCE: f64 = 0.01;
