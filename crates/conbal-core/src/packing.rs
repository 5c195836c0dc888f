//! Packings: random generation of N spheres with one to three radii or a grading curve (random
//! sequential addition in a loose periodic cell, reproducible from a seed; compaction is a
//! program stage), the grading statistics of a packing (D10 … D60 by mass), and the CSV packing
//! format (cell matrix, then x, y, z, radius per particle).

use crate::cell::Cell;
use crate::math::Dim;
use crate::particles::Particles;
use glam::{DMat3, DVec3};
use rand_chacha::rand_core::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// What to generate.
#[derive(Clone, Debug, PartialEq)]
pub struct PackingSpec {
    /// Dimension.
    pub dim: Dim,
    /// Number of spheres.
    pub count: usize,
    /// Radii (m), one to three (unused with a grading).
    pub radii: Vec<f64>,
    /// Number fractions of each radius (sum 1).
    pub fractions: Vec<f64>,
    /// A grading curve the sizes follow instead of `radii` and `fractions`.
    pub grading: Option<Grading>,
    /// Porosity of the loose initial gas (area porosity in 2D).
    pub initial_porosity: f64,
    /// Seed of the ChaCha8 generator.
    pub seed: u64,
    /// Monolayer thickness for 2D stress (m); `None`: the mean diameter.
    pub thickness: Option<f64>,
}

/// Error of packing generation or parsing.
#[derive(Debug, thiserror::Error)]
pub enum PackingError {
    /// Random addition could not place every sphere.
    #[error("could not place sphere {placed} of {count} at initial porosity {porosity}; raise packing.initial_porosity")]
    Jammed {
        /// Spheres placed.
        placed: usize,
        /// Requested.
        count: usize,
        /// Initial porosity used.
        porosity: f64,
    },
    /// A line of a packing CSV is malformed.
    #[error("line {line}: {msg}")]
    Csv {
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        msg: String,
    },
}

fn uniform(rng: &mut ChaCha8Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Generates a loose random packing: radii assigned by number fraction in random order, centres
/// placed by random sequential addition without overlap, largest spheres first.
pub fn generate(spec: &PackingSpec) -> Result<(Cell, Particles), PackingError> {
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let n = spec.count;
    let mut radius = Vec::with_capacity(n);
    if let Some(g) = &spec.grading {
        radius.extend(g.sample(n).into_iter().map(|d| 0.5 * d));
    } else {
        let mut assigned = 0usize;
        for (k, (&r, &f)) in spec.radii.iter().zip(&spec.fractions).enumerate() {
            let c = if k + 1 == spec.radii.len() {
                n - assigned
            } else {
                ((f * n as f64).round() as usize).min(n - assigned)
            };
            radius.extend(std::iter::repeat_n(r, c));
            assigned += c;
        }
    }
    // Fisher–Yates shuffle so sizes are not ordered by index.
    for i in (1..n).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        radius.swap(i, j);
    }
    let pi = std::f64::consts::PI;
    let mean_d = 2.0 * radius.iter().sum::<f64>() / n as f64;
    let thickness = spec.thickness.unwrap_or(mean_d);
    let cell = match spec.dim {
        Dim::Three => {
            let vs: f64 = radius.iter().map(|r| 4.0 / 3.0 * pi * r * r * r).sum();
            let side = (vs / (1.0 - spec.initial_porosity)).cbrt();
            Cell::orthogonal(Dim::Three, DVec3::splat(side), thickness)
        }
        Dim::Two => {
            let a: f64 = radius.iter().map(|r| pi * r * r).sum();
            let side = (a / (1.0 - spec.initial_porosity)).sqrt();
            Cell::orthogonal(Dim::Two, DVec3::new(side, side, 0.0), thickness)
        }
    };
    let side = cell.h.x_axis.x;
    let r_max = radius.iter().cloned().fold(0.0, f64::max);
    let nb = ((side / (2.0 * r_max)).floor() as usize).max(1);
    let nz = if spec.dim == Dim::Three { nb } else { 1 };
    let mut bins: Vec<Vec<usize>> = vec![Vec::new(); nb * nb * nz];
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| radius[b].total_cmp(&radius[a]).then(a.cmp(&b)));
    let mut pos = vec![DVec3::ZERO; n];
    let bin_of = |x: DVec3| -> [usize; 3] {
        let f = |v: f64| ((v / side * nb as f64).floor() as usize).min(nb - 1);
        [f(x.x), f(x.y), if nz > 1 { f(x.z) } else { 0 }]
    };
    let max_tries = 20_000usize;
    for (placed, &i) in order.iter().enumerate() {
        let mut ok = false;
        for _ in 0..max_tries {
            let x = DVec3::new(
                uniform(&mut rng) * side,
                uniform(&mut rng) * side,
                if spec.dim == Dim::Three {
                    uniform(&mut rng) * side
                } else {
                    0.0
                },
            );
            let b = bin_of(x);
            let mut clear = true;
            'search: for dz in -(nz.min(2) as i64 - 1).min(1)..=(nz.min(2) as i64 - 1).min(1) {
                for dy in -1i64..=1 {
                    for dx in -1i64..=1 {
                        let c = [
                            (b[0] as i64 + dx).rem_euclid(nb as i64) as usize,
                            (b[1] as i64 + dy).rem_euclid(nb as i64) as usize,
                            (b[2] as i64 + dz).rem_euclid(nz as i64) as usize,
                        ];
                        for &j in &bins[c[0] + nb * (c[1] + nb * c[2])] {
                            let mut d = pos[j] - x;
                            for a in 0..spec.dim.n() {
                                d[a] -= side * (d[a] / side).round();
                            }
                            let rr = radius[i] + radius[j];
                            if d.length_squared() < rr * rr {
                                clear = false;
                                break 'search;
                            }
                        }
                    }
                }
            }
            if clear {
                pos[i] = x;
                bins[b[0] + nb * (b[1] + nb * b[2])].push(i);
                ok = true;
                break;
            }
        }
        if !ok {
            return Err(PackingError::Jammed {
                placed,
                count: n,
                porosity: spec.initial_porosity,
            });
        }
    }
    Ok((cell, Particles::at_rest(pos, radius)))
}

