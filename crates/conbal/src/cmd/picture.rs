//! `conbal picture`: the force-chain picture of a checkpointed state.

use crate::io::checkpoint::read_checkpoint;
use crate::InputError;
use anyhow::Result;
use conbal_stats::picture::View;
use std::path::Path;

/// What part of the state to draw, as given on the command line.
pub struct ViewArgs {
    /// `--slice`: the fraction of the third cell vector of the cutting plane.
    pub slice: Option<f64>,
    /// `--window`: fractions of the first two cell vectors, from and to.
    pub window: Option<Vec<f64>>,
}

impl ViewArgs {
    /// The view, or the option that is wrong and what it may be (`two_d`: the state is 2D).
    fn view(&self, two_d: bool) -> Result<View, InputError> {
        let mut v = View::default();
        if let Some(s) = self.slice {
            if two_d {
                return Err(InputError(format!(
                    "--slice {s}: only for 3D states (a 2D state is drawn whole)"
                )));
            }
            if !(0.0..1.0).contains(&s) {
                return Err(InputError(format!(
                    "--slice {s}: a fraction of the third cell vector in [0, 1)"
                )));
            }
            v.slice = s;
        }
        if let Some(w) = &self.window {
            let ok = w.len() == 4
                && w.iter().all(|x| (0.0..=1.0).contains(x))
                && w[0] < w[2]
                && w[1] < w[3];
            if !ok {
                let given: Vec<String> = w.iter().map(|x| x.to_string()).collect();
                return Err(InputError(format!(
                    "--window {}: S1FROM,S2FROM,S1TO,S2TO, fractions of the cell vectors in [0, 1] \
                     with FROM < TO, e.g. 0,0,0.2,0.2",
                    given.join(",")
                )));
            }
            v.window = [w[0], w[1], w[2], w[3]];
        }
        Ok(v)
    }
}

/// Draws the state of `checkpoint` into `out` (`.svg` or `.png`, `size` pixels on the longer
/// side), sliding contacts in red and spheres filled by size if asked, the part of it `view` says.
pub fn run(
    checkpoint: &Path,
    out: &Path,
    size: u32,
    sliding: bool,
    sizes: bool,
    view: ViewArgs,
) -> Result<()> {
    let ck = read_checkpoint(checkpoint).map_err(|e| InputError(format!("{e:#}")))?;
    let view = view.view(ck.run.world.dim() == conbal_core::math::Dim::Two)?;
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
    let scene = conbal_stats::picture::scene_of(&ck.run.world, &view);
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

/// What a picture shows: the stage of the state, its strain since that stage started (along
/// the stage's direction where it has one, as `history.csv`'s `stage_gamma`; else γ in 2D, γoct
/// in 3D), p and the step.
pub fn caption(run: &conbal_core::program::Run) -> String {
    use conbal_core::math::mean_normal;
    let w = &run.world;
    let dim = w.dim();
    let (at, index) = match run.stages.get(run.progress.stage) {
        Some(st) if run.progress.stage_steps > 0 => (
            format!("stage {} ({})", run.number(run.progress.stage), st.name),
            Some(run.progress.stage),
        ),
        _ => match run.progress.ended.last() {
            Some(e) => {
                let i = run.progress.ended.len() - 1;
                (
                    format!("end of stage {} ({})", run.number(i), e.name),
                    Some(i),
                )
            }
            None => ("start".to_string(), None),
        },
    };
    let g = match dim {
        conbal_core::math::Dim::Two => "γ",
        conbal_core::math::Dim::Three => "γoct",
    };
    let strain = match index {
        Some(i) => format!("strain of the stage {:.3} %", 100.0 * run.stage_along(i)),
        None => format!(
            "{g} = {:.3} %",
            100.0 * conbal_core::math::gamma_invariant(&w.strain, dim)
        ),
    };
    format!(
        "{at}: {strain}, p = {:.1} kPa, step {}",
        1e-3 * mean_normal(&w.measures.stress, dim),
        w.step
    )
}
