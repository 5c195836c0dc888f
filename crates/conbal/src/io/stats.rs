//! A statistics folder: `stats.json`, one CSV per distribution and the figure.

use super::write_atomic;
use anyhow::{Context, Result};
use std::path::Path;

/// Statistics of a state into `dir`: `stats.json`, one CSV per distribution, `stats.png`/`.svg`.
/// For a part of a world spread over ranks, the statistics are collective and `root` (rank 0)
/// alone writes.
pub fn write_stats(
    w: &conbal_core::state::World,
    dir: &Path,
    root: bool,
) -> Result<conbal_stats::Stats> {
    let st = conbal_stats::stats(w, &conbal_stats::Options::default());
    if !root {
        return Ok(st);
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    write_atomic(
        &dir.join("stats.json"),
        serde_json::to_string_pretty(&st)?.as_bytes(),
    )?;
    for (name, h) in [
        ("contact_angle.csv", &st.contact_angle),
        ("mobilized_angle.csv", &st.mobilized),
        ("normal_force.csv", &st.normal_force),
    ] {
        write_atomic(&dir.join(name), conbal_stats::histogram_csv(h).as_bytes())?;
    }
    let mut z = String::from("contacts,particles\n");
    for (k, n) in st.coordination.iter().enumerate() {
        z.push_str(&format!("{k},{n}\n"));
    }
    write_atomic(&dir.join("coordination.csv"), z.as_bytes())?;
    conbal_stats::figure::write(&st, dir)?;
    Ok(st)
}
