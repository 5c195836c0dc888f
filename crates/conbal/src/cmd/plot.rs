//! `conbal plot`: the plots of a run folder (`history.csv`, and `loci.csv` if any) or of a
//! laboratory folder (`contact.csv`), as PNG and SVG in `DIR/plots`.

use crate::io::{self, loci};
use crate::InputError;
use anyhow::{Context, Result};
use std::path::Path;

/// Draws the plots of the folder `dir`.
pub fn run(dir: &Path) -> Result<()> {
    use conbal_stats::plot;
    let (figs, src) = if dir.join("history.csv").exists() {
        let f = dir.join("history.csv");
        let t = io::read_table(&f).map_err(|e| InputError(format!("{e:#}")))?;
        let (dim, names) = io::run_meta(dir, &t);
        let mut figs = plot::run_figures(&t, dim, &names)
            .map_err(|e| InputError(format!("{}: {e}", f.display())))?;
        figs.extend(loci::loci_figure(dir, dim).map_err(|e| InputError(format!("{e:#}")))?);
        (figs, f)
    } else if dir.join("contact.csv").exists() {
        let f = dir.join("contact.csv");
        let t = io::read_table(&f).map_err(|e| InputError(format!("{e:#}")))?;
        let figs =
            plot::contact_figures(&t).map_err(|e| InputError(format!("{}: {e}", f.display())))?;
        (figs, f)
    } else {
        return Err(InputError(format!(
            "{}: neither history.csv nor contact.csv is there",
            dir.display()
        ))
        .into());
    };
    let out = dir.join("plots");
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let mut n = 0;
    for f in &figs {
        n += plot::write(f, &out)?.len();
    }
    println!(
        "conbal plot: {n} files from {}; {}",
        src.display(),
        out.display()
    );
    Ok(())
}
