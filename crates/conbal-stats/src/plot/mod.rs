//! Plots of a run (`history.csv`: τ–γ, εv–γ, the stress path, p and coordination against strain)
//! and of a single-contact laboratory run (`contact.csv`: the T–δ loop and the T–N path), as PNG
//! and SVG, with axis labels in kPa and %. The font (DejaVu Sans, assets/) is embedded, so nothing
//! but cargo is needed.

use crate::history::Column;
pub use crate::table::Table;
use crate::StatsError;

mod run;
use conbal_core::math::Dim;
use plotters::prelude::*;
pub use run::run_figures;
use std::path::{Path, PathBuf};

static FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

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

/// A figure with one curve per stage, leaving out curves of fewer than two points.
pub(crate) fn figure(name: &str, title: &str, x: &str, y: &str, series: Vec<Series>) -> Figure {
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