/// A grading curve: the fraction finer by mass against the diameter (a sieve curve), read
/// linearly in log d between its points. Diameters increase, fractions do not decrease, from 0 at
/// the first point to 1 at the last.
#[derive(Clone, Debug, PartialEq)]
pub struct Grading {
    /// Diameters (m), increasing.
    pub diameters: Vec<f64>,
    /// Fraction finer by mass at each diameter, in [0, 1]: 0 first, 1 last.
    pub passing: Vec<f64>,
}

/// The characteristic diameters of a grading (m), by mass: D10, D30, D50, D60, the uniformity
/// Cu = D60/D10 and the curvature Cc = D30²/(D10 D60).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GradingStats {
    /// Diameter with 10 % of the mass finer (m).
    pub d10: f64,
    /// 30 % finer (m).
    pub d30: f64,
    /// 50 % finer (m).
    pub d50: f64,
    /// 60 % finer (m).
    pub d60: f64,
    /// Coefficient of uniformity D60/D10.
    pub cu: f64,
    /// Coefficient of curvature D30²/(D10 D60).
    pub cc: f64,
}

/// Where a log-normal grading is cut: ±2.5 standard deviations of ln d (0.62 % of the mass
/// each side), so that the sizes stay within a bounded ratio.
const LOG_NORMAL_CUT: f64 = 2.5;

/// Standard normal distribution function (Abramowitz & Stegun 26.2.17 through erfc 7.1.26,
/// |error| < 1.5e-7).
fn normal_cdf(z: f64) -> f64 {
    let x = z.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.3275911 * x);
    let poly = t
        * (0.254829592
            + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429))));
    let erfc = poly * (-x * x).exp();
    if z >= 0.0 {
        1.0 - 0.5 * erfc
    } else {
        0.5 * erfc
    }
}

