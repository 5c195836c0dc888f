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
    let style = conbal_stats::picture::Style {
        sliding,
        sizes,
        caption: caption(&ck.run),
    };
    conbal_stats::picture::draw_with(&scene, out, size, &style)?;
    println!(
        "conbal picture: {} spheres, {} bars; {}",
        scene.discs.len(),
        scene.bars.len(),
        out.display()
    );
    Ok(())
}

/// What a picture shows: the stage of the state, the run's total shear strain γ (2D) or γoct
/// (3D) since the packing was generated, p and the step.
pub fn caption(run: &conbal_core::program::Run) -> String {
    use conbal_core::math::{gamma_invariant, mean_normal};
    let w = &run.world;
    let dim = w.dim();
    let at = match run.stages.get(run.progress.stage) {
        Some(st) if run.progress.stage_steps > 0 => {
            format!("stage {} ({})", run.progress.stage + 1, st.name)
        }
        _ => match run.progress.ended.last() {
            Some((name, _, _)) => format!("end of stage {} ({name})", run.progress.ended.len()),
            None => "start".to_string(),
        },
    };
    let g = match dim {
        conbal_core::math::Dim::Two => "γ",
        conbal_core::math::Dim::Three => "γoct",
    };
    format!(
        "{at}: {g} = {:.3} %, p = {:.1} kPa, step {}",
        100.0 * gamma_invariant(&w.strain, dim),
        1e-3 * mean_normal(&w.measures.stress, dim),
        w.step
    )
}
