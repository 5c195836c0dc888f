//! `isotropic`: every normal stress servo-controlled to `stress`, the shear stresses to zero,
//! ending in equilibrium.

use super::{Chain, Keys, Parsed, TypeDef};
use crate::units::{Kind, Quantity};
use conbal_core::program::{Isotropic, StageKind};

pub(super) const TYPE: TypeDef = TypeDef {
    name: "isotropic",
    keys: &["stress", "max_steps", "stress_tolerance", "unbalanced"],
    parse,
};

fn parse(s: &Keys, ch: &mut Chain) -> Parsed {
    let stress = match s.value("stress") {
        None => return Err(s.bad("stress", "(missing)", "a target stress, e.g. \"132 kPa\"")),
        Some(toml::Value::String(t)) => {
            s.cx.stress(&s.key("stress"), &Quantity::Text(t.clone()), ch.max_stress)?
        }
        Some(v) => return Err(s.bad("stress", v, &Kind::Pressure.allowed())),
    };
    ch.p_current = Some(stress);
    ch.p_scale = Some(stress);
    Ok((StageKind::Isotropic(Isotropic { stress }), stress))
}
