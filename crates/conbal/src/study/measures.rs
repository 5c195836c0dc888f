//! What a finished run measured, as named numbers: one study row, or what a calibration's
//! scalar targets name. Per stage `NAME.KEY` (the stage's `name`; `NAME#N` when several share
//! it): the numbers of its `summary.json` entry (`void_ratio`, `k0`, `peak.friction_angle`,
//! `critical_state.void_ratio`, `cycles_to_liquefaction.ru`, …), its end state from
//! `history.csv` (`end.p`, `end.q`, `end.stress_ratio`, `end.volumetric_strain`, …) and an
//! experiment's results (`gmax`, `g_over_gmax@AMPLITUDE`, `damping_ratio@AMPLITUDE`,
//! `shear_modulus`, …).

use anyhow::{Context, Result};
use conbal_stats::plot::Table;
use serde_json::Value;
use std::path::Path;

/// Named numbers in the order found (NaN: measured as unknown, e.g. a liquefaction criterion
/// never met).
pub type Measures = Vec<(String, f64)>;

/// Keys of a stage's summary entry that name it rather than measure it.
const NOT_MEASURES: [&str; 7] = [
    "number", "name", "type", "ended_by", "control", "drainage", "stage",
];

/// Adds the numbers of `v` under `prefix` (objects flattened with `.`; arrays skipped; a
/// `null` as NaN: a measure the stage reports as not reached).
fn flatten(prefix: &str, v: &Value, out: &mut Measures) {
    match v {
        Value::Number(n) => out.push((prefix.to_string(), n.as_f64().unwrap_or(f64::NAN))),
        Value::Bool(b) => out.push((prefix.to_string(), if *b { 1.0 } else { 0.0 })),
        Value::Null => out.push((prefix.to_string(), f64::NAN)),
        Value::Object(m) => {
            for (k, x) in m {
                if NOT_MEASURES.contains(&k.as_str()) || k == "criteria" || k == "reference_curves"
                {
                    continue;
                }
                flatten(&format!("{prefix}.{k}"), x, out);
            }
        }
        Value::Array(_) | Value::String(_) => {}
    }
}

/// The column prefix of each stage entry: its name, or `name#number` where names repeat.
pub fn stage_prefixes(stages: &[Value]) -> Vec<String> {
    let names: Vec<String> = stages
        .iter()
        .map(|s| s["name"].as_str().unwrap_or("stage").to_string())
        .collect();
    names
        .iter()
        .zip(stages)
        .map(|(n, s)| {
            if names.iter().filter(|m| *m == n).count() > 1 {
                format!("{n}#{}", s["number"].as_u64().unwrap_or(0))
            } else {
                n.clone()
            }
        })
        .collect()
}

/// The end state of stage `number` from the history's last row of it.
fn end_state(t: &Table, number: f64, prefix: &str, out: &mut Measures) {
    let Ok(stage) = t.col("stage") else { return };
    let Some(last) = stage.iter().rposition(|&s| s == number) else {
        return;
    };
    let at = |c: &str| t.col(c).ok().map(|v| v[last]);
    let p = at("p").unwrap_or(f64::NAN);
    let q = at("q").unwrap_or(f64::NAN);
    let mut put = |k: &str, v: Option<f64>| {
        if let Some(v) = v.filter(|v| v.is_finite()) {
            out.push((format!("{prefix}.end.{k}"), v));
        }
    };
    put("p", Some(p));
    put("q", Some(q));
    put("stress_ratio", (p != 0.0).then(|| q / p));
    let tau = at("tau_oct").unwrap_or(f64::NAN);
    put("shear_stress_ratio", (p != 0.0).then(|| tau / p));
    put("axial_strain", at("stage_e11"));
    put("shear_strain", at("stage_gamma"));
    put("volumetric_strain", at("stage_ev"));
    put("coordination", at("cn"));
    put("ru", at("ru"));
    put("cycles", at("cycles"));
}

/// An experiment's results: the numbers of its JSON file, and by amplitude from its CSV.
fn experiment(dir: &Path, number: u64, prefix: &str, out: &mut Measures) -> Result<()> {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return Ok(());
    };
    let mut files: Vec<_> = rd.flatten().map(|e| e.path()).collect();
    files.sort();
    for f in files {
        let name = f
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let kind = ["dynamic_properties", "stiffness"]
            .into_iter()
            .find(|b| name.starts_with(b) && name.ends_with(".json"));
        let Some(kind) = kind else { continue };
        let text =
            std::fs::read_to_string(&f).with_context(|| format!("cannot read {}", f.display()))?;
        let j: Value =
            serde_json::from_str(&text).with_context(|| format!("{}: not JSON", f.display()))?;
        if j["stage"].as_u64() != Some(number) {
            continue;
        }
        let mut own = Measures::new();
        flatten(prefix, &j, &mut own);
        out.extend(
            own.into_iter()
                .filter(|(k, _)| !k.ends_with(".p0") || kind == "dynamic_properties"),
        );
        if kind == "dynamic_properties" {
            let csv = f.with_extension("csv");
            if let Ok(text) = std::fs::read_to_string(&csv) {
                let t = Table::parse(&text, &csv.display().to_string())?;
                let (a, g, d) = (
                    t.col("amplitude")?,
                    t.col("g_over_gmax")?,
                    t.col("damping_ratio")?,
                );
                for k in 0..t.rows() {
                    out.push((format!("{prefix}.g_over_gmax@{:.2e}", a[k]), g[k]));
                    out.push((format!("{prefix}.damping_ratio@{:.2e}", a[k]), d[k]));
                }
            }
        }
    }
    Ok(())
}

/// The column prefix and type of each stage of the run in `dir` (from its `summary.json`).
pub fn stage_types(dir: &Path) -> Vec<(String, String)> {
    let Some(j) = std::fs::read_to_string(dir.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<Value>(&t).ok())
    else {
        return Vec::new();
    };
    let stages = j["stages"].as_array().cloned().unwrap_or_default();
    stage_prefixes(&stages)
        .into_iter()
        .zip(&stages)
        .map(|(p, s)| (p, s["type"].as_str().unwrap_or("").to_string()))
        .collect()
}

/// The measures of the run in `dir` (its `summary.json`, `history.csv` and experiment files).
pub fn of_run(dir: &Path) -> Result<Measures> {
    let path = dir.join("summary.json");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let j: Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    let hpath = dir.join("history.csv");
    let history = std::fs::read_to_string(&hpath)
        .ok()
        .and_then(|t| Table::parse(&t, &hpath.display().to_string()).ok());
    let stages = j["stages"].as_array().cloned().unwrap_or_default();
    let mut out = Measures::new();
    for (s, prefix) in stages.iter().zip(stage_prefixes(&stages)) {
        flatten(&prefix, s, &mut out);
        let number = s["number"].as_u64().unwrap_or(0);
        if let Some(t) = &history {
            end_state(t, number as f64, &prefix, &mut out);
        }
        experiment(dir, number, &prefix, &mut out)?;
    }
    for k in ["void_ratio", "porosity", "cn", "wall_seconds"] {
        if let Some(v) = j[k].as_f64() {
            out.push((k.to_string(), v));
        }
    }
    Ok(out)
}
