//! `[packing]`: a packing imported from CSV, or generated (sizes, number fractions, loose-gas
//! porosity) and compacted (friction, pressure, target porosity).

use super::RawPacking;
use crate::ctx::Ctx;
use crate::units::{show, Kind};
use crate::{PackingSource, ScenarioError};
use conbal_core::math::Dim;
use conbal_core::packing::{Grading, PackingSpec, VoidRatioLimits};
use conbal_core::program::Density;
use std::path::Path;

/// Largest ratio of the largest to the smallest radius of a packing.
pub const MAX_RADIUS_RATIO: f64 = 20.0;

/// The gradings shipped by name (docs/scenario.md gives their sources).
pub const NAMED_GRADINGS: [&str; 2] = ["toyoura", "ottawa-20-30"];

/// A shipped grading by name.
pub fn named_grading(name: &str) -> Option<Grading> {
    match name {
        // Toyoura sand: D50 0.19 mm, Cu 1.5, inside the published 0.17–0.20 mm and 1.3–1.7
        // (e.g. Verdugo & Ishihara 1996: D50 0.17 mm, Uc 1.7; Yoshimine et al. 1998:
        // D50 0.20 mm, Uc 1.5), as a log-normal curve.
        "toyoura" => Some(Grading::log_normal(0.19e-3, 1.5)),
        // Ottawa 20–30 sand (ASTM C778 graded standard sand): 100 % passing 1.18 mm (No. 16),
        // 85–100 % passing 0.85 mm (No. 20), 0–5 % passing 0.60 mm (No. 30); the middle of each
        // band, and nothing finer than 0.5 mm. D50 0.72 mm, Cu 1.21.
        "ottawa-20-30" => Some(Grading {
            diameters: vec![0.5e-3, 0.6e-3, 0.85e-3, 1.18e-3],
            passing: vec![0.0, 0.025, 0.925, 1.0],
        }),
        _ => None,
    }
}

/// `packing.grading`: a shipped name, a sieve curve `{ diameters = [...], passing = [...] }`
/// (percent finer by mass), or `{ d50 = "...", uniformity = Cu }` (log-normal by mass); the
/// sizes that carry mass must lie within [`MAX_RADIUS_RATIO`].
fn grading(cx: &Ctx, v: &toml::Value) -> Result<Grading, ScenarioError> {
    let key = "packing.grading";
    let allowed = format!(
        "one of {} (shipped curves), a sieve curve {{ diameters = [\"0.1 mm\", ...], passing = \
         [\"0 %\", ..., \"100 %\"] }}, or {{ d50 = \"0.2 mm\", uniformity = 1.5 }}",
        NAMED_GRADINGS.join(", ")
    );
    let quantity = |k: &str, x: &toml::Value| -> Result<crate::units::Quantity, ScenarioError> {
        match x {
            toml::Value::String(t) => Ok(crate::units::Quantity::Text(t.clone())),
            toml::Value::Float(f) => Ok(crate::units::Quantity::Num(*f)),
            toml::Value::Integer(i) => Ok(crate::units::Quantity::Num(*i as f64)),
            other => Err(cx.bad(k, other, "a number with a unit")),
        }
    };
    let g = match v {
        toml::Value::String(name) => named_grading(name).ok_or_else(|| cx.bad(key, v, &allowed))?,
        toml::Value::Table(t) => {
            let known = ["diameters", "passing", "d50", "uniformity"];
            if let Some(k) = t.keys().find(|k| !known.contains(&k.as_str())) {
                return Err(cx.bad(&format!("{key}.{k}"), "(given)", &allowed));
            }
            match (
                t.get("diameters"),
                t.get("passing"),
                t.get("d50"),
                t.get("uniformity"),
            ) {
                (Some(d), Some(p), None, None) => {
                    let (Some(d), Some(p)) = (d.as_array(), p.as_array()) else {
                        return Err(cx.bad(key, v, &allowed));
                    };
                    if d.len() != p.len() || d.len() < 2 || d.len() > 100 {
                        return Err(cx.bad(
                            key,
                            format!("({} diameters, {} passing)", d.len(), p.len()),
                            "as many percentages passing as diameters, 2 to 100 of each",
                        ));
                    }
                    let mut diameters = Vec::new();
                    let mut passing = Vec::new();
                    for (i, (x, y)) in d.iter().zip(p).enumerate() {
                        let kd = format!("{key}.diameters[{}]", i + 1);
                        let kp = format!("{key}.passing[{}]", i + 1);
                        let dv = cx.positive(&kd, &quantity(&kd, x)?, Kind::Length)?;
                        let pv = cx.q(&kp, &quantity(&kp, y)?, Kind::Ratio)?;
                        if let Some(&last) = diameters.last() {
                            if dv <= last {
                                return Err(cx.bad(&kd, x, "diameters in increasing order"));
                            }
                        }
                        let lo = passing.last().copied().unwrap_or(0.0);
                        if !(lo..=1.0).contains(&pv) {
                            return Err(cx.bad(
                                &kp,
                                y,
                                "a percentage finer in [0 %, 100 %], not below the one before",
                            ));
                        }
                        diameters.push(dv);
                        passing.push(pv);
                    }
                    if passing[0] != 0.0 || passing[passing.len() - 1] != 1.0 {
                        return Err(cx.bad(
                            &format!("{key}.passing"),
                            v.get("passing").map_or(String::new(), |x| x.to_string()),
                            "a curve from \"0 %\" at the first diameter to \"100 %\" at the last",
                        ));
                    }
                    Grading { diameters, passing }
                }
                (None, None, Some(d50), Some(cu)) => {
                    let kd = format!("{key}.d50");
                    let d50 = cx.positive(&kd, &quantity(&kd, d50)?, Kind::Length)?;
                    let ku = format!("{key}.uniformity");
                    let cu = cu.as_float().or(cu.as_integer().map(|i| i as f64));
                    let cu = match cu {
                        Some(c) if c > 1.0 && c <= 10.0 => c,
                        _ => {
                            return Err(cx.bad(
                                &ku,
                                v.get("uniformity").unwrap(),
                                "a coefficient of uniformity Cu = D60/D10 in (1, 10]",
                            ))
                        }
                    };
                    Grading::log_normal(d50, cu)
                }
                _ => return Err(cx.bad(key, v, &allowed)),
            }
        }
        _ => return Err(cx.bad(key, v, &allowed)),
    };
    let (lo, hi) = g.range();
    if hi > MAX_RADIUS_RATIO * lo {
        return Err(cx.bad(
            key,
            format!(
                "(sizes from {:.4} mm to {:.4} mm, a ratio of {:.3})",
                lo * 1e3,
                hi * 1e3,
                hi / lo
            ),
            &format!(
                "a curve whose sizes lie within a ratio of {MAX_RADIUS_RATIO}: the time step \
                 follows the smallest sphere and the neighbour search the largest (a log-normal \
                 curve spans Cu^3.3)"
            ),
        ));
    }
    Ok(g)
}

