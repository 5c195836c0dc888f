//! What a calibration fits: a laboratory curve (`curve = "lab.csv"`) compared with one stage's
//! history, and scalar targets (`[target.values]`) compared with the measures of a run
//! ([`crate::study::measures`]); and the misfit of a run against them.
//!
//! The misfit is the root mean square of the terms: each curve column contributes its
//! weighted mean squared residual Σ wᵢ ((ȳ_run(xᵢ) − ȳᵢ) / s)² / Σ wᵢ, s the largest |yᵢ| of
//! the column, both curves averaged over a strain window centred at the laboratory's strain xᵢ
//! (the `smoothing` width, at least the points' spacing; the run's curve interpolated linearly
//! along its path and held at its last value beyond its end); each scalar target contributes
//! ((m − t) / s)², s its `scale` (default |t|). So a misfit of 0.05 is a departure of about 5 %
//! of each quantity.

use crate::InputError;
use anyhow::{Context, Result};
use conbal_stats::plot::Table;
use std::path::Path;

/// The strain a curve is given against.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Strain {
    /// `axial_strain`: a triaxial stage's ε11 since its start (history `stage_e11`).
    Axial,
    /// `shear_strain`: a shear or cyclic stage's strain along its direction (`stage_gamma`).
    Shear,
}

impl Strain {
    /// Its column name.
    pub fn name(self) -> &'static str {
        match self {
            Strain::Axial => "axial_strain",
            Strain::Shear => "shear_strain",
        }
    }
}

/// The curve quantities a laboratory curve may give.
pub const QUANTITIES: [&str; 3] = ["stress_ratio", "volumetric_strain", "pore_pressure_ratio"];

/// A laboratory curve.
#[derive(Clone, Debug)]
pub struct Curve {
    /// The file (messages).
    pub file: String,
    /// Its strain column.
    pub strain: Strain,
    /// The strain of each point (fraction).
    pub x: Vec<f64>,
    /// Each quantity given: name, values, and its weight in the misfit.
    pub columns: Vec<(String, Vec<f64>, f64)>,
    /// The weight of each point (1 without a `weight` column).
    pub weight: Vec<f64>,
    /// The width of the strain window over which both curves are averaged before they are
    /// compared (fraction; default 5 % of the curve's strain range).
    pub smoothing: f64,
}

impl Curve {
    /// The default smoothing width: this fraction of the curve's strain range.
    pub const SMOOTHING: f64 = 0.05;

    /// Reads the curve file `path` (`weights`: each quantity's weight, default 1; `smoothing`:
    /// the window width, default [`Curve::SMOOTHING`] of the strain range).
    pub fn read(path: &Path, weights: &[(String, f64)], smoothing: Option<f64>) -> Result<Curve> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| InputError(format!("{file}: cannot read the target curve ({e})")))?;
        let header: Vec<String> = text
            .lines()
            .find(|l| !l.trim().is_empty() && !l.starts_with('#'))
            .unwrap_or("")
            .split(',')
            .map(|s| s.trim().to_string())
            .collect();
        let allowed = ["axial_strain", "shear_strain", "weight"]
            .into_iter()
            .chain(QUANTITIES)
            .collect::<Vec<_>>();
        // An unnamed first column is a row index (pandas' `to_csv` writes one): not a quantity.
        if let Some(c) = header
            .iter()
            .enumerate()
            .find(|(k, c)| !(allowed.contains(&c.as_str()) || *k == 0 && c.is_empty()))
            .map(|(_, c)| c)
        {
            return Err(InputError(format!(
                "{file}: column {c:?} is not one a curve may have: {} (strains as fractions, \
                 compression positive)",
                allowed.join(", ")
            ))
            .into());
        }
        let t = Table::parse(&text, &file).map_err(|e| InputError(e.to_string()))?;
        let strain = match (
            header.iter().any(|c| c == "axial_strain"),
            header.iter().any(|c| c == "shear_strain"),
        ) {
            (true, false) => Strain::Axial,
            (false, true) => Strain::Shear,
            _ => {
                return Err(InputError(format!(
                    "{file}: one strain column is needed, axial_strain (triaxial) or \
                     shear_strain (shear, cyclic)"
                ))
                .into())
            }
        };
        let col = |c: &str| {
            t.col(c)
                .map(<[f64]>::to_vec)
                .map_err(|e| InputError(e.to_string()))
        };
        let x = col(strain.name())?;
        if x.len() < 2 {
            return Err(
                InputError(format!("{file}: a curve of at least 2 points is needed")).into(),
            );
        }
        for (w, _) in weights {
            if !QUANTITIES.contains(&w.as_str()) {
                return Err(InputError(format!(
                    "[target] weights: {w:?} is not a curve quantity ({})",
                    QUANTITIES.join(", ")
                ))
                .into());
            }
        }
        let mut columns = Vec::new();
        for q in QUANTITIES {
            if header.iter().any(|c| c == q) {
                let w = weights
                    .iter()
                    .find(|(n, _)| n == q)
                    .map(|(_, w)| *w)
                    .unwrap_or(1.0);
                columns.push((q.to_string(), col(q)?, w));
            }
        }
        if columns.is_empty() {
            return Err(InputError(format!(
                "{file}: no quantity to fit; give one or more of {}",
                QUANTITIES.join(", ")
            ))
            .into());
        }
        let weight = if header.iter().any(|c| c == "weight") {
            col("weight")?
        } else {
            vec![1.0; x.len()]
        };
        if let Some(w) = weight.iter().find(|w| !(w.is_finite() && **w >= 0.0)) {
            return Err(InputError(format!("{file}: weight {w}: weights are ≥ 0")).into());
        }
        if weight.iter().sum::<f64>() <= 0.0 {
            return Err(InputError(format!("{file}: every weight is 0")).into());
        }
        if let Some((q, _, _)) = columns.iter().find(|(_, v, _)| v.iter().all(|y| *y == 0.0)) {
            return Err(InputError(format!(
                "{file}: column {q} is 0 throughout: there is no scale to measure a misfit by"
            ))
            .into());
        }
        let (lo, hi) = range(&x);
        Ok(Curve {
            file,
            strain,
            smoothing: smoothing.unwrap_or(Curve::SMOOTHING * (hi - lo)),
            x,
            columns,
            weight,
        })
    }
}