impl Grading {
    /// A log-normal grading by mass with median `d50` (m) and uniformity `cu` = D60/D10 (> 1),
    /// cut at ±2.5 σ of ln d and tabulated at 51 points; σ is chosen so that the cut curve has
    /// exactly this Cu (the D values of the cut curve, not of the infinite one).
    pub fn log_normal(d50: f64, cu: f64) -> Grading {
        let (lo, hi) = (normal_cdf(-LOG_NORMAL_CUT), normal_cdf(LOG_NORMAL_CUT));
        let cut = |z: f64| (normal_cdf(z) - lo) / (hi - lo);
        // z of the cut curve at fraction f, by bisection (the curve is increasing).
        let z_at = |f: f64| {
            let (mut a, mut b) = (-LOG_NORMAL_CUT, LOG_NORMAL_CUT);
            for _ in 0..100 {
                let m = 0.5 * (a + b);
                if cut(m) < f {
                    a = m;
                } else {
                    b = m;
                }
            }
            0.5 * (a + b)
        };
        let sigma = cu.ln() / (z_at(0.6) - z_at(0.1));
        let points = 51;
        let mut diameters = Vec::with_capacity(points);
        let mut passing = Vec::with_capacity(points);
        for k in 0..points {
            let z = -LOG_NORMAL_CUT + 2.0 * LOG_NORMAL_CUT * k as f64 / (points - 1) as f64;
            diameters.push(d50 * (sigma * z).exp());
            passing.push(cut(z).clamp(0.0, 1.0));
        }
        passing[0] = 0.0;
        passing[points - 1] = 1.0;
        Grading { diameters, passing }
    }

    /// The diameters that carry mass: from the last point with nothing finer to the first with
    /// everything finer (m).
    pub fn range(&self) -> (f64, f64) {
        let n = self.passing.len();
        let first = self.passing.iter().rposition(|&p| p <= 0.0).unwrap_or(0);
        let last = self.passing.iter().position(|&p| p >= 1.0).unwrap_or(n - 1);
        (self.diameters[first], self.diameters[last])
    }

    /// The diameter with fraction `f` of the mass finer (m), linear in log d between points.
    pub fn diameter_at(&self, f: f64) -> f64 {
        let (d, p) = (&self.diameters, &self.passing);
        for k in 1..d.len() {
            if p[k] >= f && p[k] > p[k - 1] {
                let t = ((f - p[k - 1]) / (p[k] - p[k - 1])).clamp(0.0, 1.0);
                return d[k - 1] * (d[k] / d[k - 1]).powf(t);
            }
        }
        d[d.len() - 1]
    }

    /// The D values of the curve itself.
    pub fn stats(&self) -> GradingStats {
        GradingStats::from_d(|f| self.diameter_at(f))
    }

    /// `n` diameters (m) whose mass follows the curve: the number distribution (the mass
    /// density over ln d divided by d³) cut into `n` strata of equal count, one diameter at the
    /// middle of each, so that a few thousand spheres already give the curve's D values.
    /// Within a segment of the curve the mass is uniform in u = ln d, so the number there is
    /// ∝ e^(−3u) and its distribution inverts in closed form.
    pub fn sample(&self, n: usize) -> Vec<f64> {
        let (d, p) = (&self.diameters, &self.passing);
        // Number in each segment, ∝ Δm/Δu · (e^(−3u0) − e^(−3u1))/3, with d scaled by the
        // first diameter (no overflow).
        let d0 = d[0];
        let seg: Vec<(f64, f64, f64)> = (1..d.len())
            .map(|k| {
                let (u0, u1) = ((d[k - 1] / d0).ln(), (d[k] / d0).ln());
                let dm = p[k] - p[k - 1];
                let (e0, e1) = ((-3.0 * u0).exp(), (-3.0 * u1).exp());
                let count = if dm > 0.0 && u1 > u0 {
                    dm / (u1 - u0) * (e0 - e1) / 3.0
                } else {
                    0.0
                };
                (count, e0, e1)
            })
            .collect();
        let total: f64 = seg.iter().map(|s| s.0).sum();
        let mut out = Vec::with_capacity(n);
        let (mut k, mut below) = (0usize, 0.0);
        for i in 0..n {
            let q = (i as f64 + 0.5) / n as f64 * total;
            while k + 1 < seg.len() && below + seg[k].0 < q {
                below += seg[k].0;
                k += 1;
            }
            let (count, e0, e1) = seg[k];
            let t = if count > 0.0 {
                ((q - below) / count).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let u = -(e0 - t * (e0 - e1)).ln() / 3.0;
            out.push(d0 * u.exp());
        }
        out
    }
}

impl GradingStats {
    fn from_d(d: impl Fn(f64) -> f64) -> GradingStats {
        let (d10, d30, d50, d60) = (d(0.1), d(0.3), d(0.5), d(0.6));
        GradingStats {
            d10,
            d30,
            d50,
            d60,
            cu: d60 / d10,
            cc: d30 * d30 / (d10 * d60),
        }
    }

