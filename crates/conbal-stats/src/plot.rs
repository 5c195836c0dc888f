//! Plots of a run (`history.csv`: τ–γ, εv–γ, the stress path, p and coordination against strain)
//! and of a single-contact laboratory run (`contact.csv`: the T–δ loop and the T–N path), as PNG
//! and SVG, with axis labels in kPa and %. The font (DejaVu Sans, assets/) is embedded, so nothing
//! but cargo is needed.

use crate::history::{Column, STRAIN, STRESS};
use crate::StatsError;
use conbal_core::glam::DMat3;
use conbal_core::math::{ddot, deviator, gamma_invariant, set, Dim, VOIGT};
use plotters::prelude::*;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Draws a figure twice, as `DIR/NAME.png` and `DIR/NAME.svg` of `size` pixels, by evaluating
/// `paint` with `root` bound to each backend's drawing area; returns both paths (the enclosing
/// function returns `Result<Vec<PathBuf>, StatsError>`).
macro_rules! png_and_svg {
    ($dir:expr, $name:expr, $size:expr, |$root:ident| $paint:expr) => {{
        $crate::plot::register_font();
        let png = $dir.join(format!("{}.png", $name));
        let svg = $dir.join(format!("{}.svg", $name));
        let out = |p: &std::path::Path, x: $crate::StatsError| $crate::StatsError::Output {
            path: p.to_path_buf(),
            reason: x.to_string(),
        };
        {
            let $root = plotters::prelude::BitMapBackend::new(&png, $size).into_drawing_area();
            $paint
        }
        .map_err(|x| out(&png, x))?;
        {
            let $root = plotters::prelude::SVGBackend::new(&svg, $size).into_drawing_area();
            $paint
        }
        .map_err(|x| out(&svg, x))?;
        Ok(vec![png, svg])
    }};
}
pub(crate) use png_and_svg;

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
    /// Its colour (RGB), when not the palette's next one (the cycles of a cyclic stage, from
    /// the first to the last).
    pub colour: Option<[u8; 3]>,
    /// Drawn as separate points (measured states of several runs), not as a curve.
    pub marker: bool,
}

impl Series {
    /// A curve in the palette's next colour.
    pub fn new(label: impl Into<String>, points: Vec<(f64, f64)>) -> Series {
        Series {
            label: label.into(),
            points,
            colour: None,
            marker: false,
        }
    }
}

/// The colour of cycle `k` of `n`: from blue (the first) through purple to red (the last).
fn cycle_colour(k: usize, n: usize) -> [u8; 3] {
    let t = if n > 1 {
        k as f64 / (n - 1) as f64
    } else {
        0.0
    };
    let mix = |a: f64, b: f64| (a + t * (b - a)).round() as u8;
    [mix(31.0, 210.0), mix(90.0, 40.0), mix(200.0, 40.0)]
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
    /// Horizontal reference lines (y in plot units) with their legend, drawn dashed in grey:
    /// a stress-controlled cyclic stage's ±τa.
    pub levels: Vec<(f64, String)>,
    /// The x values are log10 of the quantity, whose ticks show the quantity itself.
    pub log_x: bool,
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

/// The palette's colour `k` (RGB), for figures that pair a curve with its markers.
pub fn palette(k: usize) -> [u8; 3] {
    let c = COLOURS[k % COLOURS.len()];
    [c.0, c.1, c.2]
}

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

/// Tick labels with as many decimals as the axis needs (a tenth of the range), never "-0".
pub(crate) fn tick(x: f64, range: (f64, f64)) -> String {
    let step = ((range.1 - range.0) / 10.0).abs().max(1e-300);
    let decimals = (-step.log10().floor()).clamp(0.0, 12.0) as usize;
    let t = format!("{x:.decimals$}");
    if t.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        t.trim_start_matches('-').to_string()
    } else {
        t
    }
}

