//! `[contact]`: the contact law and its parameters; a parameter the chosen law does not use is an
//! error.

use super::RawContact;
use crate::ctx::Ctx;
use crate::units::Kind;
use crate::ScenarioError;
use conbal_core::law::mindlin_deresiewicz::{cells_allowed, MdLaw};
use conbal_core::law::rolling::{ROLLING_STIFFNESS, TWISTING_STIFFNESS};
use conbal_core::law::{
    hertz_mindlin, LawName, LawSpec, NormalModel, Resistance, SpringLaw, TangentialModel,
};
use conbal_core::material::Material;

/// The contact law of `[contact]` for `material`, with friction `mu_contact`; rolling and
/// twisting resistance need particles that rotate (`rotation`).
pub(crate) fn parse(
    cx: &Ctx,
    rc: &RawContact,
    material: &Material,
    mu_contact: f64,
    rotation: bool,
) -> Result<LawSpec, ScenarioError> {
    let law = parse_law(cx, rc, material, mu_contact)?;
    let r = resistance(
        cx,
        "contact.",
        &RawResistance {
            rolling: rc.rolling_resistance,
            rolling_stiffness: rc.rolling_stiffness,
            rolling_damping: rc.rolling_damping,
            twisting: rc.twisting_resistance,
            twisting_stiffness: rc.twisting_stiffness,
        },
    )?;
    if let (Some(_), false) = (r, rotation) {
        let key = if rc.rolling_resistance.is_some() {
            "contact.rolling_resistance"
        } else {
            "contact.twisting_resistance"
        };
        return Err(cx.bad(
            key,
            "(given)",
            "only with `dynamics.rotation = true`: rolling and twisting resistance act on the \
             spheres' rotations",
        ));
    }
    Ok(law.with_resistance(r))
}

/// The keys of the rolling slot as written (`[contact]` or a laboratory file).
pub(crate) struct RawResistance {
    pub(crate) rolling: Option<f64>,
    pub(crate) rolling_stiffness: Option<f64>,
    pub(crate) rolling_damping: Option<f64>,
    pub(crate) twisting: Option<f64>,
    pub(crate) twisting_stiffness: Option<f64>,
}

/// The rolling slot of `raw` (`prefix` is the keys' table in messages): `None` when neither
/// `rolling_resistance` nor `twisting_resistance` is given (or both are zero); a stiffness or
/// damping key without its resistance is an error.
pub(crate) fn resistance(
    cx: &Ctx,
    prefix: &str,
    raw: &RawResistance,
) -> Result<Option<Resistance>, ScenarioError> {
    let key = |k: &str| format!("{prefix}{k}");
    let coefficient = |k: &str, v: Option<f64>| -> Result<f64, ScenarioError> {
        match v {
            None => Ok(0.0),
            Some(v) => cx.range(
                &key(k),
                v,
                0.0,
                10.0,
                "a resistance coefficient in [0, 10] (sands: μr ≈ 0.05–0.5)",
            ),
        }
    };
    let rolling = coefficient("rolling_resistance", raw.rolling)?;
    let twisting = coefficient("twisting_resistance", raw.twisting)?;
    let factor = |k: &str, v: Option<f64>, default: f64| -> Result<f64, ScenarioError> {
        match v {
            None => Ok(default),
            Some(v) => cx.range(
                &key(k),
                v,
                1e-6,
                1e3,
                &format!("a positive stiffness factor (default {default})"),
            ),
        }
    };
    let r = Resistance {
        rolling,
        rolling_stiffness: factor(
            "rolling_stiffness",
            raw.rolling_stiffness,
            ROLLING_STIFFNESS,
        )?,
        rolling_damping: match raw.rolling_damping {
            None => 0.0,
            Some(v) => cx.range(
                &key("rolling_damping"),
                v,
                0.0,
                1.0,
                "a fraction of critical damping in [0, 1]",
            )?,
        },
        twisting,
        twisting_stiffness: factor(
            "twisting_stiffness",
            raw.twisting_stiffness,
            TWISTING_STIFFNESS,
        )?,
    };
    for (k, given, needs) in [
        (
            "rolling_stiffness",
            raw.rolling_stiffness.is_some(),
            rolling,
        ),
        ("rolling_damping", raw.rolling_damping.is_some(), rolling),
        (
            "twisting_stiffness",
            raw.twisting_stiffness.is_some(),
            twisting,
        ),
    ] {
        if given && needs == 0.0 {
            let base = if k.starts_with("rolling") {
                "rolling_resistance"
            } else {
                "twisting_resistance"
            };
            return Err(cx.bad(
                &key(k),
                "(given)",
                &format!("only with a positive `{prefix}{base}`"),
            ));
        }
    }
    Ok(r.is_on().then_some(r))
}

