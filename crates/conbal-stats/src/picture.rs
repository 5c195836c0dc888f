//! Force-chain pictures (report Figs 4, 5, 16, 17): each sphere a circle, each contact a bar along
//! its branch vector whose width is one of four classes of the largest normal force (0–¼, ¼–½,
//! ½–¾, ¾–1), bars across the periodic boundary drawn at both ends, the cell outline shown, a
//! legend of the bar widths under it and, when asked, a caption of the state above.
//! 3D states are drawn as the slice of spheres cut by a plane parallel to h1, h2 (by default the
//! mid-plane, x3 = ½ in fractional coordinates), each as its section circle, with the contacts
//! between them. A [`View`] may also show a window of the cell only, so that a picture of 10⁶
//! spheres stays readable.

use crate::StatsError;
use conbal_core::glam::{DVec2, DVec3};
use conbal_core::math::Dim;
use conbal_core::state::World;
use plotters::prelude::*;
use std::path::Path;

/// One bar of the picture, in cell coordinates (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bar {
    /// Start (centre of a sphere).
    pub a: DVec2,
    /// End (centre of the partner, or of its periodic image).
    pub b: DVec2,
    /// Width class 1–4: normal force in (0, ¼], (¼, ½], (½, ¾], (¾, 1] of the largest.
    pub class: u8,
    /// At the Coulomb limit.
    pub sliding: bool,
}

/// One circle of the picture (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Disc {
    /// Centre.
    pub c: DVec2,
    /// Radius (section radius in 3D).
    pub r: f64,
}

/// What part of the state a picture shows, in fractional coordinates of the cell.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct View {
    /// 3D: the cutting plane at this fraction of the third cell vector, in [0, 1).
    pub slice: f64,
    /// The window [s1 from, s2 from, s1 to, s2 to] of the first two cell vectors: spheres whose
    /// centres lie in it, with their contacts; [0, 0, 1, 1] is the whole cell.
    pub window: [f64; 4],
}

impl Default for View {
    fn default() -> View {
        View {
            slice: 0.5,
            window: [0.0, 0.0, 1.0, 1.0],
        }
    }
}

/// What a picture shows, before drawing.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// Corner of the window drawn (m): the cell's origin for the whole cell.
    pub origin: DVec2,
    /// Cell vectors in the plane (m), or the window's edges.
    pub h1: DVec2,
    /// Second cell vector (m).
    pub h2: DVec2,
    /// Circles.
    pub discs: Vec<Disc>,
    /// Bars; a contact across the boundary gives two.
    pub bars: Vec<Bar>,
    /// Largest normal force (N).
    pub f_max: f64,
}

/// Width class of a normal force `f` of the largest `f_max`.
pub fn class(f: f64, f_max: f64) -> u8 {
    let q = if f_max > 0.0 { f / f_max } else { 0.0 };
    if q <= 0.25 {
        1
    } else if q <= 0.5 {
        2
    } else if q <= 0.75 {
        3
    } else {
        4
    }
}

/// The scene of the current state of `w`: the whole cell, 3D states cut at their mid-plane.
pub fn scene(w: &World) -> Scene {
    scene_of(w, &View::default())
}

