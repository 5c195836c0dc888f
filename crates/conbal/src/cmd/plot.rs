//! `conbal plot`: the plots of a run folder (`history.csv`, `loci.csv` and
//! `dynamic_properties*.csv` if any) or of a
//! laboratory folder (`contact.csv`), as PNG and SVG in `DIR/plots`; with several run folders,
//! also their triaxial stages in one e–log p′ figure with their critical states.

use crate::io::{self, loci};
use crate::InputError;
use anyhow::{Context, Result};
use std::path::Path;

/// Draws the plots of each folder of `dirs`, and with several the critical-state figure that
/// compares them into `out` (which several folders need).
pub fn run_all(dirs: &[std::path::PathBuf], out: Option<&Path>) -> Result<()> {
    if dirs.len() > 1 && out.is_none() {
        return Err(InputError(
            "several folders: give `--out DIR` for the figure that compares them".into(),
        )
        .into());
    }
    for d in dirs {
        run(d)?;
    }
    if let (true, Some(out)) = (dirs.len() > 1, out) {
        let files = critical_state(dirs, out)?;
        println!(
            "conbal plot: the critical states of {} runs; {}",
            dirs.len(),
            files[0].display()
        );
    }
    Ok(())
}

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

/// The critical-state figure of several run folders `dirs` (each labelled by its folder name),
/// written as `OUT/critical_state.png` and `.svg`; returns the paths.
pub fn critical_state(dirs: &[std::path::PathBuf], out: &Path) -> Result<Vec<std::path::PathBuf>> {
    use conbal_stats::plot;
    let mut tables = Vec::new();
    for dir in dirs {
        let f = dir.join("history.csv");
        if !f.exists() {
            return Err(InputError(format!(
                "{}: no history.csv (not a run folder)",
                dir.display()
            ))
            .into());
        }
        let t = io::read_table(&f).map_err(|e| InputError(format!("{e:#}")))?;
        let (_, stages) = io::run_meta(dir, &t);
        let label = dir
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| dir.display().to_string());
        tables.push((label, t, stages));
    }
    let runs: Vec<(String, &plot::Table, Vec<plot::StageInfo>)> = tables
        .iter()
        .map(|(l, t, s)| (l.clone(), t, s.clone()))
        .collect();
    let fig = plot::critical_state_figure(&runs).map_err(|e| InputError(format!("{e}")))?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    Ok(plot::write(&fig, out)?)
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
