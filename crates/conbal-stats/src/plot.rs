//! Plots of a run (`history.csv`: τ–γ, εv–γ, the stress path, p and coordination against strain)
//! and of a single-contact laboratory run (`contact.csv`: the T–δ loop and the T–N path), as PNG
//! and SVG, with axis labels in kPa and %. The font (DejaVu Sans, assets/) is embedded, so nothing
//! but cargo is needed.

use crate::history::{Column, STRAIN};
use crate::StatsError;
use conbal_core::glam::DMat3;
use conbal_core::math::{gamma_invariant, set, Dim, VOIGT};
use plotters::prelude::*;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

pub(crate) fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // The font is part of the binary; registering it cannot fail for a valid TTF.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// One curve.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend (empty: none).
    pub label: String,
    /// Points (x, y) in plot units.
    pub points: Vec<(f64, f64)>,
}

/// A figure: title, axis labels and curves.
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    /// File stem (`tau_gamma` → `tau_gamma.png`, `tau_gamma.svg`).
    pub name: String,
    /// Title.
    pub title: String,
    /// x-axis label with unit.
    pub x: String,
    /// y-axis label with unit.
    pub y: String,
    /// Curves.
    pub series: Vec<Series>,
    /// Same scale on both axes (stress paths and loci, where a circle must look round).
    pub equal: bool,
}

const COLOURS: [RGBColor; 8] = [
    RGBColor(31, 90, 180),
    RGBColor(200, 60, 30),
    RGBColor(40, 150, 60),
    RGBColor(120, 60, 160),
    RGBColor(230, 150, 20),
    RGBColor(20, 160, 170),
    RGBColor(120, 80, 40),
    RGBColor(200, 60, 150),
];

/// Plot area of the figures (pixels), for equal axis scales.
const AREA: (f64, f64) = (800.0, 530.0);

/// Widens the smaller of two ranges so that both have the same units per pixel.
fn equalize(xs: (f64, f64), ys: (f64, f64)) -> ((f64, f64), (f64, f64)) {
    let (ux, uy) = ((xs.1 - xs.0) / AREA.0, (ys.1 - ys.0) / AREA.1);
    let widen = |r: (f64, f64), u: f64, px: f64| {
        let c = 0.5 * (r.0 + r.1);
        (c - 0.5 * u * px, c + 0.5 * u * px)
    };
    if ux > uy {
        (xs, widen(ys, ux, AREA.1))
    } else {
        (widen(xs, uy, AREA.0), ys)
    }
}

fn range(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = v
        .filter(|x| x.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = if hi > lo {
        0.05 * (hi - lo)
    } else {
        0.5 * lo.abs().max(1e-12)
    };
    (lo - pad, hi + pad)
}

fn paint<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    f: &Figure,
) -> Result<(), StatsError> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| StatsError::Draw(x.to_string());
    root.fill(&WHITE).map_err(e)?;
    let xs = range(f.series.iter().flat_map(|s| s.points.iter().map(|p| p.0)));
    let ys = range(f.series.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
    let (xs, ys) = if f.equal { equalize(xs, ys) } else { (xs, ys) };
    let mut chart = ChartBuilder::on(&root)
        .caption(&f.title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(xs.0..xs.1, ys.0..ys.1)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(&f.x)
        .y_desc(&f.y)
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 17))
        .draw()
        .map_err(e)?;
    for (k, s) in f.series.iter().enumerate() {
        let c = COLOURS[k % COLOURS.len()];
        let drawn = chart
            .draw_series(LineSeries::new(s.points.iter().copied(), c.stroke_width(2)))
            .map_err(e)?;
        if !s.label.is_empty() {
            drawn.label(s.label.clone()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
            });
        }
    }
    if f.series.iter().any(|s| !s.label.is_empty()) {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .draw()
            .map_err(e)?;
    }
    root.present().map_err(e)
}