    /// The D values by mass of spheres of diameters `d` (m): the sieve curve of the spheres
    /// (each sphere's mass ∝ d³ spread over its own size), read as [`Grading::diameter_at`]
    /// reads a curve, between the spheres' diameters in order.
    pub fn of(d: &[f64]) -> GradingStats {
        let mut d: Vec<f64> = d.to_vec();
        d.sort_by(f64::total_cmp);
        let total: f64 = d.iter().map(|x| x * x * x).sum();
        // The fraction finer at each sphere's size: half its own mass counted (mid-point rule).
        let mut acc = 0.0;
        let passing: Vec<f64> = d
            .iter()
            .map(|x| {
                let m = x * x * x / total;
                let f = acc + 0.5 * m;
                acc += m;
                f
            })
            .collect();
        let at = |f: f64| {
            if f <= passing[0] {
                return d[0];
            }
            for k in 1..d.len() {
                if passing[k] >= f {
                    let t = (f - passing[k - 1]) / (passing[k] - passing[k - 1]);
                    return d[k - 1] * (d[k] / d[k - 1]).powf(t);
                }
            }
            d[d.len() - 1]
        };
        GradingStats::from_d(at)
    }
}

/// The limiting void ratios of a packing's grains, the reference of its relative density
/// Dr = (e_max − e) / (e_max − e_min).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VoidRatioLimits {
    /// Densest void ratio e_min.
    pub e_min: f64,
    /// Loosest void ratio e_max.
    pub e_max: f64,
    /// Found by conbal's own compactions (frictionless, and at high friction from the loose
    /// gas), not given from the laboratory.
    pub simulated: bool,
}

impl VoidRatioLimits {
    /// Relative density (a fraction) at void ratio `e`.
    pub fn relative_density(&self, e: f64) -> f64 {
        (self.e_max - e) / (self.e_max - self.e_min)
    }
    /// Void ratio at relative density `dr` (a fraction).
    pub fn void_ratio(&self, dr: f64) -> f64 {
        self.e_max - dr * (self.e_max - self.e_min)
    }
}

/// Writes a packing as CSV into `w` (give it a buffered writer), streamed: a comment line, three
/// rows of H, then `x,y,z,radius` per particle (SI), in the order of the input labels.
pub fn write_csv(cell: &Cell, p: &Particles, w: &mut impl std::io::Write) -> std::io::Result<()> {
    write_csv_head(cell, w)?;
    for i in p.order() {
        let (x, r) = (p.pos[i], p.radius[i]);
        writeln!(w, "{},{},{},{}", x.x, x.y, x.z, r)?;
    }
    Ok(())
}

/// The lines of a packing CSV before its particles: the comment and the rows of H.
pub fn write_csv_head<W: std::io::Write + ?Sized>(cell: &Cell, w: &mut W) -> std::io::Result<()> {
    w.write_all(b"# conbal packing: rows of the cell matrix H (m), then x,y,z,radius (m)\n")?;
    let h = cell.h;
    for a in 0..3 {
        let r = h.row(a);
        writeln!(w, "{},{},{}", r.x, r.y, r.z)?;
    }
    Ok(())
}

/// Parses the CSV of [`write_csv`] line by line from `r` (give it a buffered reader), without
/// holding the text; `#` lines and an optional `x,y,z,radius` header are skipped. For 2D the
/// third row of H gives the thickness (H33) and x3 must be zero.
pub fn read_csv(r: impl std::io::BufRead, dim: Dim) -> Result<(Cell, Particles), PackingError> {
    let mut pos = Vec::new();
    let mut radius = Vec::new();
    let (cell, _) = read_csv_with(r, dim, |x, r| {
        pos.push(x);
        radius.push(r);
    })?;
    Ok((cell, Particles::at_rest(pos, radius)))
}

