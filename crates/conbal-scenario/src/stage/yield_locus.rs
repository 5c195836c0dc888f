//! `yield-locus`: Phillips' probing of the yield locus in a plane of deviatoric directions, with
//! optional prestraining, on copies of the state at the stage start.

use super::keys::{direction, quantity};
use super::{Chain, Keys, Parsed, TypeDef};
use crate::units::{show, Kind};
use conbal_core::program::locus::{self, LocusSpec, Prestrain};
use conbal_core::program::StageKind;

pub(super) const TYPE: TypeDef = TypeDef {
    name: "yield-locus",
    keys: &["probes", "increment", "plane", "prestrain", "mean_stress"],
    parse,
};

/// The probes, criterion, plane and prestrain of a `yield-locus` stage, at the mean stress the
/// stages before set or its own `mean_stress`.
fn parse(s: &Keys, ch: &mut Chain) -> Parsed {
    let dim = ch.dim;
    let p = ch.mean(s)?;
    let cx = s.cx;
    let probes = match s.int("probes", "a number of probes in [4, 360]")? {
        None => 16,
        Some(k) if (4..=360).contains(&k) => k as usize,
        Some(k) => return Err(s.bad("probes", k, "a number of probes in [4, 360]")),
    };
    let increment = match s.quantity("increment")? {
        None => 0.024e-2,
        Some(q) => {
            let v = cx.q(&s.key("increment"), &q, Kind::Ratio)?;
            if !(v > 0.0 && v < 0.1) {
                return Err(s.bad(
                    "increment",
                    show(&q),
                    "a yield strain increment in (0, 0.1), e.g. \"0.024 %\"",
                ));
            }
            v
        }
    };
    // The default plane: compression (triaxial in 3D) and shear γ12.
    let names: [toml::Value; 2] = ["compression".into(), "shear".into()];
    let plane_allowed = "two deviatoric directions, e.g. [\"compression\", \"shear\"]";
    let given = match s.value("plane") {
        None => names,
        Some(toml::Value::Array(v)) if v.len() == 2 => [v[0].clone(), v[1].clone()],
        Some(toml::Value::Array(v)) => {
            return Err(s.bad("plane", format!("{} directions", v.len()), plane_allowed))
        }
        Some(v) => return Err(s.bad("plane", v, plane_allowed)),
    };
    let d1 = direction(cx, &s.key("plane[1]"), &given[0], dim)?;
    let d2 = direction(cx, &s.key("plane[2]"), &given[1], dim)?;
    let plane = locus::plane(&d1, &d2, dim).ok_or_else(|| {
        s.bad(
            "plane",
            format!("[{}, {}]", given[0], given[1]),
            "two directions that are not parallel",
        )
    })?;
    let prestrain = match s.value("prestrain") {
        None => None,
        Some(toml::Value::Table(pr)) => {
            if let Some(k) = pr.keys().find(|k| *k != "direction" && *k != "levels") {
                return Err(s.bad(
                    &format!("prestrain.{k}"),
                    "(given)",
                    "`direction` and `levels` only",
                ));
            }
            let dk = "prestrain.direction";
            let dv = pr
                .get("direction")
                .ok_or_else(|| s.bad(dk, "(missing)", "a direction, e.g. \"compression\""))?;
            let d = direction(cx, &s.key(dk), dv, dim)?;
            let c = locus::plane_coords(&plane, &d, dim);
            if c[0].hypot(c[1]) < 1e-6 {
                return Err(s.bad(dk, dv, "a direction with a component in the probing plane"));
            }
            let lk = "prestrain.levels";
            let levels_allowed = "levels, e.g. [\"0.98 %\", \"2.33 %\"]";
            let qs = match pr.get("levels") {
                Some(toml::Value::Array(a)) => a,
                Some(v) => return Err(s.bad(lk, v, levels_allowed)),
                None => return Err(s.bad(lk, "(missing)", levels_allowed)),
            };
            if qs.is_empty() {
                return Err(s.bad(lk, "[]", "at least one prestrain level"));
            }
            let mut levels = Vec::new();
            for v in qs {
                let q = quantity(cx, &s.key(lk), v)?;
                let x = cx.q(&s.key(lk), &q, Kind::Ratio)?;
                let last = levels.last().copied().unwrap_or(0.0);
                if !(x > last && x < 1.0) {
                    return Err(s.bad(
                        lk,
                        show(&q),
                        "increasing strains in (0, 1), each above the one before",
                    ));
                }
                if x <= 2.0 * increment {
                    return Err(s.bad(
                        lk,
                        show(&q),
                        "a level above twice the increment (the unloading)",
                    ));
                }
                levels.push(x);
            }
            Some(Prestrain {
                direction: d,
                levels,
            })
        }
        Some(v) => {
            return Err(s.bad(
                "prestrain",
                v,
                "a table { direction = ..., levels = [...] }",
            ))
        }
    };
    Ok((
        StageKind::YieldLocus(LocusSpec {
            probes,
            increment,
            plane,
            mean_stress: p,
            rate: 0.0,
            prestrain,
        }),
        p,
    ))
}