/// Writes `f` as `DIR/NAME.png` and `DIR/NAME.svg`; returns both paths.
pub fn write(f: &Figure, dir: &Path) -> Result<Vec<PathBuf>, StatsError> {
    register_font();
    let png = dir.join(format!("{}.png", f.name));
    let svg = dir.join(format!("{}.svg", f.name));
    let size = (900, 640);
    paint(BitMapBackend::new(&png, size).into_drawing_area(), f).map_err(|x| {
        StatsError::Output {
            path: png.to_path_buf(),
            reason: x.to_string(),
        }
    })?;
    paint(SVGBackend::new(&svg, size).into_drawing_area(), f).map_err(|x| StatsError::Output {
        path: svg.to_path_buf(),
        reason: x.to_string(),
    })?;
    Ok(vec![png, svg])
}

/// A CSV file as columns by header name.
pub struct Table {
    cols: HashMap<String, Vec<f64>>,
    rows: usize,
}

impl Table {
    /// Parses a CSV with a header line; every other cell must be a number.
    pub fn parse(text: &str, file: &str) -> Result<Table, StatsError> {
        let mut lines = text
            .lines()
            .filter(|l| !l.trim().is_empty() && !l.starts_with('#'));
        let header: Vec<String> = lines
            .next()
            .ok_or_else(|| StatsError::Table(format!("{file}: empty file")))?
            .split(',')
            .map(|s| s.trim().to_string())
            .collect();
        let mut cols: Vec<Vec<f64>> = vec![Vec::new(); header.len()];
        let mut rows = 0;
        for (n, l) in lines.enumerate() {
            let cells: Vec<&str> = l.split(',').collect();
            if cells.len() != header.len() {
                return Err(StatsError::Table(format!(
                    "{file}: line {}: {} cells, the header has {}",
                    n + 2,
                    cells.len(),
                    header.len()
                )));
            }
            for (k, c) in cells.iter().enumerate() {
                cols[k].push(c.trim().parse::<f64>().map_err(|_| {
                    StatsError::Table(format!(
                        "{file}: line {}: `{}` = {c:?} is not a number",
                        n + 2,
                        header[k]
                    ))
                })?);
            }
            rows += 1;
        }
        Ok(Table {
            cols: header.into_iter().zip(cols).collect(),
            rows,
        })
    }

    /// A column of `history.csv`, or an error naming it.
    pub fn history(&self, c: Column) -> Result<&[f64], StatsError> {
        self.col(c.name())
    }

    /// A column, or an error naming it.
    pub fn col(&self, name: &str) -> Result<&[f64], StatsError> {
        self.cols
            .get(name)
            .map(|v| v.as_slice())
            .ok_or_else(|| StatsError::Table(format!("column `{name}` missing")))
    }

    /// Rows.
    pub fn rows(&self) -> usize {
        self.rows
    }
}

/// Points (x·sx, y·sy).
fn xy(x: &[f64], y: &[f64], sx: f64, sy: f64) -> Vec<(f64, f64)> {
    x.iter().zip(y).map(|(a, b)| (a * sx, b * sy)).collect()
}

