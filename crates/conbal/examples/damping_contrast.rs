//! The docs' figure of the small-strain damping contrast: G/Gmax and D of two or more run folders
//! with a dynamic-properties stage, on one figure with the reference curves, and their damping
//! ratios on logarithmic axes (NAME-log), where the small-strain contrast shows.
//!
//! `cargo run --release --example damping_contrast -- OUT_DIR NAME LABEL=RUN_DIR...`, e.g.
//! `... -- docs/figures damping-contrast mindlin-deresiewicz=runs/md hertz-mindlin=runs/hm`.

use anyhow::{bail, Context, Result};
use conbal_stats::dynamic::{write_damping_log, write_figure, Measured};
use std::path::PathBuf;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 3 {
        bail!("usage: damping_contrast OUT_DIR NAME LABEL=RUN_DIR [LABEL=RUN_DIR ...]");
    }
    let out = PathBuf::from(&args[0]);
    let mut runs = Vec::new();
    let mut p0 = 0.0;
    for a in &args[2..] {
        let (label, dir) = a.split_once('=').context("each run as LABEL=RUN_DIR")?;
        let dir = PathBuf::from(dir);
        let t = conbal::io::read_table(&dir.join("dynamic_properties.csv"))?;
        runs.push(Measured::from_table(&t, label)?);
        let json = std::fs::read_to_string(dir.join("dynamic_properties.json"))
            .with_context(|| format!("reading {}", dir.display()))?;
        let j: serde_json::Value = serde_json::from_str(&json)?;
        p0 = j["p0"].as_f64().unwrap_or(p0);
    }
    std::fs::create_dir_all(&out)?;
    let log_name = format!("{}-log", args[1]);
    let mut files = write_figure(&runs, p0, &out, &args[1])?;
    files.extend(write_damping_log(&runs, p0, &out, &log_name)?);
    for f in files {
        println!("{}", f.display());
    }
    Ok(())
}
