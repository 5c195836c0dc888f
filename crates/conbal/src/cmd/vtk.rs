//! `conbal vtk`: VTK XML files for ParaView, particles and contacts of each checkpoint, and
//! `run.pvd` listing them by time.

use crate::io::checkpoint::read_checkpoint;
use crate::io::write_atomic;
use crate::InputError;
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};

/// Writes the VTK files of `checkpoints` into `out`.
pub fn run(checkpoints: &[PathBuf], out: &Path) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut entries = Vec::new();
    for ck in checkpoints {
        let c = read_checkpoint(ck).map_err(|e| InputError(format!("{e:#}")))?;
        let stem = ck
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "state".into());
        let [pp, pc] = conbal_stats::vtk::write_state(&c.run.world, out, &stem, true)?;
        let name = |p: &Path| {
            p.file_name()
                .unwrap_or_default()
                .to_string_lossy()
                .into_owned()
        };
        entries.push((c.run.world.time, name(&pp), name(&pc)));
    }
    write_atomic(
        &out.join("run.pvd"),
        conbal_stats::vtk::pvd(&entries).as_bytes(),
    )?;
    println!(
        "conbal vtk: {} states; open {} in ParaView",
        entries.len(),
        out.join("run.pvd").display()
    );
    Ok(())
}