/// Figures of a run from its `history.csv` (stress in kPa, strain in %), one curve per stage,
/// named from `stages` (the names in `summary.json`). A leading `compaction` stage is left out and
/// strains are measured from its end: γ and εv are recomputed from the strain increment since
/// then. `dim` selects the 2D invariants (τ, γ) or the octahedral ones.
pub fn run_figures(t: &Table, dim: Dim, stages: &[String]) -> Result<Vec<Figure>, StatsError> {
    let stage = t.history(Column::Stage)?;
    let e: Vec<&[f64]> = STRAIN
        .iter()
        .map(|c| t.history(*c))
        .collect::<Result<_, _>>()?;
    let strain = |r: usize| {
        let mut m = DMat3::ZERO;
        for (c, &(a, b)) in VOIGT.iter().enumerate() {
            set(&mut m, a, b, e[c][r]);
            set(&mut m, b, a, e[c][r]);
        }
        m
    };
    let skip = usize::from(stages.first().map(|s| s == "compaction").unwrap_or(false));
    let reference = (0..t.rows())
        .rfind(|&r| (stage[r] as usize) <= skip)
        .map(strain)
        .unwrap_or(DMat3::ZERO);
    let (tau, p, cn, cnm) = (
        t.history(Column::TauOct)?,
        t.history(Column::P)?,
        t.history(Column::Cn)?,
        t.history(Column::CnMech)?,
    );
    let (s11, s22, s12) = (
        t.history(Column::S11)?,
        t.history(Column::S22)?,
        t.history(Column::S12)?,
    );
    let n_stages = stage.iter().fold(0.0f64, |a, b| a.max(*b)) as usize;
    let name = |k: usize| {
        stages
            .get(k - 1)
            .cloned()
            .unwrap_or_else(|| format!("stage {k}"))
    };
    let mut per: Vec<(String, Vec<usize>)> = Vec::new();
    for k in (skip + 1)..=n_stages {
        let rows: Vec<usize> = (0..t.rows()).filter(|&r| stage[r] as usize == k).collect();
        if !rows.is_empty() {
            per.push((name(k), rows));
        }
    }
    let gamma = |r: usize| gamma_invariant(&(strain(r) - reference), dim);
    let ev = |r: usize| {
        let d = strain(r) - reference;
        d.x_axis.x + d.y_axis.y + d.z_axis.z
    };
    let series = |f: &dyn Fn(usize) -> (f64, f64)| -> Vec<Series> {
        per.iter()
            .map(|(label, rows)| Series {
                label: label.clone(),
                points: rows.iter().map(|&r| f(r)).collect(),
            })
            .collect()
    };
    let (tn, gn) = match dim {
        Dim::Two => ("τ (kPa)", "γ (%)"),
        Dim::Three => ("τoct (kPa)", "γoct (%)"),
    };
    let fig = |name: &str, title: &str, x: &str, y: &str, series: Vec<Series>| Figure {
        equal: false,
        name: name.into(),
        title: title.into(),
        x: x.into(),
        y: y.into(),
        series,
    };
    let mut cn_series = series(&|r| (100.0 * gamma(r), cn[r]));
    for s in cn_series.iter_mut() {
        s.label = format!("{} (cn)", s.label);
    }
    for (label, rows) in &per {
        cn_series.push(Series {
            label: format!("{label} (cn_mech)"),
            points: rows.iter().map(|&r| (100.0 * gamma(r), cnm[r])).collect(),
        });
    }
    Ok(vec![
        fig(
            "tau_gamma",
            "Shear stress against shear strain",
            gn,
            tn,
            series(&|r| (100.0 * gamma(r), 1e-3 * tau[r])),
        ),
        fig(
            "ev_gamma",
            "Volumetric strain (contraction positive)",
            gn,
            "εv (%)",
            series(&|r| (100.0 * gamma(r), 100.0 * ev(r))),
        ),
        fig(
            "stress_path",
            "Stress path in the deviatoric plane",
            "σ11 − σ22 (kPa)",
            "2σ12 (kPa)",
            series(&|r| (1e-3 * (s11[r] - s22[r]), 2e-3 * s12[r])),
        ),
        fig(
            "p_gamma",
            "Mean stress",
            gn,
            "p (kPa)",
            series(&|r| (100.0 * gamma(r), 1e-3 * p[r])),
        ),
        fig(
            "cn_gamma",
            "Coordination number",
            gn,
            "contacts per particle",
            cn_series,
        ),
        // Signed components, where cyclic loops show: simple shear σ12 against γ12 = 2Δε12.
        fig(
            "loops_simple_shear",
            "Simple-shear component (cyclic loops)",
            "γ12 = 2Δε12 (%)",
            "σ12 (kPa)",
            series(&|r| {
                let d = strain(r) - reference;
                (200.0 * d.y_axis.x, 1e-3 * s12[r])
            }),
        ),
        // ... and pure shear (σ11 − σ22)/2 against Δε11 − Δε22.
        fig(
            "loops_pure_shear",
            "Pure-shear component (cyclic loops)",
            "Δε11 − Δε22 (%)",
            "(σ11 − σ22)/2 (kPa)",
            series(&|r| {
                let d = strain(r) - reference;
                (
                    100.0 * (d.x_axis.x - d.y_axis.y),
                    0.5e-3 * (s11[r] - s22[r]),
                )
            }),
        ),
    ])
}