/// A scalar target: a run measure's name, its value and its scale.
#[derive(Clone, Debug)]
pub struct Value {
    /// The measure (a `study.csv` column: `drained.critical_state.friction_angle`, …).
    pub measure: String,
    /// Its target value.
    pub value: f64,
    /// The departure that counts as 1 in the misfit.
    pub scale: f64,
}

/// Everything a calibration fits.
#[derive(Clone, Debug)]
pub struct Target {
    /// The laboratory curve, if any.
    pub curve: Option<Curve>,
    /// The stage the curve is compared with (name or number; default: the last stage that
    /// takes steps).
    pub stage: Option<String>,
    /// Scalar targets.
    pub values: Vec<Value>,
}

/// A run's curve: its strain and each quantity over the rows of one stage.
pub struct RunCurve {
    /// The stage's number.
    pub stage: u64,
    /// The strain of each row.
    pub x: Vec<f64>,
    /// Each quantity's values by name.
    pub columns: Vec<(String, Vec<f64>)>,
}

/// The stage of the run in `dir` that `which` names (its number, or name), else the last one
/// that takes steps (not an experiment on copies).
fn stage_number(dir: &Path, which: Option<&str>) -> Result<u64> {
    let path = dir.join("summary.json");
    let j: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read {}", path.display()))?,
    )?;
    let stages = j["stages"].as_array().cloned().unwrap_or_default();
    let names: Vec<String> = stages
        .iter()
        .map(|s| s["name"].as_str().unwrap_or("").to_string())
        .collect();
    let number = |s: &serde_json::Value| s["number"].as_u64().unwrap_or(0);
    match which {
        Some(w) => stages
            .iter()
            .find(|s| s["name"].as_str() == Some(w) || w.parse::<u64>().ok() == Some(number(s)))
            .map(number)
            .ok_or_else(|| {
                InputError(format!(
                    "[target] stage = {w:?}: the run has no such stage (its stages: {})",
                    names.join(", ")
                ))
                .into()
            }),
        None => stages
            .iter()
            .rev()
            .find(|s| {
                !matches!(
                    s["type"].as_str(),
                    Some("yield-locus" | "dynamic-properties" | "stiffness")
                )
            })
            .map(number)
            .ok_or_else(|| anyhow::anyhow!("{}: no stage that takes steps", path.display())),
    }
}

