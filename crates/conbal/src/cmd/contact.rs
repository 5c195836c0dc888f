//! `conbal contact`: the single-contact laboratory: one contact driven along a path of segments,
//! `contact.csv` written atomically (schema in [`conbal_stats::history::contact`]).

use crate::io::write_atomic;
use crate::InputError;
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};

/// The laboratory file `text` (named `file` in messages) driven along its path: the text of
/// `contact.csv` and the number of increments.
pub fn contact_csv(text: &str, file: &str) -> Result<(String, usize)> {
    let lab = conbal_scenario::contact::parse_contact(text, file)
        .map_err(|e| InputError(e.to_string()))?;
    let rows = conbal_core::lab::run(&lab.law, &lab.pair, &lab.segments)
        .map_err(|e| InputError(format!("{file}: {e}")))?;
    let mut csv = conbal_stats::history::contact::ALL.join(",") + "\n";
    for r in &rows {
        csv.push_str(&format!(
            "{},{},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e}\n",
            r.segment,
            r.increment,
            r.overlap,
            r.disp_t[0],
            r.disp_t[1],
            r.fn_,
            r.ft[0],
            r.ft[1],
            r.dissipated,
            r.roll[0],
            r.roll[1],
            r.mr[0],
            r.mr[1],
            r.twist,
            r.mt
        ));
    }
    Ok((csv, rows.len()))
}

/// `conbal contact`: parse, drive, write `contact.csv` atomically.
pub fn run(path: &Path, out: Option<PathBuf>) -> Result<()> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| InputError(format!("{}: cannot read the file ({e})", path.display())))?;
    let file = path.display().to_string();
    let (csv, n) = contact_csv(&text, &file)?;
    let dir = out.unwrap_or_else(|| {
        PathBuf::from(
            path.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "contact".into()),
        )
    });
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    write_atomic(&dir.join("contact.csv"), csv.as_bytes())?;
    println!(
        "conbal contact: {} increments; {}",
        n,
        dir.join("contact.csv").display()
    );
    Ok(())
}
