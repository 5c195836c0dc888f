//! Modulus reduction and damping: the reference curves of laboratory practice and the figure that
//! sets a dynamic-properties stage's results against them.
//!
//! - Darendeli (2001), the modified hyperbolic model fitted to resonant-column and torsional-shear
//!   tests on some 100 soils: G/Gmax = 1 / (1 + (γ/γr)^a), γr (%) = (0.0352 + 0.0010 PI
//!   OCR^0.3246) (σ'0 / pa)^0.3483, a = 0.9190; D (%) = b (G/Gmax)^0.1 D_Masing + Dmin,
//!   Dmin (%) = (0.8005 + 0.0129 PI OCR^−0.1069) (σ'0/pa)^−0.2889 (1 + 0.2919 ln f),
//!   b = 0.6329 − 0.0057 ln N, and D_Masing the Masing damping of the hyperbola corrected for a
//!   (Darendeli's c1, c2, c3). Evaluated here for a clean sand: PI = 0, OCR = 1, f = 1 Hz,
//!   N = 10 cycles, at the test's mean stress (pa = 101.325 kPa).
//! - Vucetic & Dobry (1991), the curves for PI = 0 (their Fig. 5), as the points read from the
//!   figure at γ = 1e-4 % … 1 % (half-decades).

use crate::StatsError;
use conbal_core::program::dynamic::DynamicResult;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// Atmospheric pressure (Pa), the unit of σ'0 in Darendeli's model.
const PA: f64 = 101_325.0;

/// Darendeli's reference strain γr (a strain, not %) at mean effective stress `p` (Pa), PI = 0.
pub fn darendeli_reference_strain(p: f64) -> f64 {
    0.01 * 0.0352 * (p / PA).powf(0.3483)
}

/// Darendeli's small-strain damping Dmin (a ratio) at `p` (Pa), PI = 0, 1 Hz.
pub fn darendeli_minimum_damping(p: f64) -> f64 {
    0.01 * 0.8005 * (p / PA).powf(-0.2889)
}

/// Darendeli's G/Gmax and D (ratio) at strain amplitude `g` (a strain) and mean stress `p` (Pa).
pub fn darendeli(g: f64, p: f64) -> (f64, f64) {
    let a = 0.9190;
    let gr = 100.0 * darendeli_reference_strain(p);
    let gp = 100.0 * g; // in %
    let ratio = 1.0 / (1.0 + (gp / gr).powf(a));
    // Masing damping (%) of the hyperbola with a = 1, then Darendeli's correction for a.
    let d1 = (100.0 / std::f64::consts::PI)
        * (4.0 * (gp - gr * ((gp + gr) / gr).ln()) / (gp * gp / (gp + gr)) - 2.0);
    let c1 = -1.1143 * a * a + 1.8618 * a + 0.2523;
    let c2 = 0.0805 * a * a - 0.0710 * a - 0.0095;
    let c3 = -0.0005 * a * a + 0.0002 * a + 0.0003;
    let masing = c1 * d1 + c2 * d1 * d1 + c3 * d1 * d1 * d1;
    let b = 0.6329 - 0.0057 * 10f64.ln();
    let d = b * ratio.powf(0.1) * masing + 100.0 * darendeli_minimum_damping(p);
    (ratio, 0.01 * d)
}

/// Vucetic & Dobry (1991), PI = 0: (strain, G/Gmax, D) read from their figure.
pub const VUCETIC_DOBRY_PI0: [(f64, f64, f64); 9] = [
    (1e-6, 1.0, 0.01),
    (3.16e-6, 1.0, 0.01),
    (1e-5, 0.96, 0.01),
    (3.16e-5, 0.88, 0.03),
    (1e-4, 0.70, 0.054),
    (3.16e-4, 0.47, 0.098),
    (1e-3, 0.26, 0.15),
    (3.16e-3, 0.11, 0.203),
    (1e-2, 0.03, 0.24),
];

/// The measured curves to draw: (amplitude, G/Gmax, D, D of friction, D of numerical damping).
pub struct Measured {
    /// Legend of the curves ("conbal" for one run, the law or the run's name to compare).
    pub label: String,
    /// One row per amplitude.
    pub rows: Vec<(f64, f64, f64, f64, f64)>,
}

