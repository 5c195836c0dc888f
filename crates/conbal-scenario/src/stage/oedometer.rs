//! `oedometer`: one-dimensional (K0) consolidation, the axial stress servo-controlled to
//! `stress` with no lateral strain; p then follows from the packing's K0.

use super::{Chain, Keys, Parsed, TypeDef};
use conbal_core::math::Dim;
use conbal_core::program::{Oedometer, StageKind};

pub(super) const TYPE: TypeDef = TypeDef {
    name: "oedometer",
    keys: &[
        "stress",
        "axis",
        "max_steps",
        "stress_tolerance",
        "unbalanced",
    ],
    parse,
};

fn parse(s: &Keys, ch: &mut Chain) -> Parsed {
    let stress = match s.quantity("stress")? {
        None => {
            return Err(s.bad(
                "stress",
                "(missing)",
                "a target axial stress, e.g. \"100 kPa\"",
            ))
        }
        Some(q) => s.cx.stress(&s.key("stress"), &q, ch.max_stress)?,
    };
    let axes = if ch.dim == Dim::Two {
        "1 or 2"
    } else {
        "1, 2 or 3"
    };
    let axis = match s.int("axis", axes)? {
        None => 1,
        Some(a) if a >= 1 && a <= ch.dim.n() as i64 => (a - 1) as usize,
        Some(a) => return Err(s.bad("axis", a, axes)),
    };
    ch.p_current = None;
    ch.p_scale = Some(stress);
    Ok((StageKind::Oedometer(Oedometer { stress, axis }), stress))
}
