//! `anisotropic`: each normal stress servo-controlled to its own target, every shear stress to
//! zero, ending in equilibrium.

use super::keys::quantity;
use super::{Chain, Keys, Parsed, TypeDef};
use crate::ScenarioError;
use conbal_core::math::Dim;
use conbal_core::program::{Anisotropic, StageKind};

pub(super) const TYPE: TypeDef = TypeDef {
    name: "anisotropic",
    keys: &["stress", "max_steps", "stress_tolerance", "unbalanced"],
    parse,
};

fn parse(s: &Keys, ch: &mut Chain) -> Parsed {
    let stresses = principal_stresses(s, ch.dim, ch.max_stress)?;
    let p = stresses[..ch.dim.n()].iter().sum::<f64>() / ch.dim.n() as f64;
    ch.p_current = Some(p);
    ch.p_scale = Some(p);
    Ok((StageKind::Anisotropic(Anisotropic { stresses }), p))
}

/// The `stress` table of an `anisotropic` stage: every normal component of `dim`
/// (`{ s11 = "200 kPa", s22 = "100 kPa", s33 = "100 kPa" }`), each a compressive stress.
fn principal_stresses(s: &Keys, dim: Dim, max_stress: f64) -> Result<[f64; 3], ScenarioError> {
    let names: &[&str] = match dim {
        Dim::Two => &["s11", "s22"],
        Dim::Three => &["s11", "s22", "s33"],
    };
    let allowed = format!(
        "a table of the principal stresses {} along the cell's axes, e.g. {{ {} }}",
        names.join(", "),
        names
            .iter()
            .map(|n| format!("{n} = \"100 kPa\""))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let t = match s.value("stress") {
        Some(toml::Value::Table(t)) => t,
        None => return Err(s.bad("stress", "(missing)", &allowed)),
        Some(v) => return Err(s.bad("stress", v, &allowed)),
    };
    for k in t.keys() {
        if !names.contains(&k.as_str()) {
            return Err(s.bad(&format!("stress.{k}"), &t[k], &allowed));
        }
    }
    let mut out = [0.0; 3];
    for (a, n) in names.iter().enumerate() {
        let key = format!("stress.{n}");
        let v = t
            .get(*n)
            .ok_or_else(|| s.bad(&key, "(missing)", &allowed))?;
        out[a] =
            s.cx.stress(&s.key(&key), &quantity(s.cx, &s.key(&key), v)?, max_stress)?;
    }
    Ok(out)
}