/// The curve of the run in `dir` along `strain`, over stage `which`.
pub fn run_curve(dir: &Path, strain: Strain, which: Option<&str>) -> Result<RunCurve> {
    let stage = stage_number(dir, which)?;
    let path = dir.join("history.csv");
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let t = Table::parse(&text, &path.display().to_string())?;
    let rows: Vec<usize> = t
        .col("stage")?
        .iter()
        .enumerate()
        .filter(|(_, &s)| s == stage as f64)
        .map(|(k, _)| k)
        .collect();
    let pick = |c: &str| -> Result<Vec<f64>> {
        Ok(rows
            .iter()
            .map(|&k| t.col(c).map(|v| v[k]))
            .collect::<Result<_, _>>()?)
    };
    let x = match strain {
        Strain::Axial => pick("stage_e11")?,
        Strain::Shear => pick("stage_gamma")?,
    };
    let (p, q, tau) = (pick("p")?, pick("q")?, pick("tau_oct")?);
    let ratio: Vec<f64> = match strain {
        Strain::Axial => q.iter().zip(&p).map(|(q, p)| q / p).collect(),
        Strain::Shear => tau.iter().zip(&p).map(|(t, p)| t / p).collect(),
    };
    Ok(RunCurve {
        stage,
        x,
        columns: vec![
            ("stress_ratio".into(), ratio),
            ("volumetric_strain".into(), pick("stage_ev")?),
            ("pore_pressure_ratio".into(), pick("ru")?),
        ],
    })
}

/// The first segment (k − 1, k) of the path `x` from `from` on that brackets `at`.
fn locate(x: &[f64], at: f64, from: usize) -> Option<usize> {
    (from.max(1)..x.len()).find(|&k| {
        let (a, b) = (x[k - 1], x[k]);
        (a <= at && at <= b) || (b <= at && at <= a)
    })
}

/// `y` of segment `k` of the path (x, y) at `at`.
fn on(x: &[f64], y: &[f64], k: usize, at: f64) -> f64 {
    let (a, b) = (x[k - 1], x[k]);
    let f = if b != a { (at - a) / (b - a) } else { 0.0 };
    y[k - 1] + f * (y[k] - y[k - 1])
}

/// `y` of the path (x, y) at `at`: linear on the first segment from `from` on that brackets it
/// (so a curve is followed in its order, `from` then set to it); beyond the path's end, the
/// value of its nearer end.
fn follow(x: &[f64], y: &[f64], at: f64, from: &mut usize) -> f64 {
    match locate(x, at, *from) {
        Some(k) => {
            *from = k;
            on(x, y, k, at)
        }
        None => match (x.first(), x.last()) {
            (Some(a), Some(b)) if (at - a).abs() < (at - b).abs() => y[0],
            _ => *y.last().unwrap_or(&f64::NAN),
        },
    }
}

/// The half-width of the strain window at the laboratory's point `k`: half the smoothing
/// width, at least half the spacing to the nearer neighbour, and no wider than the room to
/// either end of `range` (so the window stays symmetric and a straight curve is taken at its
/// centre exactly).
fn half_width(lab: &[f64], k: usize, smoothing: f64, range: (f64, f64)) -> f64 {
    let c = lab[k];
    let half = |j: Option<usize>| j.map(|j| 0.5 * (lab[j] - c).abs()).unwrap_or(f64::INFINITY);
    let spacing = half(k.checked_sub(1)).min(half(Some(k + 1).filter(|&j| j < lab.len())));
    let spacing = if spacing.is_finite() { spacing } else { 0.0 };
    (0.5 * smoothing)
        .max(spacing)
        .min((c - range.0).max(0.0))
        .min((range.1 - c).max(0.0))
}

/// The strain range of a path.
fn range(x: &[f64]) -> (f64, f64) {
    x.iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        })
}

/// The laboratory's `y` at its point `k`, averaged over its points within `w` of it along the
/// curve (the contiguous ones, so a cyclic curve's other legs stay out), as many on each side.
fn lab_mean(x: &[f64], y: &[f64], k: usize, w: f64) -> f64 {
    let w = w * (1.0 + 1e-9);
    let left = (0..k)
        .rev()
        .take_while(|&j| (x[j] - x[k]).abs() <= w)
        .count();
    let right = (k + 1..x.len())
        .take_while(|&j| (x[j] - x[k]).abs() <= w)
        .count();
    let m = left.min(right);
    let sum: f64 = y[k - m..=k + m].iter().sum();
    sum / (2 * m + 1) as f64
}

