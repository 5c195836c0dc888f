//! `dynamic-properties`: modulus reduction and damping, strain-controlled cycles at a list of
//! amplitudes, each on a copy of the state at the stage start.

use super::keys::{max_shear, quantity};
use super::{Chain, Keys, Parsed, TypeDef};
use crate::units::{show, Kind};
use crate::ScenarioError;
use conbal_core::program::dynamic::DynamicSpec;
use conbal_core::program::StageKind;

pub(super) const TYPE: TypeDef = TypeDef {
    name: "dynamic-properties",
    keys: &[
        "amplitudes",
        "cycles",
        "drainage",
        "direction",
        "kinematics",
        "mean_stress",
        "local_damping",
    ],
    parse,
};

/// Default cycles per amplitude of a dynamic-properties stage: 10, the N of Darendeli's
/// reference curves; by the tenth cycle the loop has settled (measured on 300 2D spheres with
/// `mindlin-deresiewicz` at γa = 1e-5: numerical damping 86 % of the loop in the 2nd cycle, 36 %
/// in the 6th, 6 % in the 10th).
pub const DEFAULT_DYNAMIC_CYCLES: u32 = 10;

/// Default amplitudes of a dynamic-properties stage: 13 values log-spaced from 1e-6 to 1e-2
/// (1e-4 % to 1 %), three per decade and a third.
pub fn default_amplitudes() -> Vec<f64> {
    (0..13).map(|k| 10f64.powf(-6.0 + k as f64 / 3.0)).collect()
}

fn parse(s: &Keys, ch: &mut Chain) -> Parsed {
    let simple = s.simple()?;
    let undrained = s.drainage()?;
    let p = ch.mean(s)?;
    let cycles = match s.int("cycles", "a number of cycles in [2, 1000]")? {
        None => DEFAULT_DYNAMIC_CYCLES,
        Some(c) if (2..=1000).contains(&c) => c as u32,
        Some(c) => return Err(s.bad("cycles", c, "a number of cycles in [2, 1000]")),
    };
    let local_damping = match s.float("local_damping", "a number in [0, 1)")? {
        None => None,
        Some(a) if (0.0..1.0).contains(&a) => Some(a),
        Some(a) => return Err(s.bad("local_damping", a, "a number in [0, 1)")),
    };
    Ok((
        StageKind::DynamicProperties(DynamicSpec {
            amplitudes: amplitudes(s)?,
            cycles,
            undrained,
            direction: max_shear(s.direction("shear", ch.dim)?, ch.dim),
            simple: simple || s.value("kinematics").is_none(),
            mean_stress: p,
            rate: 0.0,
            local_damping,
        }),
        p,
    ))
}

/// The `amplitudes` of a dynamic-properties stage: a list of strains (numbers or quantities),
/// increasing, in (0, 0.1].
fn amplitudes(s: &Keys) -> Result<Vec<f64>, ScenarioError> {
    let allowed = "a list of 2 to 100 increasing strain amplitudes in (0, 0.1], e.g. \
                   [1e-6, 1e-5, \"0.01 %\"]";
    let list = match s.value("amplitudes") {
        None => return Ok(default_amplitudes()),
        Some(toml::Value::Array(a)) => a,
        Some(v) => return Err(s.bad("amplitudes", v, allowed)),
    };
    if !(2..=100).contains(&list.len()) {
        return Err(s.bad("amplitudes", format!("{} values", list.len()), allowed));
    }
    let mut out: Vec<f64> = Vec::new();
    for (i, v) in list.iter().enumerate() {
        let key = s.key(&format!("amplitudes[{i}]"));
        let q = quantity(s.cx, &key, v)?;
        let x = s.cx.q(&key, &q, Kind::Ratio)?;
        if !(x > 0.0 && x <= 0.1) || out.last().is_some_and(|&l| x <= l) {
            return Err(s.cx.bad(&key, show(&q), allowed));
        }
        out.push(x);
    }
    Ok(out)
}
