//! `strain`: a strain path, the listed components driven by their increments, the others held
//! or servo-controlled to stress targets.

use super::keys::quantity;
use super::{Chain, Keys, Parsed, TypeDef};
use crate::units::{show, Kind, Quantity};
use crate::ScenarioError;
use conbal_core::math::Dim;
use conbal_core::program::{StageKind, StrainPath};

pub(super) const TYPE: TypeDef = TypeDef {
    name: "strain",
    keys: &["increments", "stress", "max_steps"],
    parse,
};

fn parse(s: &Keys, ch: &mut Chain) -> Parsed {
    let (increments, stress) = strain_path(s, ch.dim, ch.max_stress)?;
    Ok((
        StageKind::Strain(StrainPath {
            increments,
            stress,
            rate: 0.0,
        }),
        ch.p_current.unwrap_or(100e3),
    ))
}

/// The `increments` and `stress` tables of a `strain` stage.
#[allow(clippy::type_complexity)]
fn strain_path(
    s: &Keys,
    dim: Dim,
    max_stress: f64,
) -> Result<([f64; 6], [Option<f64>; 6]), ScenarioError> {
    let cx = s.cx;
    let incs = match s.value("increments") {
        Some(toml::Value::Table(t)) => t,
        None => {
            return Err(s.bad(
                "increments",
                "(missing)",
                "a table of strain increments, e.g. { e11 = 0.001 }",
            ))
        }
        Some(v) => {
            return Err(s.bad(
                "increments",
                v,
                "a table of strain increments, e.g. { e11 = 0.001 }",
            ))
        }
    };
    let mut inc = [0.0; 6];
    for (k, v) in incs {
        let key = format!("increments.{k}");
        let q = quantity(cx, &s.key(&key), v)?;
        let i = ["e11", "e22", "e33", "e12", "e13", "e23"]
            .iter()
            .position(|n| n == k)
            .ok_or_else(|| s.bad(&key, show(&q), "a component e11, e22, e33, e12, e13 or e23"))?;
        if !dim.has_component(i) {
            return Err(s.bad(
                &key,
                show(&q),
                "in-plane components only in 2D (e11, e22, e12)",
            ));
        }
        let x = cx.q(&s.key(&key), &q, Kind::Ratio)?;
        if x.abs() >= 1.0 {
            return Err(s.bad(&key, show(&q), "a strain increment of magnitude < 1"));
        }
        inc[i] = x;
    }
    let mut stress = [None; 6];
    match s.value("stress") {
        None => {}
        Some(toml::Value::Table(t)) => {
            for (k, v) in t {
                let key = format!("stress.{k}");
                let i = ["s11", "s22", "s33", "s12", "s13", "s23"]
                    .iter()
                    .position(|n| n == k)
                    .ok_or_else(|| s.bad(&key, v, "a component s11, s22, s33, s12, s13 or s23"))?;
                if inc[i] != 0.0 {
                    return Err(s.bad(&key, v, "a component without a strain increment"));
                }
                let q = match v {
                    toml::Value::String(t) => Quantity::Text(t.clone()),
                    _ => Quantity::Num(f64::NAN),
                };
                let v = cx.q(&s.key(&key), &q, Kind::Pressure)?;
                if v.abs() > max_stress {
                    return Err(s.bad(
                        &key,
                        v,
                        &format!("a stress of magnitude up to 1 % of the grain's shear modulus ({max_stress:.4e} Pa)"),
                    ));
                }
                stress[i] = Some(v);
            }
        }
        Some(v) => {
            return Err(s.bad(
                "stress",
                v,
                "a table of stress targets, e.g. { s22 = \"100 kPa\" }",
            ))
        }
    }
    if inc.iter().all(|x| *x == 0.0) {
        return Err(s.bad(
            "increments",
            "(all zero)",
            "at least one non-zero strain increment",
        ));
    }
    Ok((inc, stress))
}