/// The scene of `view` of the current state of `w`. Contacts are visited twice (the largest
/// force, then the bars), never collected: memory is one slot per sphere and the scene itself.
pub fn scene_of(w: &World, view: &View) -> Scene {
    let h = w.cell.h;
    let p = &w.particles;
    let h_inv = h.inverse();
    let dim = w.dim();
    let [u0, v0, u1, v1] = view.window;
    // In 3D: spheres cut by the plane spanned by h1, h2 through the point at `slice` of h3.
    let (mid, normal) = match dim {
        Dim::Two => (DVec3::ZERO, DVec3::Z),
        Dim::Three => {
            let nz = h.x_axis.cross(h.y_axis).normalize();
            (h * DVec3::new(0.5, 0.5, view.slice), nz)
        }
    };
    let wrap = |x: DVec3| -> DVec3 {
        let (xw, _) = w.cell.wrap(&h_inv, x);
        xw
    };
    let mut cut = vec![None; p.len()];
    let mut discs = Vec::new();
    for (i, slot) in cut.iter_mut().enumerate() {
        let x = wrap(p.pos[i]);
        let (c, r) = match dim {
            Dim::Two => (x, p.radius[i]),
            Dim::Three => {
                // The nearest image of the sphere across the plane.
                let mut dz = (x - mid).dot(normal);
                let period = h.z_axis.dot(normal);
                dz -= (dz / period).round() * period;
                if dz.abs() >= p.radius[i] {
                    continue;
                }
                (
                    x - normal * dz,
                    (p.radius[i] * p.radius[i] - dz * dz).sqrt(),
                )
            }
        };
        let f = h_inv * c;
        let inside = (u0..u1).contains(&f.x) && (v0..v1).contains(&f.y);
        *slot = Some((c, inside));
        if inside {
            discs.push(Disc { c: c.truncate(), r });
        }
    }
    let mut f_max = 0.0f64;
    w.for_each_contact(|c| f_max = f_max.max(c.fn_el));
    let mut bars = Vec::new();
    w.for_each_contact(|c| {
        let (i, j) = (c.pair.i as usize, c.pair.j as usize);
        let (Some((xi, in_i)), Some((xj, in_j))) = (cut[i], cut[j]) else {
            return;
        };
        let l = c.branch - normal * c.branch.dot(normal);
        let class = class(c.fn_el, f_max);
        let a = xi.truncate();
        let b = xj.truncate();
        let li = l.truncate();
        // From i towards j's image; if that is not j itself, also from j back towards i's image.
        let across = (a + li - b).length() > 1e-9 * li.length().max(1e-300);
        if in_i || (in_j && !across) {
            bars.push(Bar {
                a,
                b: a + li,
                class,
                sliding: c.sliding,
            });
        }
        if across && in_j {
            bars.push(Bar {
                a: b - li,
                b,
                class,
                sliding: c.sliding,
            });
        }
    });
    let (h1, h2) = (h.x_axis.truncate(), h.y_axis.truncate());
    Scene {
        origin: h1 * u0 + h2 * v0,
        h1: h1 * (u1 - u0),
        h2: h2 * (v1 - v0),
        discs,
        bars,
        f_max,
    }
}

/// Options of [`draw_with`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Style {
    /// Sliding contacts in red.
    pub sliding: bool,
    /// Spheres filled by size, from light grey (smallest) to light blue (largest).
    pub sizes: bool,
    /// A line above the picture saying what state it is (stage, strain, p); none when empty.
    pub caption: String,
}

/// Height of the legend strip under the cell (px), and of the caption line above it.
const LEGEND: u32 = 54;
const CAPTION: u32 = 30;

/// Draws `s` into `path` (`.svg` or `.png`), `px` pixels on the longer side.
pub fn draw(s: &Scene, path: &Path, px: u32, show_sliding: bool) -> Result<(), StatsError> {
    draw_with(
        s,
        path,
        px,
        &Style {
            sliding: show_sliding,
            sizes: false,
            caption: String::new(),
        },
    )
}

/// [`draw`] with a [`Style`].
pub fn draw_with(s: &Scene, path: &Path, px: u32, style: &Style) -> Result<(), StatsError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    let o = s.origin;
    let corners = [o, o + s.h1, o + s.h1 + s.h2, o + s.h2];
    let r_max = s.discs.iter().map(|d| d.r).fold(0.0, f64::max);
    let lo = corners
        .iter()
        .fold(DVec2::splat(f64::INFINITY), |a, c| a.min(*c))
        - 2.0 * r_max;
    let hi = corners
        .iter()
        .fold(DVec2::splat(f64::NEG_INFINITY), |a, c| a.max(*c))
        + 2.0 * r_max;
    let span = hi - lo;
    let scale = (px as f64 - 20.0) / span.x.max(span.y);
    let top = if style.caption.is_empty() { 0 } else { CAPTION };
    // At least 560 px wide, for the legend; the cell centred.
    let natural = (span.x * scale + 20.0).ceil() as u32;
    let (wpx, hpx) = (
        natural.max(560),
        (span.y * scale + 20.0).ceil() as u32 + top,
    );
    let x0 = 10.0 + 0.5 * (wpx - natural) as f64;
    let r_min = s.discs.iter().map(|d| d.r).fold(f64::INFINITY, f64::min);
    let m = Map {
        lo,
        x0,
        scale,
        hpx,
        base: (0.125 * r_min * scale).max(0.5),
    };
    match ext.as_str() {
        "svg" => paint(
            SVGBackend::new(path, (wpx, hpx + LEGEND)).into_drawing_area(),
            s,
            &m,
            &corners,
            style,
        ),
        "png" => paint(
            BitMapBackend::new(path, (wpx, hpx + LEGEND)).into_drawing_area(),
            s,
            &m,
            &corners,
            style,
        ),
        other => Err(StatsError::Draw(format!(
            "picture format {other:?}: use .svg or .png"
        ))),
    }
    .map_err(|x| StatsError::Output {
        path: path.to_path_buf(),
        reason: x.to_string(),
    })
}

