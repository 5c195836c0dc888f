//! `cyclic`: cycles of ± an amplitude along a deviatoric direction, drained at constant p or
//! undrained at constant volume, reversing at a strain or at a stress, until a number of cycles
//! or a liquefaction criterion.

use super::keys::{max_shear, quantity};
use super::{Chain, Keys, Parsed, TypeDef};
use crate::units::{show, Kind};
use crate::ScenarioError;
use conbal_core::program::{Cyclic, CyclicAmplitude, StageKind};

pub(super) const TYPE: TypeDef = TypeDef {
    name: "cyclic",
    keys: &[
        "direction",
        "amplitude",
        "stress_amplitude",
        "cyclic_stress_ratio",
        "mean_stress_ratio",
        "cycles",
        "mean_stress",
        "drainage",
        "until",
        "kinematics",
        "max_steps",
    ],
    parse,
};

fn parse(s: &Keys, ch: &mut Chain) -> Parsed {
    let simple = s.simple()?;
    let undrained = s.drainage()?;
    // Undrained stages hold the volume, not p: only the rate needs a stress scale.
    let p = match (undrained, ch.p_current.or(ch.p_scale)) {
        (true, Some(scale)) if s.value("mean_stress").is_none() => scale,
        _ => ch.mean(s)?,
    };
    let cycles = s
        .int("cycles", "a number of cycles ≥ 1")?
        .ok_or_else(|| s.bad("cycles", "(missing)", "a number of cycles ≥ 1"))?;
    if !(1..=1_000_000).contains(&cycles) {
        return Err(s.bad("cycles", cycles, "a number of cycles in [1, 1e6]"));
    }
    let (until_ru, mut until_double_amplitude) = cyclic_until(s)?;
    let amplitude = cyclic_amplitude(s, ch.max_stress)?;
    if !matches!(amplitude, CyclicAmplitude::Strain(_)) {
        // A stress that can no longer be reached (liquefaction) must not cycle forever.
        until_double_amplitude.get_or_insert(DEFAULT_DOUBLE_AMPLITUDE);
    }
    Ok((
        StageKind::Cyclic(Cyclic {
            direction: max_shear(s.direction("compression", ch.dim)?, ch.dim),
            mean_stress: p,
            undrained,
            until_ru,
            until_double_amplitude,
            amplitude,
            cycles: cycles as u32,
            rate: 0.0,
            simple,
        }),
        p,
    ))
}

/// The double-amplitude strain that ends a stress-controlled cyclic stage when its `until` does
/// not say: 20 %, far beyond the 5 % that defines liquefaction in laboratory practice.
pub const DEFAULT_DOUBLE_AMPLITUDE: f64 = 0.2;

/// What ends a cyclic stage besides its cycles: `until = { pore_pressure_ratio = R,
/// double_amplitude_strain = "5 %" }`, either or both.
fn cyclic_until(s: &Keys) -> Result<(Option<f64>, Option<f64>), ScenarioError> {
    let allowed = "a table with pore_pressure_ratio = R (R in (0, 1]) and/or \
                   double_amplitude_strain = a strain, e.g. \"5 %\"";
    let t = match s.value("until") {
        None => return Ok((None, None)),
        Some(toml::Value::Table(t)) => t,
        Some(v) => return Err(s.bad("until", v, allowed)),
    };
    let (mut ru, mut da) = (None, None);
    for (k, v) in t {
        match (k.as_str(), v) {
            ("pore_pressure_ratio", toml::Value::Float(r)) if *r > 0.0 && *r <= 1.0 => {
                ru = Some(*r)
            }
            ("pore_pressure_ratio", toml::Value::Integer(1)) => ru = Some(1.0),
            ("pore_pressure_ratio", v) => {
                return Err(s.bad(
                    "until.pore_pressure_ratio",
                    v,
                    "a pore pressure ratio in (0, 1]",
                ))
            }
            ("double_amplitude_strain", v) => {
                let key = s.key("until.double_amplitude_strain");
                let q = quantity(s.cx, &key, v)?;
                let x = s.cx.q(&key, &q, Kind::Ratio)?;
                if !(x > 0.0 && x <= 1.0) {
                    return Err(s.bad(
                        "until.double_amplitude_strain",
                        show(&q),
                        "a strain in (0, 1], e.g. \"5 %\"",
                    ));
                }
                da = Some(x);
            }
            (k, _) => return Err(s.bad("until", format!("{{ {k} = ... }}"), allowed)),
        }
    }
    Ok((ru, da))
}

/// A cyclic stage's reversal: exactly one of `amplitude` (a strain), `stress_amplitude` (a
/// stress) and `cyclic_stress_ratio` (τa / p0).
fn cyclic_amplitude(s: &Keys, max_stress: f64) -> Result<CyclicAmplitude, ScenarioError> {
    let keys = [
        "amplitude",
        "stress_amplitude",
        "cyclic_stress_ratio",
        "mean_stress_ratio",
    ];
    let given: Vec<&str> = keys
        .iter()
        .copied()
        .filter(|k| s.value(k).is_some())
        .collect();
    let allowed = "exactly one of amplitude (a strain), stress_amplitude (a stress), \
                   cyclic_stress_ratio (τa / σ22 at the stage start) and mean_stress_ratio \
                   (τa / p at the stage start)";
    let ratio = |k: &str| -> Result<f64, ScenarioError> {
        let r = s.float(k, "a number in (0, 2]")?.expect("present");
        if !(r > 0.0 && r <= 2.0) {
            return Err(s.bad(k, r, "a number in (0, 2]"));
        }
        Ok(r)
    };
    match given.as_slice() {
        [] => Err(s.bad("amplitude", "(missing)", allowed)),
        ["amplitude"] => {
            let q = s.quantity("amplitude")?.expect("present");
            let v = s.cx.q(&s.key("amplitude"), &q, Kind::Ratio)?;
            if !(v > 0.0 && v < 1.0) {
                return Err(s.bad("amplitude", show(&q), "a strain in (0, 1)"));
            }
            Ok(CyclicAmplitude::Strain(v))
        }
        ["stress_amplitude"] => {
            let q = s.quantity("stress_amplitude")?.expect("present");
            let v = s.cx.stress(&s.key("stress_amplitude"), &q, max_stress)?;
            Ok(CyclicAmplitude::Stress(v))
        }
        ["cyclic_stress_ratio"] => {
            let r = ratio("cyclic_stress_ratio")?;
            // The laboratory's ratio: over σ′v0 = σ22 in simple shear (x2 vertical), over the
            // lateral σ′3c = σ22 in cyclic triaxial or biaxial tests.
            match s.value("direction") {
                None => {}
                Some(toml::Value::String(d))
                    if ["shear", "compression", "extension"].contains(&d.as_str()) => {}
                Some(v) => {
                    return Err(s.bad(
                        "cyclic_stress_ratio",
                        format!("{r} with direction = {v}"),
                        "a direction \"shear\" (τ / σ′v0, σ′v0 = σ22) or \"compression\" / \
                         \"extension\" (σd / 2σ′3c, σ′3c = σ22); for another direction give \
                         mean_stress_ratio (τa / p0) or stress_amplitude",
                    ))
                }
            }
            Ok(CyclicAmplitude::StressRatio {
                ratio: r,
                normal: 1,
            })
        }
        ["mean_stress_ratio"] => Ok(CyclicAmplitude::MeanStressRatio(ratio(
            "mean_stress_ratio",
        )?)),
        more => Err(s.bad(more[1], "(given with ".to_string() + more[0] + ")", allowed)),
    }
}