/// The corner of the plot with the fewest points near it, for the legend.
fn legend_corner(f: &Figure, xs: (f64, f64), ys: (f64, f64)) -> SeriesLabelPosition {
    let count = |right: bool, top: bool| {
        f.series
            .iter()
            .flat_map(|s| s.points.iter())
            .filter(|p| {
                let u = (p.0 - xs.0) / (xs.1 - xs.0);
                let v = (p.1 - ys.0) / (ys.1 - ys.0);
                let inx = if right { u > 0.6 } else { u < 0.4 };
                let iny = if top { v > 0.65 } else { v < 0.35 };
                inx && iny
            })
            .count()
    };
    let corners = [
        (count(true, true), SeriesLabelPosition::UpperRight),
        (count(false, true), SeriesLabelPosition::UpperLeft),
        (count(true, false), SeriesLabelPosition::LowerRight),
        (count(false, false), SeriesLabelPosition::LowerLeft),
    ];
    corners
        .into_iter()
        .min_by_key(|c| c.0)
        .map(|c| c.1)
        .unwrap_or(SeriesLabelPosition::UpperRight)
}

/// A curve as polylines to draw: points closer than a pixel to the last one kept are left out
/// (they add nothing), and the line is cut where it turns back by more than 120°, since a wide
/// polyline's mitre at a reversal is drawn as a long spike out of the frame.
fn pieces(points: &[(f64, f64)], px: impl Fn(&(f64, f64)) -> (i32, i32)) -> Vec<Vec<(f64, f64)>> {
    let mut out: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut cur: Vec<(f64, f64)> = Vec::new();
    let mut cur_px: Vec<(i32, i32)> = Vec::new();
    for p in points.iter().filter(|p| p.0.is_finite() && p.1.is_finite()) {
        let q = px(p);
        if let Some(&l) = cur_px.last() {
            if (l.0 - q.0).abs() < 1 && (l.1 - q.1).abs() < 1 {
                continue;
            }
        }
        if cur_px.len() >= 2 {
            let (a, b) = (cur_px[cur_px.len() - 2], cur_px[cur_px.len() - 1]);
            let (u, v) = (
                ((b.0 - a.0) as f64, (b.1 - a.1) as f64),
                ((q.0 - b.0) as f64, (q.1 - b.1) as f64),
            );
            let dot = u.0 * v.0 + u.1 * v.1;
            let norm = (u.0.hypot(u.1)) * (v.0.hypot(v.1));
            if norm > 0.0 && dot < -0.5 * norm {
                let last = *cur.last().expect("two points");
                out.push(std::mem::take(&mut cur));
                cur_px.clear();
                cur.push(last);
                cur_px.push(b);
            }
        }
        cur.push(*p);
        cur_px.push(q);
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

fn paint<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    f: &Figure,
) -> Result<(), StatsError> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| StatsError::Draw(x.to_string());
    root.fill(&WHITE).map_err(e)?;
    let xs = range(f.series.iter().flat_map(|s| s.points.iter().map(|p| p.0)));
    let ys = range(
        f.series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.1))
            .chain(f.levels.iter().map(|l| l.0)),
    );
    let (xs, ys) = if f.equal { equalize(xs, ys) } else { (xs, ys) };
    // A log axis spans at least a decade, so that a test at constant p is a readable line.
    let xs = if f.log_x && xs.1 - xs.0 < 1.0 {
        let c = 0.5 * (xs.0 + xs.1);
        (c - 0.5, c + 0.5)
    } else {
        xs
    };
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
        .x_label_formatter(&|x| {
            if f.log_x {
                // Three significant figures of the quantity.
                let v = 10f64.powf(*x);
                let decimals = (2.0 - v.abs().log10().floor()).clamp(0.0, 12.0) as usize;
                format!("{v:.decimals$}")
            } else {
                tick(*x, xs)
            }
        })
        .y_label_formatter(&|y| tick(*y, ys))
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 17))
        .draw()
        .map_err(e)?;
    let grey = RGBColor(110, 110, 110);
    let mut labelled = std::collections::HashSet::new();
    for (y, label) in &f.levels {
        let drawn = chart
            .draw_series(DashedLineSeries::new(
                [(xs.0, *y), (xs.1, *y)],
                8,
                5,
                grey.stroke_width(1),
            ))
            .map_err(e)?;
        // One legend entry for a pair of levels of the same name (±τa).
        if !label.is_empty() && labelled.insert(label.clone()) {
            drawn.label(label.clone()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 8, y)], grey.stroke_width(1))
            });
        }
    }
    let mut palette = 0;
    for s in &f.series {
        let c = match s.colour {
            Some([r, g, b]) => RGBColor(r, g, b),
            None => {
                palette += 1;
                COLOURS[(palette - 1) % COLOURS.len()]
            }
        };
        if s.marker {
            let drawn = chart
                .draw_series(
                    s.points
                        .iter()
                        .filter(|p| p.0.is_finite() && p.1.is_finite())
                        .map(|p| Circle::new(*p, 5, c.filled())),
                )
                .map_err(e)?;
            if !s.label.is_empty() {
                drawn
                    .label(s.label.clone())
                    .legend(move |(x, y)| Circle::new((x + 10, y), 5, c.filled()));
            }
            continue;
        }
        let pieces = pieces(&s.points, |p| chart.as_coord_spec().translate(p));
        let style = c.stroke_width(2);
        let drawn = chart
            .draw_series(pieces.into_iter().map(|p| PathElement::new(p, style)))
            .map_err(e)?;
        if !s.label.is_empty() {
            drawn.label(s.label.clone()).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
            });
        }
    }
    if f.series.iter().any(|s| !s.label.is_empty()) || !f.levels.is_empty() {
        chart
            .configure_series_labels()
            .position(legend_corner(f, xs, ys))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .draw()
            .map_err(e)?;
    }
    root.present().map_err(e)
}