/// The run's `y` (path `x`, `y`) averaged over the strain window `c` ± `w`: the centre found
/// along the path from segment `from` on (so the curve is followed in its order), then the
/// exact mean of the piecewise-linear path over the contiguous segments around it that lie in
/// the window.
fn run_mean(x: &[f64], y: &[f64], c: f64, w: f64, from: &mut usize) -> f64 {
    let centre = follow(x, y, c, from);
    let Some(k0) = locate(x, c, *from).filter(|_| w > 0.0) else {
        return centre;
    };
    let (mut area, mut length) = (0.0, 0.0);
    // The part of segment k inside the window, as (length, integral); None when it is outside.
    let piece = |k: usize| -> Option<(f64, f64)> {
        let (a, b) = (x[k - 1], x[k]);
        let lo = a.min(b).max(c - w);
        let hi = a.max(b).min(c + w);
        if hi < lo || (hi == lo && a != b) {
            return None;
        }
        Some((
            hi - lo,
            0.5 * (hi - lo) * (on(x, y, k, lo) + on(x, y, k, hi)),
        ))
    };
    for k in (1..=k0).rev() {
        let Some((l, a)) = piece(k) else { break };
        length += l;
        area += a;
    }
    for k in k0 + 1..x.len() {
        let Some((l, a)) = piece(k) else { break };
        length += l;
        area += a;
    }
    if length > 0.0 {
        area / length
    } else {
        centre
    }
}

/// The misfit terms of a run against `target`: each curve quantity's and each value's name
/// with its squared departure; `measures` are the run's.
pub fn terms(
    target: &Target,
    curve: Option<&RunCurve>,
    measures: &[(String, f64)],
) -> Result<Vec<(String, f64)>> {
    let mut out = Vec::new();
    if let (Some(c), Some(run)) = (&target.curve, curve) {
        for (name, y, w) in &c.columns {
            if *w == 0.0 {
                continue;
            }
            let sim = &run
                .columns
                .iter()
                .find(|(n, _)| n == name)
                .expect("every quantity")
                .1;
            let scale = y.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            let mut from = 0;
            let (mut sum, mut wsum) = (0.0, 0.0);
            let (lab_range, run_range) = (range(&c.x), range(&run.x));
            let both = (lab_range.0.max(run_range.0), lab_range.1.min(run_range.1));
            for k in 0..c.x.len() {
                let h = half_width(&c.x, k, c.smoothing, both);
                let lab = lab_mean(&c.x, y, k, h);
                let r = (run_mean(&run.x, sim, c.x[k], h, &mut from) - lab) / scale;
                sum += c.weight[k] * r * r;
                wsum += c.weight[k];
            }
            out.push((format!("curve.{name}"), w * sum / wsum));
        }
    }
    for v in &target.values {
        let m = measures
            .iter()
            .find(|(n, _)| *n == v.measure)
            .map(|(_, m)| *m)
            .ok_or_else(|| {
                let names: Vec<&str> = measures.iter().map(|(n, _)| n.as_str()).collect();
                InputError(format!(
                    "[target.values] {:?} is not a measure of the runs; they measure: {}",
                    v.measure,
                    names.join(", ")
                ))
            })?;
        out.push((v.measure.clone(), ((m - v.value) / v.scale).powi(2)));
    }
    Ok(out)
}