/// [`read_csv`] handing each particle's centre and radius to `visit` in file order instead of
/// keeping them: the cell and the particle count.
pub fn read_csv_with(
    mut r: impl std::io::BufRead,
    dim: Dim,
    mut visit: impl FnMut(DVec3, f64),
) -> Result<(Cell, usize), PackingError> {
    let mut rows: Vec<[f64; 3]> = Vec::new();
    let mut count = 0usize;
    let mut buf = String::new();
    let mut ln = 0;
    loop {
        buf.clear();
        let n = r.read_line(&mut buf).map_err(|e| PackingError::Csv {
            line: ln + 1,
            msg: format!("cannot read ({e})"),
        })?;
        if n == 0 {
            break;
        }
        ln += 1;
        let line = buf.as_str().trim();
        let lnum = ln;
        if line.is_empty()
            || line.starts_with('#')
            || line.starts_with('x')
            || line.starts_with('h')
        {
            continue;
        }
        let vals: Result<Vec<f64>, _> = line.split(',').map(|v| v.trim().parse::<f64>()).collect();
        let vals = vals.map_err(|e| PackingError::Csv {
            line: lnum,
            msg: format!("not a number ({e}) in {line:?}"),
        })?;
        if vals.iter().any(|v| !v.is_finite()) {
            return Err(PackingError::Csv {
                line: lnum,
                msg: "non-finite value".into(),
            });
        }
        if rows.len() < 3 {
            if vals.len() != 3 {
                return Err(PackingError::Csv {
                    line: lnum,
                    msg: format!(
                        "a row of the cell matrix needs 3 values, found {}",
                        vals.len()
                    ),
                });
            }
            rows.push([vals[0], vals[1], vals[2]]);
        } else {
            if vals.len() != 4 {
                return Err(PackingError::Csv {
                    line: lnum,
                    msg: format!(
                        "a particle needs x,y,z,radius (4 values), found {}",
                        vals.len()
                    ),
                });
            }
            if vals[3] <= 0.0 {
                return Err(PackingError::Csv {
                    line: lnum,
                    msg: format!("radius must be positive, found {}", vals[3]),
                });
            }
            if dim == Dim::Two && vals[2] != 0.0 {
                return Err(PackingError::Csv {
                    line: lnum,
                    msg: format!("a 2D packing needs z = 0, found {}", vals[2]),
                });
            }
            visit(DVec3::new(vals[0], vals[1], vals[2]), vals[3]);
            count += 1;
        }
    }
    if rows.len() < 3 {
        return Err(PackingError::Csv {
            line: 0,
            msg: "missing the three rows of the cell matrix".into(),
        });
    }
    if count == 0 {
        return Err(PackingError::Csv {
            line: 0,
            msg: "no particles".into(),
        });
    }
    let h = DMat3::from_cols_array_2d(&[rows[0], rows[1], rows[2]]).transpose();
    let det = h.determinant();
    if det.is_nan() || det <= 0.0 {
        return Err(PackingError::Csv {
            line: 0,
            msg: format!("the cell matrix must have a positive determinant, found {det}"),
        });
    }
    let thickness = h.z_axis.z;
    Ok((
        Cell {
            dim,
            h,
            l: DMat3::ZERO,
            thickness,
        },
        count,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn generation_is_reproducible_and_round_trips() {
        let spec = PackingSpec {
            dim: Dim::Three,
            count: 300,
            radii: vec![0.5e-3, 0.75e-3],
            fractions: vec![0.5, 0.5],
            grading: None,
            initial_porosity: 0.7,
            seed: 7,
            thickness: None,
        };
        let (c1, p1) = generate(&spec).unwrap();
        let (_, p2) = generate(&spec).unwrap();
        assert_eq!(p1.pos, p2.pos);
        assert_eq!(p1.radius.iter().filter(|&&r| r == 0.5e-3).count(), 150);
        let mut text = Vec::new();
        write_csv(&c1, &p1, &mut text).unwrap();
        let (c3, p3) = read_csv(text.as_slice(), Dim::Three).unwrap();
        assert_eq!(c3.h, c1.h);
        assert_eq!(p3.pos, p1.pos);
    }
}