/// Copies per cell vector of `packing.tile`: an integer (the same along every periodic axis) or
/// one integer per axis (two in 2D), each ≥ 1; only with `packing.file`.
pub(crate) fn tile(cx: &Ctx, rp: &RawPacking, dim: Dim) -> Result<[usize; 3], ScenarioError> {
    let Some(v) = &rp.tile else {
        return Ok([1, 1, 1]);
    };
    let nd = dim.n();
    let allowed = if dim == Dim::Two {
        "copies per cell vector: an integer ≥ 1 or two of them, e.g. 4 or [4, 2]"
    } else {
        "copies per cell vector: an integer ≥ 1 or three of them, e.g. 5 or [5, 5, 5]"
    };
    let one = |x: &toml::Value| match x.as_integer() {
        Some(k) if (1..=1000).contains(&k) => Some(k as usize),
        _ => None,
    };
    let k: Vec<Option<usize>> = match v {
        toml::Value::Array(a) if a.len() == nd => a.iter().map(one).collect(),
        toml::Value::Array(_) => vec![None],
        x => vec![one(x); nd],
    };
    if k.iter().any(|x| x.is_none()) {
        return Err(cx.bad("packing.tile", v, allowed));
    }
    if rp.file.is_none() {
        return Err(cx.bad(
            "packing.tile",
            v,
            "only with `packing.file`: compact a small packing in one run, then tile its \
             `packing-final.csv` in the next",
        ));
    }
    let mut out = [1usize; 3];
    for (a, x) in k.into_iter().enumerate() {
        out[a] = x.unwrap_or(1);
    }
    Ok(out)
}