/// The misfit of the terms: the root of their mean, weighted by each curve quantity's weight
/// (NaN when a term is not a number: a measure the run did not reach).
pub fn misfit(terms: &[(String, f64)], target: &Target) -> f64 {
    let weight = |n: &str| {
        target
            .curve
            .as_ref()
            .and_then(|c| c.columns.iter().find(|(q, _, _)| format!("curve.{q}") == n))
            .map(|(_, _, w)| *w)
            .unwrap_or(1.0)
    };
    let total: f64 = terms.iter().map(|(n, _)| weight(n)).sum();
    (terms.iter().map(|(_, t)| t).sum::<f64>() / total).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn target(columns: Vec<(String, Vec<f64>, f64)>) -> Target {
        Target {
            curve: Some(Curve {
                file: "lab.csv".into(),
                strain: Strain::Axial,
                x: vec![0.0, 0.01, 0.02, 0.03],
                columns,
                weight: vec![1.0; 4],
                smoothing: 0.005,
            }),
            stage: None,
            values: vec![Value {
                measure: "drained.critical_state.friction_angle".into(),
                value: 30.0,
                scale: 30.0,
            }],
        }
    }

    #[test]
    fn misfit_against_closed_forms() {
        // The run's curve: q/p = 50 εa (finer rows than the laboratory's), εv = 0.5 εa.
        let x: Vec<f64> = (0..=40).map(|k| k as f64 * 0.001).collect();
        let run = RunCurve {
            stage: 2,
            x: x.clone(),
            columns: vec![
                ("stress_ratio".into(), x.iter().map(|e| 50.0 * e).collect()),
                (
                    "volumetric_strain".into(),
                    x.iter().map(|e| 0.5 * e).collect(),
                ),
                ("pore_pressure_ratio".into(), vec![0.0; x.len()]),
            ],
        };
        // The same curve shifted by 0.15 in q/p (scale 1.5: 0.1 of it) and exact in εv; φcs
        // 33 against 30 (0.1 of it): terms 0.01, 0, 0.01, misfit √(0.02 / 3).
        let t = target(vec![
            ("stress_ratio".into(), vec![0.15, 0.65, 1.15, 1.65], 1.0),
            (
                "volumetric_strain".into(),
                vec![0.0, 0.005, 0.01, 0.015],
                1.0,
            ),
        ]);
        let m = vec![("drained.critical_state.friction_angle".to_string(), 33.0)];
        let terms = terms(&t, Some(&run), &m).unwrap();
        let got: Vec<f64> = terms.iter().map(|(_, v)| *v).collect();
        let scale = 1.65f64;
        let want = [(0.15 / scale).powi(2), 0.0, 0.01];
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-12, "{got:?}");
        }
        let expect = ((want[0] + want[2]) / 3.0).sqrt();
        assert!((misfit(&terms, &t) - expect).abs() < 1e-12);
        // Beyond the run's end (4 % here against 3 % run) the last value holds.
        let mut from = 0;
        assert_eq!(
            follow(&[0.0, 0.01, 0.03], &[0.0, 1.0, 2.0], 0.05, &mut from),
            2.0
        );
        let mut from = 0;
        assert!(
            (follow(&[0.0, 0.01, 0.03], &[0.0, 1.0, 2.0], 0.02, &mut from) - 1.5).abs() < 1e-12
        );
        // A dense laboratory curve (every 0.1 %) and a run whose q/p zig-zags by ±0.2 every
        // 0.05 % about the same straight line: averaged over 1 % windows the zig-zag cancels
        // exactly inside the curve; the two end points, where the symmetric window closes,
        // keep theirs ((0.2 / 1.5)² each): the term is 2/31 of the unsmoothed one.
        let xs: Vec<f64> = (0..=600).map(|k| k as f64 * 0.00005).collect();
        let zig = RunCurve {
            stage: 2,
            x: xs.clone(),
            columns: vec![
                (
                    "stress_ratio".into(),
                    xs.iter()
                        .enumerate()
                        .map(|(k, e)| 50.0 * e + if k % 2 == 0 { 0.2 } else { -0.2 })
                        .collect(),
                ),
                (
                    "volumetric_strain".into(),
                    xs.iter().map(|e| 0.5 * e).collect(),
                ),
                ("pore_pressure_ratio".into(), vec![0.0; xs.len()]),
            ],
        };
        let lab_x: Vec<f64> = (0..=30).map(|k| k as f64 * 0.001).collect();
        let mut dense = target(vec![
            (
                "stress_ratio".into(),
                lab_x.iter().map(|e| 50.0 * e).collect(),
                1.0,
            ),
            (
                "volumetric_strain".into(),
                lab_x.iter().map(|e| 0.5 * e).collect(),
                1.0,
            ),
        ]);
        dense.values.clear();
        if let Some(c) = dense.curve.as_mut() {
            c.x = lab_x.clone();
            c.weight = vec![1.0; lab_x.len()];
            c.smoothing = 0.01;
        }
        let z = super::terms(&dense, Some(&zig), &[]).unwrap();
        let raw = (0.2f64 / 1.5).powi(2);
        assert!(
            (z[0].1 - 2.0 / 31.0 * raw).abs() < 1e-12 && z[1].1 < 1e-20,
            "{z:?} against {raw}"
        );
        // An unknown measure is named with what there is.
        let mut t = t;
        t.values[0].measure = "drained.peak.angle".into();
        let e = super::terms(&t, Some(&run), &m).unwrap_err().to_string();
        assert!(
            e.contains("drained.peak.angle") && e.contains("friction_angle"),
            "{e}"
        );
    }
}
