//! Files of the single-contact laboratory (`conbal contact PATH.toml`): the law, the two spheres
//! and the path of segments, validated with the same errors as scenarios.

use crate::units::{show, to_si, Kind, Quantity};
use crate::ScenarioError;
use conbal_core::lab::{Normal, Segment, Tangential};
use conbal_core::law::mindlin_deresiewicz::MdLaw;
use conbal_core::law::LawSpec;
use conbal_core::law::{LawName, NormalModel, PairConst, Resistance, SpringLaw, TangentialModel};
use serde::Deserialize;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    version: i64,
    law: String,
    friction: f64,
    cells: Option<i64>,
    sliding_pairs: Option<bool>,
    normal_stiffness: Option<Quantity>,
    tangential_stiffness: Option<Quantity>,
    reference_force: Option<Quantity>,
    stiffness_ratio: Option<f64>,
    rolling_resistance: Option<f64>,
    rolling_stiffness: Option<f64>,
    twisting_resistance: Option<f64>,
    twisting_stiffness: Option<f64>,
    sphere1: RawSphere,
    sphere2: Option<RawSphere>,
    #[serde(default)]
    segment: Vec<RawSegment>,
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
struct RawSphere {
    radius: Quantity,
    shear_modulus: Quantity,
    poisson_ratio: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSegment {
    increments: i64,
    normal: RawNormal,
    tangential: Option<RawTangential>,
    rolling: Option<RawRolling>,
    twisting: Option<RawTwisting>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRolling {
    rotation: [Quantity; 2],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTwisting {
    rotation: Quantity,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawNormal {
    force: Option<Quantity>,
    overlap: Option<Quantity>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTangential {
    force: Option<[Quantity; 2]>,
    displacement: Option<[Quantity; 2]>,
}

/// A validated laboratory file.
#[derive(Clone, Debug)]
pub struct ContactLab {
    /// The law.
    pub law: LawSpec,
    /// Pair constants (R*, m* unused).
    pub pair: PairConst,
    /// The path.
    pub segments: Vec<Segment>,
}

struct Cx<'a> {
    file: &'a str,
}

impl Cx<'_> {
    fn bad(&self, key: &str, value: impl Into<String>, allowed: &str) -> ScenarioError {
        ScenarioError::Invalid {
            file: self.file.to_string(),
            key: key.to_string(),
            value: value.into(),
            allowed: allowed.to_string(),
        }
    }
    fn si(&self, key: &str, q: &Quantity, kind: Kind) -> Result<f64, ScenarioError> {
        to_si(q, kind).map_err(|a| self.bad(key, show(q), &a))
    }
    fn positive(&self, key: &str, q: &Quantity, kind: Kind) -> Result<f64, ScenarioError> {
        let v = self.si(key, q, kind)?;
        if v > 0.0 && v.is_finite() {
            Ok(v)
        } else {
            Err(self.bad(
                key,
                show(q),
                &format!("a positive value: {}", kind.allowed()),
            ))
        }
    }
}

/// Parses and validates a laboratory file.
pub fn parse_contact(text: &str, file: &str) -> Result<ContactLab, ScenarioError> {
    let raw: Raw = toml::from_str(text).map_err(|e| ScenarioError::Syntax {
        file: file.to_string(),
        msg: crate::explain(&e.to_string()),
    })?;
    let cx = Cx { file };
    if raw.version != 1 {
        return Err(cx.bad("version", raw.version.to_string(), "1"));
    }
    if !(raw.friction >= 0.0 && raw.friction.is_finite()) {
        return Err(cx.bad(
            "friction",
            raw.friction.to_string(),
            "a friction coefficient ≥ 0",
        ));
    }
    let sphere = |name: &str, s: &RawSphere| -> Result<(f64, f64, f64), ScenarioError> {
        let r = cx.positive(&format!("{name}.radius"), &s.radius, Kind::Length)?;
        let g = cx.positive(
            &format!("{name}.shear_modulus"),
            &s.shear_modulus,
            Kind::Pressure,
        )?;
        let nu = s.poisson_ratio;
        if !(nu > -1.0 && nu < 0.5) {
            return Err(cx.bad(
                &format!("{name}.poisson_ratio"),
                nu.to_string(),
                "a Poisson's ratio in (−1, 0.5)",
            ));
        }
        Ok((r, g, nu))
    };
    let s1 = sphere("sphere1", &raw.sphere1)?;
    let s2 = match &raw.sphere2 {
        Some(s) => sphere("sphere2", s)?,
        None => s1,
    };
    // docs/physics.md: 1/E* = Σ (1−ν²)/E, 1/G* = Σ (2−ν)/G, E = 2G(1+ν), 1/R* = Σ 1/R.
    let e = |(_, g, nu): (f64, f64, f64)| 2.0 * g * (1.0 + nu);
    let e_star = 1.0 / ((1.0 - s1.2 * s1.2) / e(s1) + (1.0 - s2.2 * s2.2) / e(s2));
    let g_star = 1.0 / ((2.0 - s1.2) / s1.1 + (2.0 - s2.2) / s2.1);
    let pair = PairConst::new(s1.0, s2.0, 1.0, 1.0);
    let (law, resistance) = contact_law(&cx, &raw, e_star, g_star)?;
    let segments = segments(&cx, &raw, resistance)?;
    Ok(ContactLab {
        law,
        pair,
        segments,
    })
}

/// The law of a laboratory file, from the pair's E* and G* (Pa), with its rolling and twisting
/// resistance, which the segments' rotations need.
fn contact_law(
    cx: &Cx,
    raw: &Raw,
    e_star: f64,
    g_star: f64,
) -> Result<(LawSpec, Option<Resistance>), ScenarioError> {
    let file = cx.file;
    let mu = raw.friction;
    let name = LawName::parse(&raw.law).ok_or_else(|| {
        cx.bad(
            "law",
            format!("{:?}", raw.law),
            &format!("one of {}", LawName::ALL.join(", ")),
        )
    })?;
    let need = |key: &str, q: &Option<Quantity>, kind: Kind| -> Result<f64, ScenarioError> {
        match q {
            Some(q) => cx.positive(key, q, kind),
            None => Err(cx.bad(
                key,
                "(missing)",
                &format!("required by law {:?}: {}", raw.law, kind.allowed()),
            )),
        }
    };
    let law = match name {
        LawName::HertzMindlin => LawSpec::Spring(SpringLaw {
            normal: NormalModel::Hertz { e_star },
            tangential: TangentialModel::Mindlin { g_star },
            friction: mu,
            viscous_damping: 0.0,
        }),
        LawName::MindlinDeresiewicz => LawSpec::Md(crate::sections::law::md_law(
            &crate::ctx::Ctx { file },
            "",
            MdLaw::new(e_star, g_star, mu, 0.0),
            raw.cells,
            raw.sliding_pairs,
        )?),
        LawName::Linear => LawSpec::Spring(SpringLaw {
            normal: NormalModel::Linear {
                stiffness: need("normal_stiffness", &raw.normal_stiffness, Kind::Stiffness)?,
            },
            tangential: TangentialModel::Linear {
                stiffness: need(
                    "tangential_stiffness",
                    &raw.tangential_stiffness,
                    Kind::Stiffness,
                )?,
            },
            friction: mu,
            viscous_damping: 0.0,
        }),
        LawName::LinearPressure => LawSpec::Spring(SpringLaw {
            normal: NormalModel::LinearPressure {
                stiffness: need("normal_stiffness", &raw.normal_stiffness, Kind::Stiffness)?,
                reference_force: need("reference_force", &raw.reference_force, Kind::Force)?,
            },
            tangential: TangentialModel::ScaledNormal {
                ratio: raw.stiffness_ratio.unwrap_or(1.0),
            },
            friction: mu,
            viscous_damping: 0.0,
        }),
    };
    if raw.cells.is_some() && name != LawName::MindlinDeresiewicz {
        return Err(cx.bad(
            "cells",
            "(given)",
            &format!("not used by law {:?}; remove it", raw.law),
        ));
    }
    if raw.sliding_pairs.is_some() && name != LawName::MindlinDeresiewicz {
        return Err(cx.bad(
            "sliding_pairs",
            "(given)",
            &format!("not used by law {:?}; remove it", raw.law),
        ));
    }
    let ctx = crate::ctx::Ctx { file };
    let resistance = crate::sections::law::resistance(
        &ctx,
        "",
        &crate::sections::law::RawResistance {
            rolling: raw.rolling_resistance,
            rolling_stiffness: raw.rolling_stiffness,
            rolling_damping: None,
            twisting: raw.twisting_resistance,
            twisting_stiffness: raw.twisting_stiffness,
        },
    )?;
    Ok((law.with_resistance(resistance), resistance))
}

/// The `[[segment]]`s of a laboratory file: each one's increments, its normal and tangential
/// targets (the tangential one held from the segment before when not given) and its rolling and
/// twisting rotations (the same).
fn segments(
    cx: &Cx,
    raw: &Raw,
    resistance: Option<Resistance>,
) -> Result<Vec<Segment>, ScenarioError> {
    if raw.segment.is_empty() {
        return Err(cx.bad("segment", "(none)", "at least one [[segment]]"));
    }
    let mut segments = Vec::new();
    let mut last_t = Tangential::Displacement([0.0; 2]);
    let (mut last_roll, mut last_twist) = ([0.0; 2], 0.0);
    for (k, s) in raw.segment.iter().enumerate() {
        let key = |f: &str| format!("segment[{}].{f}", k + 1);
        if !(1..=10_000_000).contains(&s.increments) {
            return Err(cx.bad(
                &key("increments"),
                s.increments.to_string(),
                "a number of increments in [1, 10000000]",
            ));
        }
        let nonneg = |f: &str, q: &Quantity, kind: Kind| -> Result<f64, ScenarioError> {
            let v = cx.si(&key(f), q, kind)?;
            if v >= 0.0 && v.is_finite() {
                Ok(v)
            } else {
                Err(cx.bad(
                    &key(f),
                    show(q),
                    &format!("a value ≥ 0: {}", kind.allowed()),
                ))
            }
        };
        let normal = match (&s.normal.force, &s.normal.overlap) {
            (Some(f), None) => Normal::Force(nonneg("normal.force", f, Kind::Force)?),
            (None, Some(o)) => Normal::Overlap(nonneg("normal.overlap", o, Kind::Length)?),
            _ => {
                return Err(cx.bad(
                    &key("normal"),
                    "(table)",
                    "exactly one of `force` or `overlap`",
                ))
            }
        };
        let vec2 = |f: &str, q: &[Quantity; 2], kind: Kind| -> Result<[f64; 2], ScenarioError> {
            let a = cx.si(&format!("{}[1]", key(f)), &q[0], kind)?;
            let b = cx.si(&format!("{}[2]", key(f)), &q[1], kind)?;
            Ok([a, b])
        };
        let tangential = match &s.tangential {
            None => last_t,
            Some(t) => match (&t.force, &t.displacement) {
                (Some(f), None) => Tangential::Force(vec2("tangential.force", f, Kind::Force)?),
                (None, Some(d)) => {
                    Tangential::Displacement(vec2("tangential.displacement", d, Kind::Length)?)
                }
                _ => {
                    return Err(cx.bad(
                        &key("tangential"),
                        "(table)",
                        "exactly one of `force` or `displacement` (two components each)",
                    ))
                }
            },
        };
        last_t = tangential;
        let rotations = |what: &str, on: f64| {
            if on > 0.0 {
                Ok(())
            } else {
                Err(cx.bad(
                    &key(what),
                    "(given)",
                    &format!("only with a positive `{what}_resistance`"),
                ))
            }
        };
        if let Some(r) = &s.rolling {
            rotations("rolling", resistance.map_or(0.0, |r| r.rolling))?;
            last_roll = vec2("rolling.rotation", &r.rotation, Kind::Angle)?;
        }
        if let Some(t) = &s.twisting {
            rotations("twisting", resistance.map_or(0.0, |r| r.twisting))?;
            last_twist = cx.si(&key("twisting.rotation"), &t.rotation, Kind::Angle)?;
        }
        segments.push(Segment {
            increments: s.increments as usize,
            normal,
            tangential,
            rolling: last_roll,
            twisting: last_twist,
        });
    }
    Ok(segments)
}
