//! `triaxial` (3D): ε11 driven, the lateral stresses σ22 = σ33 servo-controlled at constant p
//! or held at their stage-start values, or undrained at constant volume; compression or
//! extension.

use super::{Chain, Keys, Parsed, TypeDef};
use conbal_core::math::Dim;
use conbal_core::program::{Lateral, StageKind, Triaxial};

pub(super) const TYPE: TypeDef = TypeDef {
    name: "triaxial",
    keys: &[
        "direction",
        "strain",
        "axial_strain",
        "lateral",
        "drainage",
        "mean_stress",
        "max_steps",
    ],
    parse,
};

/// What `lateral` of a triaxial stage allows.
const LATERAL: &str = "\"mean-stress\" (σ22 = σ33 servo-controlled so that p is constant) or \
                       \"constant\" (σ22, σ33 held at their stage-start values)";

fn parse(s: &Keys, ch: &mut Chain) -> Parsed {
    if ch.dim == Dim::Two {
        return Err(s.bad("type", "\"triaxial\"", "a 3D stage; in 2D use \"shear\""));
    }
    let undrained = s.drainage()?;
    let lateral = match (s.string("lateral", LATERAL)?, undrained) {
        (None, true) => Lateral::Undrained,
        (Some(_), true) => {
            return Err(s.bad(
                "lateral",
                "(given with drainage = \"undrained\")",
                "no lateral condition on an undrained triaxial stage: its volume is held \
                 (ε22 = ε33 = −ε11/2)",
            ))
        }
        (None | Some("mean-stress"), false) => Lateral::MeanStress,
        (Some("constant"), false) => Lateral::Constant,
        (Some(l), false) => return Err(s.bad("lateral", format!("{l:?}"), LATERAL)),
    };
    if lateral == Lateral::Constant && s.value("mean_stress").is_some() {
        return Err(s.bad(
            "mean_stress",
            "(given)",
            "no mean stress with lateral = \"constant\": σ22 and σ33 are held at their \
             stage-start values and p rises with q",
        ));
    }
    // Undrained stages hold the volume, not p: only the rate needs a stress scale.
    let p = match (undrained, ch.p_current.or(ch.p_scale)) {
        (true, Some(scale)) => scale,
        _ => ch.mean(s)?,
    };
    let extension = match s.value("direction") {
        None => false,
        Some(toml::Value::String(d)) if d == "compression" => false,
        Some(toml::Value::String(d)) if d == "extension" => true,
        Some(v) => return Err(s.bad("direction", v, "\"compression\" or \"extension\"")),
    };
    let (strain, axial) = match (s.value("strain"), s.value("axial_strain")) {
        (Some(_), Some(_)) => {
            return Err(s.bad(
                "axial_strain",
                "(given with strain)",
                "one of strain (γoct) and axial_strain (|ε11|)",
            ))
        }
        (None, Some(_)) => (s.strain("axial_strain")?, true),
        _ => (s.strain("strain")?, false),
    };
    // Undrained or at constant cell pressure, p ends where the packing takes it.
    if lateral != Lateral::MeanStress {
        ch.p_current = None;
    }
    Ok((
        StageKind::Triaxial(Triaxial {
            mean_stress: p,
            strain,
            axial,
            rate: 0.0,
            extension,
            lateral,
        }),
        p,
    ))
}
