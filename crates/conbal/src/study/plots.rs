//! The figures of a study: each headline measure against each numeric varied key, one curve per
//! combination of the other keys' values (`plots/MEASURE--KEY.png` and `.svg`).

use super::{numeric, Table};
use anyhow::Result;
use conbal_stats::plot::{Figure, Series};
use std::path::{Path, PathBuf};

/// The measures drawn (the end of the name after the stage), the stage types they are drawn
/// for, and their axis labels and scales (angles in degrees, strains in %).
const HEADLINES: [(&str, &[&str], &str, f64); 14] = [
    (
        "peak.friction_angle",
        TRIAXIAL,
        "peak friction angle φ (°)",
        1.0,
    ),
    (
        "critical_state.friction_angle",
        TRIAXIAL,
        "critical-state friction angle φcs (°)",
        1.0,
    ),
    (
        "critical_state.void_ratio",
        TRIAXIAL,
        "critical-state void ratio e",
        1.0,
    ),
    (
        "critical_state.stress_ratio",
        TRIAXIAL,
        "critical-state stress ratio M",
        1.0,
    ),
    (
        "end.stress_ratio",
        TRIAXIAL,
        "stress ratio q/p at the end",
        1.0,
    ),
    (
        "end.shear_stress_ratio",
        SHEAR,
        "stress ratio τ/p at the end (τoct in 3D)",
        1.0,
    ),
    (
        "end.volumetric_strain",
        SHEARING,
        "volumetric strain at the end (%)",
        100.0,
    ),
    ("end.ru", SHEARING, "pore pressure ratio ru at the end", 1.0),
    (
        "cycles_to_liquefaction.ru",
        CYCLIC,
        "cycles to ru = 0.9",
        1.0,
    ),
    (
        "cycles_to_liquefaction.double_amplitude",
        CYCLIC,
        "cycles to 5 % double amplitude",
        1.0,
    ),
    ("gmax", DYNAMIC, "Gmax (MPa)", 1e-6),
    ("shear_modulus", STIFFNESS, "shear modulus G (MPa)", 1e-6),
    ("k0", OEDOMETER, "K0", 1.0),
    ("void_ratio", PREPARATION, "void ratio e of the sample", 1.0),
];
const TRIAXIAL: &[&str] = &["triaxial"];
const SHEARING: &[&str] = &["triaxial", "shear", "strain", "cyclic"];
const SHEAR: &[&str] = &["shear", "strain", "cyclic"];
const CYCLIC: &[&str] = &["cyclic"];
const DYNAMIC: &[&str] = &["dynamic-properties"];
const STIFFNESS: &[&str] = &["stiffness"];
const OEDOMETER: &[&str] = &["oedometer"];
const PREPARATION: &[&str] = &["compaction"];

/// The measures of `t` to draw: headline ones of their stage types that differ between the
/// points.
fn drawn(t: &Table) -> Vec<(String, &'static str, f64)> {
    t.measures
        .iter()
        .filter_map(|m| {
            let (_, _, label, scale) = HEADLINES.iter().find(|(h, types, _, _)| {
                t.stages.iter().any(|(prefix, ty)| {
                    *m == format!("{prefix}.{h}") && types.contains(&ty.as_str())
                })
            })?;
            let v: Vec<f64> = t.column(m).into_iter().filter(|x| x.is_finite()).collect();
            let (lo, hi) = v
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                    (a.min(x), b.max(x))
                });
            // A pore pressure ratio of drained stages is round-off about 0: not drawn.
            let big = !m.ends_with(".end.ru") || hi.abs().max(lo.abs()) > 0.01;
            (big && v.len() >= 2 && hi - lo > 1e-9 * hi.abs().max(lo.abs()))
                .then(|| (m.clone(), *label, *scale))
        })
        .collect()
}

/// Writes the study's figures into `dir`; returns the files written.
pub fn write(t: &Table, dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    // The figures of an earlier call go: the measures drawn may have changed.
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.contains("--") && (name.ends_with(".png") || name.ends_with(".svg")) {
            std::fs::remove_file(e.path())?;
        }
    }
    let measures = drawn(t);
    if measures.is_empty() {
        return Ok(files);
    }
    std::fs::create_dir_all(dir)?;
    for (k, key) in t.keys.iter().enumerate() {
        let xs: Vec<Option<f64>> = t
            .rows
            .iter()
            .map(|(p, _, _)| numeric(&p.values[k]))
            .collect();
        if xs.iter().any(Option::is_none) {
            continue;
        }
        for (m, label, scale) in &measures {
            let ys = t.column(m);
            // One curve per combination of the other keys' values.
            let mut curves: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
            for (row, (p, _, _)) in t.rows.iter().enumerate() {
                let others: Vec<String> = t
                    .keys
                    .iter()
                    .zip(&p.values)
                    .enumerate()
                    .filter(|(j, _)| *j != k)
                    .map(|(_, (key, v))| {
                        format!(
                            "{} = {}",
                            short(key),
                            super::keys::text(v).trim_matches('"')
                        )
                    })
                    .collect();
                let name = others.join(", ");
                let (Some(x), y) = (xs[row], ys[row] * scale) else {
                    continue;
                };
                if !y.is_finite() {
                    continue;
                }
                match curves.iter_mut().find(|(n, _)| *n == name) {
                    Some((_, pts)) => pts.push((x, y)),
                    None => curves.push((name, vec![(x, y)])),
                }
            }
            // Each curve with its points marked, in one colour.
            let mut series = Vec::new();
            for (c, (name, mut pts)) in curves.into_iter().enumerate() {
                pts.sort_by(|a, b| a.0.total_cmp(&b.0));
                let colour = Some(conbal_stats::plot::palette(c));
                let mut dots = Series::new(
                    if pts.len() < 2 {
                        name.clone()
                    } else {
                        String::new()
                    },
                    pts.clone(),
                );
                dots.marker = true;
                dots.colour = colour;
                if pts.len() >= 2 {
                    let mut line = Series::new(name, pts);
                    line.colour = colour;
                    series.push(line);
                }
                series.push(dots);
            }
            if series.is_empty() {
                continue;
            }
            let f = Figure {
                name: format!("{}--{}", super::folder_name(m), super::folder_name(key)),
                title: format!("{m} against {key}"),
                x: format!("{key} (SI)"),
                y: label.to_string(),
                series,
                equal: false,
                levels: Vec::new(),
                log_x: false,
            };
            files.extend(conbal_stats::plot::write(&f, dir)?);
        }
    }
    Ok(files)
}

/// A key's last part, for legends.
fn short(key: &str) -> &str {
    key.rsplit('.').next().unwrap_or(key)
}