/// Figures of a laboratory run from its `contact.csv`: T–δ loop (µm, mN) and T–N path.
pub fn contact_figures(t: &Table) -> Result<Vec<Figure>, StatsError> {
    use crate::history::contact as c;
    let (u1, f1, fnn) = (t.col(c::DISP_T1)?, t.col(c::FT1)?, t.col(c::FN)?);
    let (u2, f2) = (t.col(c::DISP_T2)?, t.col(c::FT2)?);
    let mut loop_series = vec![Series {
        label: "t1".into(),
        points: xy(u1, f1, 1e6, 1e3),
    }];
    if f2.iter().any(|v| *v != 0.0) || u2.iter().any(|v| *v != 0.0) {
        loop_series.push(Series {
            label: "t2".into(),
            points: xy(u2, f2, 1e6, 1e3),
        });
    }
    let two = loop_series.len() > 1;
    Ok(vec![
        Figure {
            name: "t_delta".into(),
            title: "Tangential load against displacement".into(),
            x: "δt (µm)".into(),
            y: "T (mN)".into(),
            series: loop_series,
            equal: false,
        },
        Figure {
            name: "t_n".into(),
            title: "Tangential against normal force".into(),
            x: "N (mN)".into(),
            // Signed T1 for paths along t1, the magnitude |T| when the path turns.
            y: if two { "|T| (mN)" } else { "T (mN)" }.into(),
            equal: false,
            series: vec![Series {
                label: String::new(),
                points: fnn
                    .iter()
                    .zip(f1.iter().zip(f2))
                    .map(|(n, (a, b))| {
                        let t = if two { (a * a + b * b).sqrt() } else { *a };
                        (n * 1e3, t * 1e3)
                    })
                    .collect(),
            }],
        },
    ])
}

/// The yield loci of a run from its `loci.csv`: each locus as the closed polygon of its yield
/// points in the plot coordinates of the probing plane (kPa), like the report's Figs 9–11.
pub fn loci_figure(t: &Table, dim: Dim) -> Result<Figure, StatsError> {
    use crate::history::loci as c;
    let id = t.col(c::LOCUS)?;
    let level = t.col(c::LEVEL)?;
    let (d1, d2) = (t.col(c::DIRECTION_1)?, t.col(c::DIRECTION_2)?);
    let (y1, y2) = (t.col(c::STRESS_1)?, t.col(c::STRESS_2)?);
    let mut series: Vec<Series> = Vec::new();
    let mut current = f64::NAN;
    for k in 0..t.rows() {
        if id[k] != current {
            current = id[k];
            let what = if level[k] > 0.0 {
                let dir = if d1[k].abs() >= d2[k].abs() {
                    if d1[k] > 0.0 {
                        "compression"
                    } else {
                        "extension"
                    }
                } else if d2[k] > 0.0 {
                    "shear"
                } else {
                    "reverse shear"
                };
                format!("locus {}: {dir} {:.2} %", id[k], level[k] * 100.0)
            } else {
                format!("locus {}: initial", id[k])
            };
            series.push(Series {
                label: what,
                points: Vec::new(),
            });
        }
        if let Some(s) = series.last_mut() {
            s.points.push((y1[k] * 1e-3, y2[k] * 1e-3));
        }
    }
    for s in &mut series {
        if let Some(&p) = s.points.first() {
            s.points.push(p);
        }
    }
    let (x, y) = match dim {
        Dim::Two => ("σ11 − σ22 (kPa)", "2σ12 (kPa)"),
        Dim::Three => ("first plane axis, 2τ (kPa)", "second plane axis, 2τ (kPa)"),
    };
    Ok(Figure {
        name: "loci".into(),
        title: "Yield loci (Phillips probes)".into(),
        x: x.into(),
        y: y.into(),
        series,
        equal: true,
    })
}