impl Measured {
    /// The curves of a `dynamic_properties.csv` table.
    pub fn from_table(t: &crate::plot::Table, label: &str) -> Result<Measured, StatsError> {
        let cols = [
            "amplitude",
            "g_over_gmax",
            "damping_ratio",
            "damping_ratio_friction",
            "damping_ratio_numerical",
        ]
        .map(|c| t.col(c));
        let [a, g, d, f, n] = cols;
        let (a, g, d, f, n) = (a?, g?, d?, f?, n?);
        Ok(Measured {
            label: label.to_string(),
            rows: (0..t.rows())
                .map(|k| (a[k], g[k], d[k], f[k], n[k]))
                .collect(),
        })
    }
}

impl From<&DynamicResult> for Measured {
    fn from(d: &DynamicResult) -> Measured {
        Measured {
            label: "conbal".to_string(),
            rows: d
                .points
                .iter()
                .map(|p| {
                    (
                        p.amplitude,
                        p.g_over_gmax,
                        p.damping_ratio,
                        p.damping_ratio_friction,
                        p.damping_ratio_numerical,
                    )
                })
                .collect(),
        }
    }
}

fn paint<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    runs: &[Measured],
    p0: f64,
) -> Result<(), StatsError> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| StatsError::Draw(x.to_string());
    root.fill(&WHITE).map_err(e)?;
    let root = root
        .titled(
            &format!("Modulus reduction and damping at p = {:.0} kPa", 1e-3 * p0),
            ("sans-serif", 24),
        )
        .map_err(e)?;
    let panels = root.split_evenly((1, 2));
    let all = || runs.iter().flat_map(|m| m.rows.iter());
    let lo = all().map(|r| r.0).fold(1e-6, f64::min) * 100.0 * 0.7;
    let hi = all().map(|r| r.0).fold(1e-2, f64::max) * 100.0 * 1.4;
    // The reference curves inside the frame: their dashes and line caps reach a few pixels
    // past the last point.
    let (glo, ghi) = (lo * 1.03, hi / 1.03);
    let grid: Vec<f64> = (0..=60)
        .map(|k| (glo.ln() + (ghi / glo).ln() * k as f64 / 60.0).exp())
        .collect();
    let colours = [
        RGBColor(31, 90, 180),
        RGBColor(200, 60, 30),
        RGBColor(120, 60, 160),
        RGBColor(230, 150, 20),
    ];
    let grey = RGBColor(110, 110, 110);
    let green = RGBColor(40, 150, 60);
    let dmax = all().map(|r| r.2).fold(0.25f64, f64::max).min(1.0) * 100.0 * 1.1;
    for (k, panel) in panels.iter().enumerate() {
        let (ytop, ylabel) = if k == 0 {
            (1.1, "G / Gmax")
        } else {
            (dmax, "damping ratio D (%)")
        };
        let mut chart = ChartBuilder::on(panel)
            .margin(14)
            .x_label_area_size(50)
            .y_label_area_size(60)
            .build_cartesian_2d((lo..hi).log_scale(), 0.0..ytop)
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("shear strain amplitude γa (%)")
            .y_desc(ylabel)
            .x_label_formatter(&|x| {
                if *x >= 1.0 {
                    format!("{x:.0}")
                } else {
                    format!("{x:.0e}")
                }
            })
            .y_label_formatter(&|y| {
                if k == 0 {
                    format!("{y:.1}")
                } else {
                    format!("{y:.0}")
                }
            })
            .label_style(("sans-serif", 16))
            .axis_desc_style(("sans-serif", 18))
            .draw()
            .map_err(e)?;
        let col = |r: &(f64, f64, f64, f64, f64)| if k == 0 { r.1 } else { 100.0 * r.2 };
        let vd: Vec<(f64, f64)> = VUCETIC_DOBRY_PI0
            .iter()
            .map(|&(g, r, d)| (100.0 * g, if k == 0 { r } else { 100.0 * d }))
            .collect();
        chart
            .draw_series(LineSeries::new(vd, grey.stroke_width(2)))
            .map_err(e)?
            .label("Vucetic & Dobry 1991, PI = 0")
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], grey.stroke_width(2))
            });
        let dr: Vec<(f64, f64)> = grid
            .iter()
            .map(|&g| {
                let (r, d) = darendeli(0.01 * g, p0);
                (g, if k == 0 { r } else { 100.0 * d })
            })
            .collect();
        chart
            .draw_series(DashedLineSeries::new(dr, 6, 4, green.stroke_width(2)))
            .map_err(e)?
            .label("Darendeli 2001, PI = 0, at p")
            .legend(move |(x, y)| {
                // Dashed, as the curve it names.
                EmptyElement::at((x, y))
                    + PathElement::new(vec![(0, 0), (5, 0)], green.stroke_width(2))
                    + PathElement::new(vec![(8, 0), (13, 0)], green.stroke_width(2))
                    + PathElement::new(vec![(16, 0), (20, 0)], green.stroke_width(2))
            });
        for (j, m) in runs.iter().enumerate() {
            let c = colours[j % colours.len()];
            let pts: Vec<(f64, f64)> = m.rows.iter().map(|r| (100.0 * r.0, col(r))).collect();
            let label = if k == 0 {
                m.label.clone()
            } else {
                format!("{}, D", m.label)
            };
            chart
                .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))
                .map_err(e)?
                .label(label)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))
                .map_err(e)?;
            if k == 1 {
                let fr: Vec<(f64, f64)> =
                    m.rows.iter().map(|r| (100.0 * r.0, 100.0 * r.3)).collect();
                chart
                    .draw_series(DashedLineSeries::new(fr, 4, 3, c.stroke_width(2)))
                    .map_err(e)?
                    .label(format!("{}, contact friction's share (dashed)", m.label))
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 8, y)], c.stroke_width(2))
                    });
            }
        }
        chart
            .configure_series_labels()
            .position(if k == 0 {
                SeriesLabelPosition::LowerLeft
            } else {
                SeriesLabelPosition::UpperLeft
            })
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .draw()
            .map_err(e)?;
    }
    root.present().map_err(e)
}

