//! `conbal stats`: the micromechanical statistics of a checkpointed state.

use crate::io::checkpoint::read_checkpoint;
use crate::io::stats::write_stats;
use crate::InputError;
use anyhow::Result;
use std::path::{Path, PathBuf};

/// Writes the statistics of `checkpoint` into `out` (default: `stats/` beside it).
pub fn run(checkpoint: &Path, out: Option<PathBuf>) -> Result<()> {
    let ck = read_checkpoint(checkpoint).map_err(|e| InputError(format!("{e:#}")))?;
    let dir = out.unwrap_or_else(|| {
        checkpoint
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default()
            .join("stats")
    });
    let st = write_stats(&ck.run.world, &dir, true)?;
    println!(
        "conbal stats: {} contacts, cn {:.3}, cn_mech {:.3}, sliding {:.3}; {}",
        st.contacts,
        st.cn,
        st.cn_mech,
        st.sliding_fraction,
        dir.display()
    );
    Ok(())
}