/// The law of `[contact]` without its rolling slot.
fn parse_law(
    cx: &Ctx,
    rc: &RawContact,
    material: &Material,
    mu_contact: f64,
) -> Result<LawSpec, ScenarioError> {
    let damping = cx.range(
        "contact.viscous_damping",
        rc.viscous_damping.unwrap_or(0.0),
        0.0,
        1.0,
        "a fraction of critical damping in [0, 1]",
    )?;
    let law_name = LawName::parse(&rc.law).ok_or_else(|| {
        cx.bad(
            "contact.law",
            format!("{:?}", rc.law),
            &format!("one of {}", LawName::ALL.join(", ")),
        )
    })?;
    let law = match law_name {
        LawName::HertzMindlin => LawSpec::Spring(hertz_mindlin(material, mu_contact, damping)),
        LawName::MindlinDeresiewicz => LawSpec::Md(md_law(
            cx,
            "contact.",
            MdLaw::new(material.e_star(), material.g_star(), mu_contact, damping),
            rc.cells,
            rc.sliding_pairs,
        )?),
        LawName::Linear => {
            let kn = rc.normal_stiffness.as_ref().ok_or_else(|| {
                cx.bad(
                    "contact.normal_stiffness",
                    "(missing)",
                    "a stiffness for the linear law, e.g. \"1e6 N/m\"",
                )
            })?;
            let kt = rc.tangential_stiffness.as_ref().ok_or_else(|| {
                cx.bad(
                    "contact.tangential_stiffness",
                    "(missing)",
                    "a stiffness for the linear law, e.g. \"1e6 N/m\"",
                )
            })?;
            LawSpec::Spring(SpringLaw {
                normal: NormalModel::Linear {
                    stiffness: cx.positive("contact.normal_stiffness", kn, Kind::Stiffness)?,
                },
                tangential: TangentialModel::Linear {
                    stiffness: cx.positive("contact.tangential_stiffness", kt, Kind::Stiffness)?,
                },
                friction: mu_contact,
                viscous_damping: damping,
            })
        }
        LawName::LinearPressure => {
            let kn = rc.normal_stiffness.as_ref().ok_or_else(|| {
                cx.bad(
                    "contact.normal_stiffness",
                    "(missing)",
                    "the stiffness at the reference force, e.g. \"1e6 N/m\"",
                )
            })?;
            let fr = rc.reference_force.as_ref().ok_or_else(|| {
                cx.bad(
                    "contact.reference_force",
                    "(missing)",
                    "a reference force, e.g. \"0.1 N\"",
                )
            })?;
            let ratio = rc.stiffness_ratio.unwrap_or(1.0);
            cx.range(
                "contact.stiffness_ratio",
                ratio,
                1e-6,
                100.0,
                "k_t / k_n, a positive ratio",
            )?;
            LawSpec::Spring(SpringLaw {
                normal: NormalModel::LinearPressure {
                    stiffness: cx.positive("contact.normal_stiffness", kn, Kind::Stiffness)?,
                    reference_force: cx.positive("contact.reference_force", fr, Kind::Force)?,
                },
                tangential: TangentialModel::ScaledNormal { ratio },
                friction: mu_contact,
                viscous_damping: damping,
            })
        }
    };
    for (key, present) in [
        (
            "contact.normal_stiffness",
            rc.normal_stiffness.is_some()
                && matches!(
                    law_name,
                    LawName::HertzMindlin | LawName::MindlinDeresiewicz
                ),
        ),
        (
            "contact.cells",
            rc.cells.is_some() && law_name != LawName::MindlinDeresiewicz,
        ),
        (
            "contact.sliding_pairs",
            rc.sliding_pairs.is_some() && law_name != LawName::MindlinDeresiewicz,
        ),
        (
            "contact.tangential_stiffness",
            rc.tangential_stiffness.is_some() && law_name != LawName::Linear,
        ),
        (
            "contact.reference_force",
            rc.reference_force.is_some() && law_name != LawName::LinearPressure,
        ),
    ] {
        if present {
            return Err(cx.bad(
                key,
                "(given)",
                &format!("not used by law {:?}; remove it", rc.law),
            ));
        }
    }

    Ok(law)
}

/// The `mindlin-deresiewicz` law `l` with its grid options: `cells` (even, in [4, 1024]) and
/// `sliding_pairs`; `prefix` is the keys' table in messages (`"contact."`, or `""` in a
/// laboratory file).
pub(crate) fn md_law(
    cx: &Ctx,
    prefix: &str,
    mut l: MdLaw,
    cells: Option<i64>,
    sliding_pairs: Option<bool>,
) -> Result<MdLaw, ScenarioError> {
    if let Some(c) = cells {
        if !usize::try_from(c).is_ok_and(cells_allowed) {
            return Err(cx.bad(
                &format!("{prefix}cells"),
                c.to_string(),
                "an even number of cells in [4, 1024] (default 64)",
            ));
        }
        l.cells = c as usize;
    }
    if let Some(p) = sliding_pairs {
        l.sliding_pairs = p;
    }
    Ok(l)
}
