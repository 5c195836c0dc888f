//! `[dynamics]`: rotation, local damping, the time-step rule, density scaling and the Verlet skin.

use super::RawDynamics;
use crate::ctx::Ctx;
use crate::units::Kind;
use crate::ScenarioError;
use conbal_core::state::{Dynamics, TimeStep};

/// `[dynamics]` validated: the engine's integration settings, but for the Verlet skin, which a
/// scenario gives as a fraction of the smallest radius and which becomes metres once the packing
/// is known ([`DynamicsSection::dynamics`]).
#[derive(Clone, Debug, PartialEq)]
pub struct DynamicsSection {
    /// Particles rotate.
    pub rotation: bool,
    /// Cundall's local non-viscous damping coefficient α in [0, 1).
    pub local_damping: f64,
    /// Mass scaling factor (≥ 1).
    pub density_scaling: f64,
    /// Time-step rule.
    pub time_step: TimeStep,
    /// Verlet skin as a fraction of the packing's smallest radius (1).
    pub skin_fraction: f64,
}

impl DynamicsSection {
    /// The engine's settings for a packing whose smallest radius is `r_min` (m).
    pub fn dynamics(&self, r_min: f64) -> Dynamics {
        Dynamics {
            rotation: self.rotation,
            local_damping: self.local_damping,
            density_scaling: self.density_scaling,
            time_step: self.time_step,
            skin: self.skin_fraction * r_min,
            retune_every: 100,
        }
    }
}

/// The integration settings of `[dynamics]` and the contact friction: the material's `mu`, or
/// the reduced friction of a rotation-free run.
pub(crate) fn parse(
    cx: &Ctx,
    rd: &RawDynamics,
    mu: f64,
) -> Result<(DynamicsSection, f64), ScenarioError> {
    let rotation = rd.rotation.unwrap_or(true);
    let mu_contact = match rd.friction_without_rotation {
        Some(v) => {
            cx.range(
                "dynamics.friction_without_rotation",
                v,
                0.0,
                10.0,
                "a friction coefficient ≥ 0",
            )?;
            if rotation {
                return Err(cx.bad(
                    "dynamics.friction_without_rotation",
                    v,
                    "only with `dynamics.rotation = false` (the reduced friction of rotation-free runs, Rowe 1962)",
                ));
            }
            v
        }
        None => mu,
    };
    let local_damping = cx.range(
        "dynamics.local_damping",
        rd.local_damping.unwrap_or(0.7),
        0.0,
        0.999,
        "a damping coefficient in [0, 1)",
    )?;
    let density_scaling = rd.density_scaling.unwrap_or(1.0);
    if !(density_scaling.is_finite() && density_scaling >= 1.0) {
        return Err(cx.bad(
            "dynamics.density_scaling",
            density_scaling,
            "a mass-scaling factor ≥ 1",
        ));
    }
    let time_step = match &rd.time_step {
        None => TimeStep::Stiffness(0.5),
        Some(t) => match (t.safety, t.rayleigh, &t.fixed) {
            (Some(s), None, None) => TimeStep::Stiffness(cx.range(
                "dynamics.time_step.safety",
                s,
                1e-6,
                1.0,
                "a safety factor in (0, 1]",
            )?),
            (None, Some(r), None) => TimeStep::Rayleigh(cx.range(
                "dynamics.time_step.rayleigh",
                r,
                1e-6,
                1.0,
                "a fraction of the Rayleigh step in (0, 1]",
            )?),
            (None, None, Some(q)) => {
                TimeStep::Fixed(cx.positive("dynamics.time_step.fixed", q, Kind::Time)?)
            }
            _ => {
                return Err(cx.bad(
                    "dynamics.time_step",
                    "(table)",
                    "exactly one of `safety`, `rayleigh`, `fixed`",
                ))
            }
        },
    };
    let skin_fraction = cx.range(
        "dynamics.skin",
        rd.skin.unwrap_or(0.1),
        1e-3,
        2.0,
        "a skin as a fraction of the smallest radius, in [0.001, 2]",
    )?;

    Ok((
        DynamicsSection {
            rotation,
            local_damping,
            density_scaling,
            time_step,
            skin_fraction,
        },
        mu_contact,
    ))
}