/// Writes `f` as `DIR/NAME.png` and `DIR/NAME.svg`; returns both paths.
pub fn write(f: &Figure, dir: &Path) -> Result<Vec<PathBuf>, StatsError> {
    png_and_svg!(dir, f.name, (900, 640), |root| paint(root, f))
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

/// The e–log p′ plane of the triaxial stages of one run or several (`(label, history, stages)`
/// each; an empty label for a single run): each stage's path, and its critical state (the mean
/// of its final part, [`crate::critical`]) as a point, for the stages that went far enough.
pub fn critical_state_figure(
    runs: &[(String, &Table, Vec<StageInfo>)],
) -> Result<Figure, StatsError> {
    let mut paths = Vec::new();
    let mut points = Vec::new();
    for (label, t, stages) in runs {
        let stage = t.history(Column::Stage)?;
        let (p, q, e) = (
            t.history(Column::P)?,
            t.history(Column::Q)?,
            t.history(Column::VoidRatio)?,
        );
        for st in stages.iter().filter(|s| s.kind == "triaxial") {
            let rows: Vec<usize> = (0..t.rows())
                .filter(|&r| stage[r] == st.number as f64)
                .collect();
            let Some(&last) = rows.last() else { continue };
            let extension = q[last] < 0.0;
            let name = if label.is_empty() {
                format!("{} {}", st.number, st.name)
            } else {
                format!("{label}: {} {}", st.number, st.name)
            };
            paths.push(Series::new(
                name.clone(),
                rows.iter()
                    .filter(|&&r| p[r] > 0.0)
                    .map(|&r| ((1e-3 * p[r]).log10(), e[r]))
                    .collect(),
            ));
            if let Some(cs) = crate::critical::triaxial(t, st.number, extension, false)?
                .and_then(|s| s.critical_state)
            {
                points.push(((1e-3 * cs.p).log10(), cs.void_ratio));
            }
        }
    }
    let mut f = figure(
        "critical_state",
        "Void ratio against mean stress (critical states: means of the final quarter)",
        "p′ (kPa, log scale)",
        "void ratio e",
        paths,
    );
    f.log_x = true;
    // Added after `figure`, which leaves out series of one point.
    if !points.is_empty() {
        f.series.push(Series {
            marker: true,
            ..Series::new("critical states", points)
        });
    }
    Ok(f)
}

/// Points (x·sx, y·sy).
fn xy(x: &[f64], y: &[f64], sx: f64, sy: f64) -> Vec<(f64, f64)> {
    x.iter().zip(y).map(|(a, b)| (a * sx, b * sy)).collect()
}

/// Figures of a run from its `history.csv` (stress in kPa, strain in %), one curve per stage,
/// named from `stages` (the names in `summary.json`). A leading `compaction` stage is left out and
/// strains are measured from its end: γ and εv are recomputed from the strain increment since
/// then. `dim` selects the 2D invariants (τ, γ) or the octahedral ones.
/// What the plots know of a stage, from `summary.json`.
#[derive(Clone, Debug, PartialEq)]
pub struct StageInfo {
    /// Its number as in `history.csv`'s `stage` column (0 the preparation).
    pub number: usize,
    /// Its name.
    pub name: String,
    /// Its `type` ("" when unknown).
    pub kind: String,
    /// A cyclic stage's unit direction (Voigt components).
    pub direction: Option<[f64; 6]>,
    /// What a cyclic stage's legs reverse at.
    pub reversal: Option<Reversal>,
}

/// A cyclic stage's amplitude.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Reversal {
    /// A strain along the direction.
    Strain(f64),
    /// A shear stress along it (Pa).
    Stress(f64),
    /// τa / σ22 at the stage start (the laboratory's cyclic stress ratio).
    StressRatio(f64),
    /// τa / p0.
    MeanStressRatio(f64),
}