/// The particles of `[packing]` and the 2D monolayer thickness (m) if given. `base` resolves a
/// relative `file`; `first_stress` (Pa), the first stage's stress, is the default compaction
/// pressure; `max_stress` (Pa) bounds the compaction pressure.
#[allow(clippy::too_many_arguments)]
pub(crate) fn parse(
    cx: &Ctx,
    rp: &RawPacking,
    dim: Dim,
    seed: u64,
    base: &Path,
    mu_contact: f64,
    first_stress: Option<f64>,
    max_stress: f64,
) -> Result<(PackingSource, Option<f64>), ScenarioError> {
    let thickness = match &rp.thickness {
        Some(q) => {
            if dim == Dim::Three {
                return Err(cx.bad("packing.thickness", show(q), "only for 2D monolayers"));
            }
            Some(cx.positive("packing.thickness", q, Kind::Length)?)
        }
        None => None,
    };
    let packing = if let Some(f) = &rp.file {
        file_source(cx, rp, base, f)?
    } else {
        let count = rp.count.ok_or_else(|| {
            cx.bad(
                "packing.count",
                "(missing)",
                "a number of spheres ≥ 2, or `packing.file`",
            )
        })?;
        if !(2..=50_000_000).contains(&count) {
            return Err(cx.bad("packing.count", count, "a number of spheres in [2, 5e7]"));
        }
        let grading = match &rp.grading {
            Some(v) => {
                for (k, given) in [
                    ("radii", rp.radii.is_some()),
                    ("fractions", rp.fractions.is_some()),
                ] {
                    if given {
                        return Err(cx.bad(
                            &format!("packing.{k}"),
                            "(given)",
                            "not with `packing.grading` (the curve gives the sizes)",
                        ));
                    }
                }
                Some(grading(cx, v)?)
            }
            None => None,
        };
        let (radii, fractions) = if grading.is_some() {
            (Vec::new(), Vec::new())
        } else {
            discrete_sizes(cx, rp)?
        };
        let (lo_init, hi) = if dim == Dim::Two {
            (0.45, 0.95)
        } else {
            (0.62, 0.97)
        };
        let init = cx.range("packing.initial_porosity", rp.initial_porosity.unwrap_or(if dim == Dim::Two { 0.55 } else { 0.7 }), lo_init, hi,
            &format!("a loose-gas porosity in [{lo_init}, {hi}] (random sequential addition jams below {lo_init})"))?;
        // Densest packings: 1 − π/(2√3) = 0.0931 for equal discs on a plane, 1 − π/(3√2) = 0.2595
        // for equal spheres; mixtures can go lower, so their floor is looser.
        let floor = match (dim, radii.len().max(2 * grading.is_some() as usize)) {
            (Dim::Two, 1) => 0.0931,
            (Dim::Two, _) => 0.05,
            (Dim::Three, 1) => 0.2595,
            (Dim::Three, _) => 0.2,
        };
        let (target, limits) = density_target(cx, rp, floor, init)?;
        let cf = cx.range(
            "packing.compaction_friction",
            rp.compaction_friction.unwrap_or(mu_contact),
            0.0,
            10.0,
            "a friction coefficient ≥ 0",
        )?;
        let cp = match &rp.compaction_pressure {
            Some(q) => cx.stress("packing.compaction_pressure", q, max_stress)?,
            None => first_stress.unwrap_or(100e3),
        };
        PackingSource::Generate {
            spec: PackingSpec {
                dim,
                count: count as usize,
                radii,
                fractions,
                grading,
                initial_porosity: init,
                seed,
                thickness,
            },
            target,
            limits,
            compaction_friction: cf,
            compaction_pressure: cp,
        }
    };
    Ok((packing, thickness))
}

/// An imported packing, `packing.file` resolved against `base`: none of the keys of a generated
/// one may be given with it, and the file must exist.
fn file_source(
    cx: &Ctx,
    rp: &RawPacking,
    base: &Path,
    f: &str,
) -> Result<PackingSource, ScenarioError> {
    for (k, given) in [
        ("count", rp.count.is_some()),
        ("radii", rp.radii.is_some()),
        ("fractions", rp.fractions.is_some()),
        ("target_porosity", rp.target_porosity.is_some()),
        ("grading", rp.grading.is_some()),
        ("target_void_ratio", rp.target_void_ratio.is_some()),
        ("relative_density", rp.relative_density.is_some()),
    ] {
        if given {
            return Err(cx.bad(
                &format!("packing.{k}"),
                "(given)",
                "not with `packing.file` (an imported packing is used as it is)",
            ));
        }
    }
    let path = base.join(f);
    if let Err(e) = std::fs::metadata(&path) {
        return Err(ScenarioError::MissingFile {
            file: cx.file.into(),
            key: "packing.file".into(),
            path: path.display().to_string(),
            msg: e.to_string(),
        });
    }
    Ok(PackingSource::File(path))
}

