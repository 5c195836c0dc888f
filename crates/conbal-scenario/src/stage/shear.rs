//! `shear`: shear at constant mean stress along a deviatoric direction by a strain increment,
//! pure or simple.

use super::{Chain, Keys, Parsed, TypeDef};
use conbal_core::program::{Shear, StageKind};

pub(super) const TYPE: TypeDef = TypeDef {
    name: "shear",
    keys: &[
        "direction",
        "strain",
        "mean_stress",
        "kinematics",
        "max_steps",
    ],
    parse,
};

fn parse(s: &Keys, ch: &mut Chain) -> Parsed {
    let simple = s.simple()?;
    let p = ch.mean(s)?;
    Ok((
        StageKind::Shear(Shear {
            direction: s.direction("compression", ch.dim)?,
            mean_stress: p,
            strain: s.strain("strain")?,
            rate: 0.0,
            simple,
        }),
        p,
    ))
}