impl StageInfo {
    /// A stage known by its number and name only.
    pub fn named(number: usize, name: &str) -> StageInfo {
        StageInfo {
            number,
            name: name.to_string(),
            kind: String::new(),
            direction: None,
            reversal: None,
        }
    }
}

/// A point of a stage's curve from its rows and one row.
type RowPoint<'a> = dyn Fn(&[usize], usize) -> (f64, f64) + 'a;
/// The same, for a stage whose information the point needs.
type StagePoint<'a> = dyn Fn(&StageInfo, &[usize], usize) -> (f64, f64) + 'a;

/// A figure with one curve per stage, leaving out curves of fewer than two points.
fn figure(name: &str, title: &str, x: &str, y: &str, series: Vec<Series>) -> Figure {
    Figure {
        equal: false,
        log_x: false,
        levels: Vec::new(),
        name: name.into(),
        title: title.into(),
        x: x.into(),
        y: y.into(),
        series: series
            .into_iter()
            .filter(|s| {
                s.points
                    .iter()
                    .any(|p| s.points.first().is_some_and(|f| f != p))
            })
            .collect(),
    }
}

/// The figures of a run from its history: every run's τ–γ, εv–γ, stress path, p and
/// coordination against strain (strains from the end of compaction), and for the stages that
/// have them the triaxial plots (q–εa, εv–εa, q–p) and the cyclic plots (τ–γ loops, the τ–p
/// path, ru against cycles). Each stage's curve starts at the row that closed the stage before,
/// so consecutive stages join; stages of fewer than two points are left out.
pub fn run_figures(t: &Table, dim: Dim, stages: &[StageInfo]) -> Result<Vec<Figure>, StatsError> {
    let stage = t.history(Column::Stage)?;
    let e: Vec<&[f64]> = STRAIN
        .iter()
        .map(|c| t.history(*c))
        .collect::<Result<_, _>>()?;
    let sig: Vec<&[f64]> = STRESS
        .iter()
        .map(|c| t.history(*c))
        .collect::<Result<_, _>>()?;
    let tensor = |cols: &[&[f64]], r: usize| {
        let mut m = DMat3::ZERO;
        for (c, &(a, b)) in VOIGT.iter().enumerate() {
            set(&mut m, a, b, cols[c][r]);
            set(&mut m, b, a, cols[c][r]);
        }
        m
    };
    let strain = |r: usize| tensor(&e, r);
    let stress = |r: usize| tensor(&sig, r);
    // The preparation of a generated packing (stage 0) is left out; strains from its end.
    let reference = (0..t.rows())
        .rfind(|&r| stage[r] == 0.0)
        .map(strain)
        .unwrap_or(DMat3::ZERO);
    let (tau, p, cn, cnm) = (
        t.history(Column::TauOct)?,
        t.history(Column::P)?,
        t.history(Column::Cn)?,
        t.history(Column::CnMech)?,
    );
    let n_stages = stage.iter().fold(0.0f64, |a, b| a.max(*b)) as usize;
    let info = |k: usize| {
        let mut i = stages
            .iter()
            .find(|s| s.number == k)
            .cloned()
            .unwrap_or_else(|| StageInfo::named(k, "stage"));
        // Legends name a stage by its number and name, as the files do.
        i.name = format!("{k} {}", i.name);
        i
    };
    // Rows of each stage after the preparation, each led by the row before it (the stage's
    // start).
    let mut per: Vec<(StageInfo, Vec<usize>)> = Vec::new();
    for k in 1..=n_stages {
        let rows: Vec<usize> = (0..t.rows()).filter(|&r| stage[r] as usize == k).collect();
        if let Some(&first) = rows.first() {
            let lead = (first > 0).then(|| first - 1);
            per.push((info(k), lead.into_iter().chain(rows).collect()));
        }
    }
    let gamma = |r: usize| gamma_invariant(&(strain(r) - reference), dim);
    let trace = |m: &DMat3| m.x_axis.x + m.y_axis.y + m.z_axis.z;
    let ev = |r: usize| trace(&(strain(r) - reference));
    let series_of = |sel: &dyn Fn(&StageInfo) -> bool, f: &RowPoint<'_>| {
        per.iter()
            .filter(|(i, _)| sel(i))
            .map(|(i, rows)| Series {
                colour: None,
                marker: false,
                label: i.name.clone(),
                points: rows.iter().map(|&r| f(rows, r)).collect(),
            })
            .collect::<Vec<_>>()
    };
    let all = |_: &StageInfo| true;
    // The plots against the accumulated γ show the stages that shear one way: a consolidation
    // stage hardly moves γ (a vertical line that would set the ranges), and a cyclic stage's
    // invariant γ and τ fold its loops (it has its own plots, signed along its direction).
    let monotonic = |i: &StageInfo| {
        !matches!(
            i.kind.as_str(),
            "isotropic" | "anisotropic" | "oedometer" | "compaction" | "cyclic"
        )
    };
    let (tn, gn) = match dim {
        Dim::Two => ("τ (kPa)", "γ (%)"),
        Dim::Three => ("τoct (kPa)", "γoct (%)"),
    };
    let mut cn_series = series_of(&monotonic, &|_, r| (100.0 * gamma(r), cn[r]));
    for s in cn_series.iter_mut() {
        s.label = format!("{} (cn)", s.label);
    }
    for (i, rows) in per.iter().filter(|(i, _)| monotonic(i)) {
        cn_series.push(Series {
            colour: None,
            marker: false,
            label: format!("{} (cn_mech)", i.name),
            points: rows.iter().map(|&r| (100.0 * gamma(r), cnm[r])).collect(),
        });
    }
    let (s11, s22, s12) = (sig[0], sig[1], sig[3]);
    let mut figs = vec![
        figure(
            "tau_gamma",
            "Shear stress against shear strain",
            gn,
            tn,
            series_of(&monotonic, &|_, r| (100.0 * gamma(r), 1e-3 * tau[r])),
        ),
        figure(
            "ev_gamma",
            "Volumetric strain (contraction positive)",
            gn,
            "εv (%)",
            series_of(&monotonic, &|_, r| (100.0 * gamma(r), 100.0 * ev(r))),
        ),
        figure(
            "stress_path",
            "Stress path in the deviatoric plane",
            "σ11 − σ22 (kPa)",
            "2σ12 (kPa)",
            series_of(&all, &|_, r| (1e-3 * (s11[r] - s22[r]), 2e-3 * s12[r])),
        ),
        figure(
            "p_gamma",
            "Mean stress",
            gn,
            "p (kPa)",
            series_of(&monotonic, &|_, r| (100.0 * gamma(r), 1e-3 * p[r])),
        ),
        figure(
            "cn_gamma",
            "Coordination number",
            gn,
            "contacts per particle",
            cn_series,
        ),
    ];
    // Triaxial stages: q = σ11 − (σ22 + σ33)/2 against the axial strain since the stage start.
    let triaxial = |i: &StageInfo| i.kind == "triaxial";
    if per.iter().any(|(i, _)| triaxial(i)) {
        let q = |r: usize| 1e-3 * (sig[0][r] - 0.5 * (sig[1][r] + sig[2][r]));
        let ea = |rows: &[usize], r: usize| 100.0 * (e[0][r] - e[0][rows[0]]);
        figs.push(figure(
            "triaxial_q_ea",
            "Triaxial: deviator stress against axial strain",
            "εa (%)",
            "q (kPa)",
            series_of(&triaxial, &|rows, r| (ea(rows, r), q(r))),
        ));
        figs.push(figure(
            "triaxial_ev_ea",
            "Triaxial: volumetric strain (contraction positive)",
            "εa (%)",
            "εv (%)",
            series_of(&triaxial, &|rows, r| {
                (ea(rows, r), 100.0 * trace(&(strain(r) - strain(rows[0]))))
            }),
        ));
        figs.push(figure(
            "triaxial_q_p",
            "Triaxial: stress path",
            "p (kPa)",
            "q (kPa)",
            series_of(&triaxial, &|_, r| (1e-3 * p[r], q(r))),
        ));
        let stress_ratio = |r: usize| {
            if p[r] > 0.0 {
                1e3 * q(r) / p[r]
            } else {
                f64::NAN
            }
        };
        figs.push(figure(
            "triaxial_eta_ea",
            "Triaxial: stress ratio against axial strain",
            "εa (%)",
            "q/p",
            series_of(&triaxial, &|rows, r| (ea(rows, r), stress_ratio(r))),
        ));
        figs.push(critical_state_figure(&[(
            String::new(),
            t,
            stages.to_vec(),
        )])?);
    }
    // Cyclic stages: τ along the stage's direction against the strain along it.
    let cyclic = |i: &StageInfo| i.kind == "cyclic" && i.direction.is_some();
    if per.iter().any(|(i, _)| cyclic(i)) {
        let dir = |i: &StageInfo| {
            let d = i.direction.unwrap_or([0.0; 6]);
            let mut m = DMat3::ZERO;
            for (c, &(a, b)) in VOIGT.iter().enumerate() {
                set(&mut m, a, b, d[c]);
                set(&mut m, b, a, d[c]);
            }
            m
        };
        let along = |i: &StageInfo, rows: &[usize], r: usize| {
            let d = dir(i);
            let de = deviator(&(strain(r) - strain(rows[0])), dim);
            let ts = deviator(&stress(r), dim);
            (
                ddot(&de, &d) / ddot(&d, &d),
                0.5 * ddot(&ts, &d) / ddot(&d, &d),
            )
        };
        let sel: Vec<&(StageInfo, Vec<usize>)> = per.iter().filter(|(i, _)| cyclic(i)).collect();
        // What a stage's legs reverse at: (stress-controlled, amplitude).
        let reversal = |i: &StageInfo, rows: &[usize]| match i.reversal {
            Some(Reversal::Strain(a)) => (false, a),
            Some(Reversal::Stress(t)) => (true, t),
            Some(Reversal::StressRatio(c)) => (true, c * sig[1][rows[0]]),
            Some(Reversal::MeanStressRatio(c)) => (true, c * p[rows[0]]),
            None => (false, 0.0),
        };
        // Cycles at each row: the engine's count (`cycles`), or for a history without it the
        // controlled quantity's travel over four amplitudes a cycle.
        let cycles_col = t.history(Column::Cycles).ok();
        let counts = |i: &StageInfo, rows: &[usize]| -> Vec<f64> {
            if let Some(c) = cycles_col {
                return rows
                    .iter()
                    .enumerate()
                    .map(|(k, &r)| if k == 0 { 0.0 } else { c[r] })
                    .collect();
            }
            let (stress_ctl, amp) = reversal(i, rows);
            let mut n = 0.0;
            let mut last = along(i, rows, rows[0]);
            rows.iter()
                .map(|&r| {
                    let now = along(i, rows, r);
                    let d = if stress_ctl {
                        (now.1 - last.1).abs()
                    } else {
                        (now.0 - last.0).abs()
                    };
                    if amp > 0.0 {
                        n += d / (4.0 * amp);
                    }
                    last = now;
                    n
                })
                .collect()
        };
        // One curve per cycle, from blue (the first) to red (the last), each joined to the
        // next; the first and the last named in the legend.
        let by_cycle = |f: &StagePoint<'_>| -> Vec<Series> {
            let mut out = Vec::new();
            for (i, rows) in &sel {
                let n = counts(i, rows);
                let total = n.last().map_or(1, |x| (x.ceil() as usize).max(1));
                let mut cur: Vec<(f64, f64)> = Vec::new();
                let mut k = 0usize;
                let mut parts: Vec<(usize, Vec<(f64, f64)>)> = Vec::new();
                for (j, &r) in rows.iter().enumerate() {
                    let pt = f(i, rows, r);
                    let cycle = ((n[j] - 1e-9).max(0.0).floor() as usize).min(total - 1);
                    if cycle != k && !cur.is_empty() {
                        let last = *cur.last().expect("a point");
                        parts.push((k, std::mem::replace(&mut cur, vec![last])));
                        k = cycle;
                    }
                    cur.push(pt);
                }
                parts.push((k, cur));
                let count = parts.len();
                for (m, (c, pts)) in parts.into_iter().enumerate() {
                    let label = if m == 0 {
                        format!("{}, cycle {}", i.name, c + 1)
                    } else if m + 1 == count {
                        format!("cycle {}", c + 1)
                    } else {
                        String::new()
                    };
                    out.push(Series {
                        colour: Some(cycle_colour(c, total)),
                        marker: false,
                        label,
                        points: pts,
                    });
                }
            }
            out
        };
        // ±τa of the stress-controlled stages.
        let levels: Vec<(f64, String)> = sel
            .iter()
            .filter_map(|(i, rows)| match reversal(i, rows) {
                (true, t) if t > 0.0 => Some(t),
                _ => None,
            })
            .flat_map(|t| {
                [
                    (1e-3 * t, "±τa".to_string()),
                    (-1e-3 * t, "±τa".to_string()),
                ]
            })
            .collect();
        let mut loops = figure(
            "cyclic_loops",
            "Cyclic stages: stress–strain loops along the stage's direction",
            "γ along the direction, from the stage start (%)",
            "τ along the direction (kPa)",
            by_cycle(&|i, rows, r| {
                let (x, t) = along(i, rows, r);
                (100.0 * x, 1e-3 * t)
            }),
        );
        loops.levels = levels.clone();
        figs.push(loops);
        let mut path = figure(
            "cyclic_path",
            "Cyclic stages: stress path (the undrained \"butterfly\")",
            "p (kPa)",
            "τ along the direction (kPa)",
            by_cycle(&|i, rows, r| (1e-3 * p[r], 1e-3 * along(i, rows, r).1)),
        );
        path.levels = levels;
        figs.push(path);
        figs.push(figure(
            "cyclic_ru",
            "Cyclic stages: pore pressure ratio against cycles",
            "cycles N",
            "ru = 1 − p / p0",
            sel.iter()
                .map(|(i, rows)| {
                    let p0 = p[rows[0]];
                    let n = counts(i, rows);
                    let points = rows
                        .iter()
                        .zip(&n)
                        .map(|(&r, &c)| (c, if p0 > 0.0 { 1.0 - p[r] / p0 } else { 0.0 }))
                        .collect();
                    Series::new(i.name.clone(), points)
                })
                .collect(),
        ));
    }
    // A figure none of whose stages has a curve is left out.
    figs.retain(|f| !f.series.is_empty());
    Ok(figs)
}