/// The density a generated packing is compacted to (`target_porosity`, `target_void_ratio` or
/// `relative_density`, one at most) and the void-ratio limits that define the relative density;
/// a porosity must lie between `floor`, the densest packing of the sizes, and `init`, the
/// loose gas's.
#[allow(clippy::type_complexity)]
fn density_target(
    cx: &Ctx,
    rp: &RawPacking,
    floor: f64,
    init: f64,
) -> Result<(Option<Density>, Option<VoidRatioLimits>), ScenarioError> {
    let porosity = |key: &str, n: f64, given: &str| {
        if n > floor && n < init {
            Ok(n)
        } else {
            Err(cx.bad(
                key,
                given,
                &format!(
                    "a density reachable by compaction: porosity above {floor} (densest \
                     packing of these sizes) and below the initial {init}, void ratio from \
                     {:.4} to {:.4}",
                    floor / (1.0 - floor),
                    init / (1.0 - init)
                ),
            ))
        }
    };
    let given = [
        ("packing.target_porosity", rp.target_porosity.is_some()),
        ("packing.target_void_ratio", rp.target_void_ratio.is_some()),
        ("packing.relative_density", rp.relative_density.is_some()),
    ];
    if given.iter().filter(|g| g.1).count() > 1 {
        let keys: Vec<&str> = given.iter().filter(|g| g.1).map(|g| g.0).collect();
        return Err(cx.bad(
            keys[1],
            "(given)",
            &format!("one density target only, not with `{}`", keys[0]),
        ));
    }
    let limits = match rp.void_ratio_limits {
        Some(l) => {
            let ok = |x: f64| x.is_finite() && x > 0.0 && x < 10.0;
            if !(ok(l.e_min) && ok(l.e_max) && l.e_min < l.e_max) {
                return Err(cx.bad(
                    "packing.void_ratio_limits",
                    format!("{{ e_min = {}, e_max = {} }}", l.e_min, l.e_max),
                    "void ratios 0 < e_min < e_max < 10",
                ));
            }
            Some(VoidRatioLimits {
                e_min: l.e_min,
                e_max: l.e_max,
                simulated: false,
            })
        }
        None => None,
    };
    let target = if let Some(t) = rp.target_porosity {
        Some(Density::Porosity(porosity(
            "packing.target_porosity",
            t,
            &t.to_string(),
        )?))
    } else if let Some(e) = rp.target_void_ratio {
        if !(e > 0.0 && e.is_finite()) {
            return Err(cx.bad("packing.target_void_ratio", e, "a void ratio > 0"));
        }
        Some(Density::Porosity(porosity(
            "packing.target_void_ratio",
            e / (1.0 + e),
            &e.to_string(),
        )?))
    } else if let Some(q) = &rp.relative_density {
        let dr = cx.q("packing.relative_density", q, Kind::Ratio)?;
        if !(0.0..=1.0).contains(&dr) {
            return Err(cx.bad(
                "packing.relative_density",
                show(q),
                "a relative density from \"0 %\" (loosest) to \"100 %\" (densest)",
            ));
        }
        if let Some(l) = limits {
            let e = l.void_ratio(dr);
            porosity("packing.relative_density", e / (1.0 + e), &show(q))?;
        }
        Some(Density::Relative(dr))
    } else {
        None
    };
    Ok((target, limits))
}

/// `packing.radii` and `packing.fractions`: one to three radii within [`MAX_RADIUS_RATIO`] and
/// their number fractions.
fn discrete_sizes(cx: &Ctx, rp: &RawPacking) -> Result<(Vec<f64>, Vec<f64>), ScenarioError> {
    let radii_q = rp.radii.as_ref().ok_or_else(|| {
        cx.bad(
            "packing.radii",
            "(missing)",
            "one to three radii, e.g. [\"0.5 mm\", \"0.75 mm\"]",
        )
    })?;
    if radii_q.is_empty() || radii_q.len() > 3 {
        return Err(cx.bad(
            "packing.radii",
            format!("({} values)", radii_q.len()),
            "one to three radii",
        ));
    }
    let mut radii = Vec::new();
    for (i, q) in radii_q.iter().enumerate() {
        radii.push(cx.positive(&format!("packing.radii[{i}]"), q, Kind::Length)?);
    }
    let (lo, hi) = radii
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &r| (a.min(r), b.max(r)));
    if hi > MAX_RADIUS_RATIO * lo {
        return Err(cx.bad(
            "packing.radii",
            format!("(largest / smallest = {})", (hi / lo * 1e3).round() / 1e3),
            &format!(
                "radii within a ratio of {MAX_RADIUS_RATIO}: the time step follows the \
                 smallest sphere and the neighbour search the largest"
            ),
        ));
    }
    let fractions = match &rp.fractions {
        Some(f) => f.clone(),
        None if radii.len() == 1 => vec![1.0],
        None => {
            return Err(cx.bad(
                "packing.fractions",
                "(missing)",
                "number fractions, one per radius, summing to 1",
            ))
        }
    };
    if fractions.len() != radii.len() {
        return Err(cx.bad(
            "packing.fractions",
            format!("({} values)", fractions.len()),
            &format!("one number fraction per radius ({})", radii.len()),
        ));
    }
    for (i, f) in fractions.iter().enumerate() {
        cx.range(
            &format!("packing.fractions[{i}]"),
            *f,
            0.0,
            1.0,
            "a number fraction in [0, 1]",
        )?;
    }
    let sum: f64 = fractions.iter().sum();
    if (sum - 1.0).abs() > 1e-6 {
        return Err(cx.bad(
            "packing.fractions",
            format!("{fractions:?} (sum {sum})"),
            "number fractions summing to 1",
        ));
    }
    Ok((radii, fractions))
}
