//! The figure of a state's statistics, one panel per distribution (report Figs 12–15): the
//! contact-angle rose (2D; a density histogram in 3D) with the mean force by direction, the
//! mobilized-angle distribution, the normal-force distribution and the coordination numbers.

use crate::StatsError;
use crate::{Histogram, Stats};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

const BAR: RGBColor = RGBColor(31, 90, 180);
const FORCE: RGBColor = RGBColor(200, 60, 30);

fn err<E: std::fmt::Display>(x: E) -> StatsError {
    StatsError::Draw(x.to_string())
}

fn histogram_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    h: &Histogram,
    title: &str,
    x: &str,
    y: &str,
) -> Result<(), StatsError> {
    let lo = h.edges[0];
    let hi = *h.edges.last().unwrap_or(&1.0);
    let top = h.density.iter().fold(0.0f64, |a, b| a.max(*b)).max(1e-12) * 1.1;
    let mut c = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(38)
        .y_label_area_size(55)
        .build_cartesian_2d(lo..hi, 0.0..top)
        .map_err(err)?;
    c.configure_mesh()
        .x_desc(x)
        .y_desc(y)
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 16))
        .draw()
        .map_err(err)?;
    c.draw_series(h.density.iter().enumerate().map(|(k, d)| {
        Rectangle::new(
            [(h.edges[k], 0.0), (h.edges[k + 1], *d)],
            BAR.mix(0.6).filled(),
        )
    }))
    .map_err(err)?;
    Ok(())
}

/// The rose of a 2D contact-angle histogram: a wedge per bin (and its mirror at +180°) whose
/// radius is the density (1 = isotropic, the darker ring; rings every 0.5, labelled, give the
/// scale); the mean force by direction, over the mean force, in red, one closed curve.
fn rose_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    h: &Histogram,
) -> Result<(), StatsError> {
    let rmax = h
        .density
        .iter()
        .chain(&h.mean_force)
        .fold(1.0f64, |a, b| a.max(*b))
        * 1.1;
    // Equal scales on both axes, so that the circle is round: stretch the longer range by the
    // aspect of the plotting area (the panel less its caption and margins).
    let (w, hh) = area.dim_in_pixel();
    let aspect = (w as f64 - 16.0).max(1.0) / (hh as f64 - 46.0).max(1.0);
    let (rx, ry) = if aspect > 1.0 {
        (rmax * aspect, rmax)
    } else {
        (rmax, rmax / aspect)
    };
    let mut c = ChartBuilder::on(area)
        .caption(
            "Contact normals (density; red: mean fn / ⟨fn⟩)",
            ("sans-serif", 18),
        )
        .margin(8)
        .build_cartesian_2d(-rx..rx, -ry..ry)
        .map_err(err)?;
    let ring = |r: f64| -> Vec<(f64, f64)> {
        (0..=72)
            .map(|k| {
                let t = k as f64 * std::f64::consts::PI / 36.0;
                (r * t.cos(), r * t.sin())
            })
            .collect()
    };
    // The scale: rings every 0.5 up to the largest radius, the isotropic density 1 darker, each
    // labelled where it crosses the upper left diagonal.
    let step = if rmax > 4.0 { 1.0 } else { 0.5 };
    let mut r = step;
    while r < rmax {
        let shade = if (r - 1.0).abs() < 1e-9 { 0.55 } else { 0.18 };
        c.draw_series(std::iter::once(PathElement::new(ring(r), BLACK.mix(shade))))
            .map_err(err)?;
        let t = 0.75 * std::f64::consts::PI;
        c.draw_series(std::iter::once(Text::new(
            format!("{r}"),
            (r * t.cos(), r * t.sin()),
            ("sans-serif", 12).into_font().color(&BLACK.mix(0.7)),
        )))
        .map_err(err)?;
        r += step;
    }
    for mirror in [0.0, 180.0] {
        c.draw_series(h.density.iter().enumerate().map(|(k, d)| {
            let (a, b) = (
                (h.edges[k] + mirror).to_radians(),
                (h.edges[k + 1] + mirror).to_radians(),
            );
            let mut pts = vec![(0.0, 0.0)];
            for s in 0..=6 {
                let t = a + (b - a) * s as f64 / 6.0;
                pts.push((d * t.cos(), d * t.sin()));
            }
            Polygon::new(pts, BAR.mix(0.6).filled())
        }))
        .map_err(err)?;
    }
    // The mean force by direction, once round the whole circle (the half-turn and its mirror)
    // and closed, so that it is one curve about the rose.
    let mut force: Vec<(f64, f64)> = [0.0, 180.0]
        .iter()
        .flat_map(|mirror| {
            h.mean_force.iter().enumerate().map(move |(k, f)| {
                let t = (0.5 * (h.edges[k] + h.edges[k + 1]) + mirror).to_radians();
                (f * t.cos(), f * t.sin())
            })
        })
        .collect();
    if let Some(&first) = force.first() {
        force.push(first);
    }
    c.draw_series(std::iter::once(PathElement::new(
        force,
        FORCE.stroke_width(2),
    )))
    .map_err(err)?;
    Ok(())
}