/// `x` with `digits` significant digits, in plain notation from 1e-3 to 1e5, else scientific.
pub fn significant(x: f64, digits: usize) -> String {
    if x == 0.0 || !x.is_finite() {
        return format!("{x}");
    }
    let mag = x.abs().log10().floor() as i32;
    if (-3..5).contains(&mag) {
        let decimals = (digits as i32 - 1 - mag).max(0) as usize;
        format!("{x:.decimals$}")
    } else {
        format!("{:.*e}", digits - 1, x)
    }
}

/// From cell coordinates (m) to pixels.
struct Map {
    lo: DVec2,
    /// Pixel column of `lo.x`.
    x0: f64,
    scale: f64,
    hpx: u32,
    /// Bar width of class 1 (px).
    base: f64,
}

impl Map {
    fn to(&self, p: DVec2) -> (i32, i32) {
        (
            (self.x0 + (p.x - self.lo.x) * self.scale).round() as i32,
            (self.hpx as f64 - 10.0 - (p.y - self.lo.y) * self.scale).round() as i32,
        )
    }
}

fn paint<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    s: &Scene,
    m: &Map,
    corners: &[DVec2; 4],
    style: &Style,
) -> Result<(), StatsError> {
    let e = |x: DrawingAreaErrorKind<DB::ErrorType>| StatsError::Draw(x.to_string());
    root.fill(&WHITE).map_err(e)?;
    let outline: Vec<(i32, i32)> = corners
        .iter()
        .chain(&corners[..1])
        .map(|c| m.to(*c))
        .collect();
    root.draw(&PathElement::new(
        outline,
        RGBColor(120, 120, 120).stroke_width(1),
    ))
    .map_err(e)?;
    let (rlo, rhi) = s.discs.iter().fold((f64::INFINITY, 0.0f64), |(a, b), d| {
        (a.min(d.r), b.max(d.r))
    });
    for d in &s.discs {
        let r = (d.r * m.scale).round().max(1.0) as i32;
        if style.sizes {
            let q = if rhi > rlo {
                (d.r - rlo) / (rhi - rlo)
            } else {
                0.0
            };
            let mix = |a: f64, b: f64| (a + (b - a) * q).round() as u8;
            let fill = RGBColor(mix(225.0, 170.0), mix(225.0, 200.0), mix(225.0, 240.0));
            root.draw(&Circle::new(m.to(d.c), r, fill.filled()))
                .map_err(e)?;
        }
        root.draw(&Circle::new(
            m.to(d.c),
            r,
            RGBColor(150, 150, 150).stroke_width(1),
        ))
        .map_err(e)?;
    }
    for b in &s.bars {
        let colour = if style.sliding && b.sliding {
            RGBColor(200, 30, 30)
        } else {
            BLACK
        };
        let width = (m.base * b.class as f64).round().max(1.0) as u32;
        root.draw(&PathElement::new(
            vec![m.to(b.a), m.to(b.b)],
            colour.stroke_width(width),
        ))
        .map_err(e)?;
    }
    // The legend under the cell: the four bar widths and the forces they stand for.
    crate::plot::register_font();
    let y = m.hpx as i32 + LEGEND as i32 / 2 - 6;
    let font = ("sans-serif", 14).into_font().color(&BLACK);
    let mut x = 10;
    for (k, label) in ["0–¼", "¼–½", "½–¾", "¾–1"].iter().enumerate() {
        let width = (m.base * (k + 1) as f64).round().max(1.0) as u32;
        root.draw(&PathElement::new(
            vec![(x, y), (x + 28, y)],
            BLACK.stroke_width(width),
        ))
        .map_err(e)?;
        root.draw(&Text::new(label.to_string(), (x + 34, y - 8), font.clone()))
            .map_err(e)?;
        x += 80;
    }
    let mut note = format!("of fmax = {} N", significant(s.f_max, 4));
    if style.sliding {
        note.push_str("; red: sliding");
    }
    root.draw(&Text::new(note, (x, y - 8), font.clone()))
        .map_err(e)?;
    if !style.caption.is_empty() {
        root.draw(&Text::new(
            style.caption.clone(),
            (10, 6),
            ("sans-serif", 17).into_font().color(&BLACK),
        ))
        .map_err(e)?;
    }
    root.present().map_err(e)
}