/// Writes the figure of one or more runs' curves as `DIR/NAME.png` and `DIR/NAME.svg`.
pub fn write_figure(
    m: &[Measured],
    p0: f64,
    dir: &Path,
    name: &str,
) -> Result<Vec<PathBuf>, StatsError> {
    crate::plot::png_and_svg!(dir, name, (1400, 620), |root| paint(root, m, p0))
}

/// The damping ratios of one or more runs on logarithmic axes, where small-strain damping shows:
/// D, its contact-friction share and its numerical share per run, with the reference curves.
/// Written as `DIR/NAME.png` and `DIR/NAME.svg`.
pub fn write_damping_log(
    runs: &[Measured],
    p0: f64,
    dir: &Path,
    name: &str,
) -> Result<Vec<PathBuf>, StatsError> {
    crate::plot::png_and_svg!(dir, name, (1000, 700), |root| paint_log(root, runs, p0))
}

fn paint_log<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    runs: &[Measured],
    p0: f64,
) -> Result<(), StatsError> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| StatsError::Draw(x.to_string());
    root.fill(&WHITE).map_err(e)?;
    let (lo, hi) = (0.7e-4, 1.4);
    let (dlo, dhi) = (1e-4, 100.0);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("Damping ratio on log scales, p = {:.0} kPa", 1e-3 * p0),
            ("sans-serif", 22),
        )
        .margin(14)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d((lo..hi).log_scale(), (dlo..dhi).log_scale())
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("shear strain amplitude γa (%)")
        .y_desc("damping ratio D (%)")
        .x_label_formatter(&|x| format!("{x:.0e}"))
        .y_label_formatter(&|y| format!("{y:.0e}"))
        .label_style(("sans-serif", 16))
        .axis_desc_style(("sans-serif", 18))
        .draw()
        .map_err(e)?;
    let clamp = |d: f64| (100.0 * d).max(dlo);
    let grey = RGBColor(110, 110, 110);
    let green = RGBColor(40, 150, 60);
    let vd: Vec<(f64, f64)> = VUCETIC_DOBRY_PI0
        .iter()
        .map(|&(g, _, d)| (100.0 * g, 100.0 * d))
        .collect();
    chart
        .draw_series(LineSeries::new(vd, grey.stroke_width(2)))
        .map_err(e)?
        .label("Vucetic & Dobry 1991, PI = 0")
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], grey.stroke_width(2)));
    let (glo, ghi) = (lo * 1.03, hi / 1.03);
    let dr: Vec<(f64, f64)> = (0..=60)
        .map(|k| {
            let g = (glo.ln() + (ghi / glo).ln() * k as f64 / 60.0).exp();
            (g, 100.0 * darendeli(0.01 * g, p0).1)
        })
        .filter(|p| p.1 > dlo && p.1 < dhi)
        .collect();
    chart
        .draw_series(DashedLineSeries::new(dr, 6, 4, green.stroke_width(2)))
        .map_err(e)?
        .label("Darendeli 2001, PI = 0, at p")
        .legend(move |(x, y)| {
            // Dashed, as the curve it names.
            EmptyElement::at((x, y))
                + PathElement::new(vec![(0, 0), (5, 0)], green.stroke_width(2))
                + PathElement::new(vec![(8, 0), (13, 0)], green.stroke_width(2))
                + PathElement::new(vec![(16, 0), (20, 0)], green.stroke_width(2))
        });
    let colours = [RGBColor(31, 90, 180), RGBColor(200, 60, 30)];
    for (j, m) in runs.iter().enumerate() {
        let c = colours[j % colours.len()];
        let d: Vec<(f64, f64)> = m.rows.iter().map(|r| (100.0 * r.0, clamp(r.2))).collect();
        chart
            .draw_series(LineSeries::new(d.clone(), c.stroke_width(3)))
            .map_err(e)?
            .label(format!("{}: D", m.label))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3)));
        chart
            .draw_series(d.iter().map(|&p| Circle::new(p, 4, c.filled())))
            .map_err(e)?;
        let f: Vec<(f64, f64)> = m.rows.iter().map(|r| (100.0 * r.0, clamp(r.3))).collect();
        chart
            .draw_series(DashedLineSeries::new(f, 6, 3, c.stroke_width(2)))
            .map_err(e)?
            .label(format!("{}: contact friction's share", m.label))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 8, y)], c.stroke_width(2)));
        let n: Vec<(f64, f64)> = m.rows.iter().map(|r| (100.0 * r.0, clamp(r.4))).collect();
        chart
            .draw_series(DashedLineSeries::new(n, 2, 4, c.mix(0.6).stroke_width(2)))
            .map_err(e)?
            .label(format!("{}: numerical share", m.label))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 4, y)], c.mix(0.6).stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .draw()
        .map_err(e)?;
    root.present().map_err(e)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Darendeli's curves at 1 atm for PI = 0 against values computed by hand from the model's
    /// equations: γr = 0.0352 %, so G/Gmax = 1/(1 + 1) = 0.5 at γ = γr; Dmin = 0.8005 %.
    #[test]
    fn darendeli_at_one_atmosphere() {
        assert!((darendeli_reference_strain(PA) - 3.52e-4).abs() < 1e-12);
        let (r, _) = darendeli(3.52e-4, PA);
        assert!((r - 0.5).abs() < 1e-12);
        // At small strain, D tends to Dmin (the Masing term vanishes as γ → 0).
        let (r0, d0) = darendeli(1e-8, PA);
        assert!(r0 > 0.999 && (d0 - 0.008005).abs() < 2e-5, "{r0} {d0}");
        // At γr: D_Masing(a = 1) = (100/π)(4 (1 − ln 2)/(1/2) − 2) = 14.53 %; the corrected
        // value with a = 0.919 and b = 0.6198 gives D ≈ 0.6198 · 0.5^0.1 · 13.0 + 0.80.
        let (_, d) = darendeli(3.52e-4, PA);
        assert!(d > 0.07 && d < 0.09, "D at γr {d}");
    }
}
