//! `[material]`: a preset and the values that override it.

use super::RawMaterial;
use crate::ctx::Ctx;
use crate::units::Kind;
use crate::ScenarioError;
use conbal_core::material::Material;

/// The grain material of `[material]`.
pub(crate) fn parse(cx: &Ctx, rm: &RawMaterial) -> Result<Material, ScenarioError> {
    let mat = match rm.preset.as_deref() {
        Some("glass-beads") => Some(Material::GLASS_BEADS),
        Some("quartz") => Some(Material::QUARTZ),
        Some(p) => {
            return Err(cx.bad(
                "material.preset",
                format!("{p:?}"),
                "\"glass-beads\" or \"quartz\"",
            ))
        }
        None => None,
    };
    let need = |k: &str| {
        cx.bad(
            &format!("material.{k}"),
            "(missing)",
            "a value, or a `material.preset`",
        )
    };
    let g = match &rm.shear_modulus {
        Some(q) => cx.positive("material.shear_modulus", q, Kind::Pressure)?,
        None => mat
            .map(|m| m.shear_modulus)
            .ok_or_else(|| need("shear_modulus"))?,
    };
    let nu = match rm.poisson_ratio {
        Some(v) => {
            if !(v > -1.0 && v < 0.5) {
                return Err(cx.bad("material.poisson_ratio", v, "Poisson's ratio in (−1, 0.5)"));
            }
            v
        }
        None => mat
            .map(|m| m.poisson_ratio)
            .ok_or_else(|| need("poisson_ratio"))?,
    };
    let rho = match &rm.density {
        Some(q) => cx.positive("material.density", q, Kind::Density)?,
        None => mat.map(|m| m.density).ok_or_else(|| need("density"))?,
    };
    let mu = match rm.friction {
        Some(v) => cx.range(
            "material.friction",
            v,
            0.0,
            10.0,
            "a friction coefficient ≥ 0",
        )?,
        None => mat.map(|m| m.friction).ok_or_else(|| need("friction"))?,
    };
    let material = Material {
        shear_modulus: g,
        poisson_ratio: nu,
        density: rho,
        friction: mu,
    };
    Ok(material)
}
