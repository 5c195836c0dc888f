//! `conbal picture`: the force-chain picture of a checkpointed state.

use crate::io::checkpoint::read_checkpoint;
use crate::InputError;
use anyhow::Result;
use std::path::Path;

/// Draws the state of `checkpoint` into `out` (`.svg` or `.png`, `size` pixels on the longer
/// side), sliding contacts in red and spheres filled by size if asked.
pub fn run(checkpoint: &Path, out: &Path, size: u32, sliding: bool, sizes: bool) -> Result<()> {
    let ck = read_checkpoint(checkpoint).map_err(|e| InputError(format!("{e:#}")))?;
    if !(100..=20000).contains(&size) {
        return Err(InputError(format!("--size {size}: pixels in [100, 20000]")).into());
    }
    let ext = out.extension().and_then(|e| e.to_str()).unwrap_or("");
    if !matches!(ext, "svg" | "png") {
        return Err(InputError(format!(
            "--out {}: the picture must end in .svg or .png",
            out.display()
        ))
        .into());
    }
    let scene = conbal_stats::picture::scene(&ck.run.world);
    let style = conbal_stats::picture::Style { sliding, sizes };
    conbal_stats::picture::draw_with(&scene, out, size, &style)?;
    println!(
        "conbal picture: {} spheres, {} bars; {}",
        scene.discs.len(),
        scene.bars.len(),
        out.display()
    );
    Ok(())
}