fn coordination_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    s: &Stats,
) -> Result<(), StatsError> {
    let n = s.coordination.len().max(1);
    let total = s.particles.max(1) as f64;
    let top = s
        .coordination
        .iter()
        .fold(0.0f64, |a, b| a.max(*b as f64 / total))
        .max(1e-12)
        * 1.1;
    let mut c = ChartBuilder::on(area)
        .caption(
            format!("Coordination: cn {:.2}, mechanical {:.2}", s.cn, s.cn_mech),
            ("sans-serif", 18),
        )
        .margin(8)
        .x_label_area_size(38)
        .y_label_area_size(55)
        .build_cartesian_2d(-0.5..(n as f64 - 0.5), 0.0..top)
        .map_err(err)?;
    // Whole numbers of contacts: one tick each, no decimals.
    c.configure_mesh()
        .x_desc("contacts per particle")
        .y_desc("share of particles")
        .x_labels(n)
        .x_label_formatter(&|x| format!("{}", x.round() as i64))
        .y_label_formatter(&|y| crate::plot::tick(*y, (0.0, top)))
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 16))
        .draw()
        .map_err(err)?;
    c.draw_series(s.coordination.iter().enumerate().map(|(z, k)| {
        Rectangle::new(
            [(z as f64 - 0.4, 0.0), (z as f64 + 0.4, *k as f64 / total)],
            BAR.mix(0.6).filled(),
        )
    }))
    .map_err(err)?;
    Ok(())
}

fn paint<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, s: &Stats) -> Result<(), StatsError> {
    root.fill(&WHITE).map_err(err)?;
    let panels = root.split_evenly((2, 2));
    if s.dimension == 2 {
        rose_panel(&panels[0], &s.contact_angle)?;
    } else {
        histogram_panel(
            &panels[0],
            &s.contact_angle,
            "Contact normals (solid-angle density)",
            "angle from x1 (°)",
            "density (1 = isotropic)",
        )?;
    }
    histogram_panel(
        &panels[1],
        &s.mobilized,
        &format!(
            "Mobilized friction (sliding {:.1} %)",
            100.0 * s.sliding_fraction
        ),
        "atan(|ft|/fn) / atan(μ)",
        "probability density",
    )?;
    histogram_panel(
        &panels[2],
        &s.normal_force,
        "Normal contact forces",
        "fn / ⟨fn⟩",
        "probability density",
    )?;
    coordination_panel(&panels[3], s)?;
    root.present().map_err(err)
}

/// Writes the figure of `s` as `DIR/stats.png` and `DIR/stats.svg`.
pub fn write(s: &Stats, dir: &Path) -> Result<Vec<PathBuf>, StatsError> {
    crate::plot::png_and_svg!(dir, "stats", (1100, 900), |root| paint(root, s))
}