/// Figures of a laboratory run from its `contact.csv`: T–δ loop (µm, mN) and T–N path, and with
/// rolling or twisting rotations the moment–rotation loops (mrad, µN m).
pub fn contact_figures(t: &Table) -> Result<Vec<Figure>, StatsError> {
    use crate::history::contact as c;
    let (u1, f1, fnn) = (t.col(c::DISP_T1)?, t.col(c::FT1)?, t.col(c::FN)?);
    let (u2, f2) = (t.col(c::DISP_T2)?, t.col(c::FT2)?);
    let mut loop_series = vec![Series {
        colour: None,
        marker: false,
        label: "t1".into(),
        points: xy(u1, f1, 1e6, 1e3),
    }];
    if f2.iter().any(|v| *v != 0.0) || u2.iter().any(|v| *v != 0.0) {
        loop_series.push(Series {
            colour: None,
            marker: false,
            label: "t2".into(),
            points: xy(u2, f2, 1e6, 1e3),
        });
    }
    let two = loop_series.len() > 1;
    let mut figs = vec![
        Figure {
            levels: Vec::new(),
            name: "t_delta".into(),
            title: "Tangential load against displacement".into(),
            x: "δt (µm)".into(),
            y: "T (mN)".into(),
            series: loop_series,
            equal: false,
            log_x: false,
        },
        Figure {
            levels: Vec::new(),
            name: "t_n".into(),
            title: "Tangential against normal force".into(),
            x: "N (mN)".into(),
            // Signed T1 for paths along t1, the magnitude |T| when the path turns.
            y: if two { "|T| (mN)" } else { "T (mN)" }.into(),
            equal: false,
            log_x: false,
            series: vec![Series {
                colour: None,
                marker: false,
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
    ];
    // The rolling slot's loops, when the path rotates (older files have no such columns).
    if let (Ok(r1), Ok(m1), Ok(r2), Ok(m2), Ok(tw), Ok(mt)) = (
        t.col(c::ROLL1),
        t.col(c::MR1),
        t.col(c::ROLL2),
        t.col(c::MR2),
        t.col(c::TWIST),
        t.col(c::MT),
    ) {
        let mut series = Vec::new();
        for (label, x, y) in [
            ("about t1", r1, m1),
            ("about t2", r2, m2),
            ("twist", tw, mt),
        ] {
            if y.iter().any(|v| *v != 0.0) {
                series.push(Series::new(label, xy(x, y, 1e3, 1e6)));
            }
        }
        if !series.is_empty() {
            figs.push(figure(
                "m_theta",
                "Rolling and twisting moments against the relative rotation",
                "θ (mrad)",
                "M (µN m)",
                series,
            ));
        }
    }
    Ok(figs)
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
                colour: None,
                marker: false,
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
        levels: Vec::new(),
        name: "loci".into(),
        title: "Yield loci (Phillips probes)".into(),
        x: x.into(),
        y: y.into(),
        series,
        equal: true,
        log_x: false,
    })
}
