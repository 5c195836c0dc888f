//! `conbal plot`: the plots of a run folder (`history.csv`, `loci.csv` and
//! `dynamic_properties*.csv` if any) or of a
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
    n += dynamic_figures(dir, &out)?;
    println!(
        "conbal plot: {n} files from {}; {}",
        src.display(),
        out.display()
    );
    Ok(())
}

/// Redraws the figure of every `dynamic_properties*.csv` of a run folder (with the p0 of its
/// `.json`); returns the number of files written.
fn dynamic_figures(dir: &Path, out: &Path) -> Result<usize> {
    use conbal_stats::dynamic::{write_figure, Measured};
    let mut n = 0;
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|f| f.starts_with("dynamic_properties") && f.ends_with(".csv"))
        .collect();
    names.sort();
    for f in names {
        let stem = f.trim_end_matches(".csv").to_string();
        let t = io::read_table(&dir.join(&f)).map_err(|e| InputError(format!("{e:#}")))?;
        let m = Measured::from_table(&t, "conbal")
            .map_err(|e| InputError(format!("{}: {e}", dir.join(&f).display())))?;
        let p0 = std::fs::read_to_string(dir.join(format!("{stem}.json")))
            .ok()
            .and_then(|s| serde_json::from_str::<serde_json::Value>(&s).ok())
            .and_then(|j| j["p0"].as_f64())
            .unwrap_or(100e3);
        n += write_figure(&[m], p0, out, &stem)?.len();
    }
    Ok(n)
}
