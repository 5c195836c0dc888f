//! `stiffness`: the tangent stiffness measured by ± strain probes on copies of the state.

use super::{Chain, Keys, Parsed, TypeDef};
use crate::units::{show, Kind};
use conbal_core::program::stiffness::StiffnessSpec;
use conbal_core::program::StageKind;

pub(super) const TYPE: TypeDef = TypeDef {
    name: "stiffness",
    keys: &["increment", "unbalanced", "max_steps"],
    parse,
};

fn parse(s: &Keys, ch: &mut Chain) -> Parsed {
    let increment = match s.quantity("increment")? {
        None => 1e-6,
        Some(q) => {
            let x = s.cx.q(&s.key("increment"), &q, Kind::Ratio)?;
            if !(1e-9..=1e-3).contains(&x) {
                return Err(s.bad("increment", show(&q), "a strain in [1e-9, 1e-3]"));
            }
            x
        }
    };
    Ok((
        StageKind::Stiffness(StiffnessSpec {
            increment,
            steps: 100,
            // Probes need a closer equilibrium than stage ends: 1e-4 unless given.
            unbalanced: s.unbalanced()?.unwrap_or(1e-4),
            max_relax: s.max_steps()?.unwrap_or(50_000),
        }),
        ch.p_current.unwrap_or(100e3),
    ))
}
