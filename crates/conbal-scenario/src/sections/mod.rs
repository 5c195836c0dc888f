//! The sections of a scenario file other than its stages, each validated by its own module: the
//! raw TOML structs (unknown keys rejected by serde), then one function per section that checks
//! every value and returns the typed configuration.

pub(crate) mod control;
pub(crate) mod dynamics;
pub(crate) mod law;
pub(crate) mod material;
pub(crate) mod output;
pub(crate) mod packing;

use crate::units::Quantity;
use serde::Deserialize;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct Raw {
    pub(crate) version: i64,
    pub(crate) name: Option<String>,
    pub(crate) dimension: i64,
    pub(crate) seed: Option<u64>,
    pub(crate) material: RawMaterial,
    pub(crate) contact: RawContact,
    #[serde(default)]
    pub(crate) dynamics: RawDynamics,
    pub(crate) packing: RawPacking,
    #[serde(default)]
    pub(crate) control: RawControl,
    #[serde(default)]
    pub(crate) output: RawOutput,
    #[serde(default)]
    pub(crate) stage: Vec<toml::Table>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawMaterial {
    pub(crate) preset: Option<String>,
    pub(crate) shear_modulus: Option<Quantity>,
    pub(crate) poisson_ratio: Option<f64>,
    pub(crate) density: Option<Quantity>,
    pub(crate) friction: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawContact {
    pub(crate) law: String,
    pub(crate) normal_stiffness: Option<Quantity>,
    pub(crate) tangential_stiffness: Option<Quantity>,
    pub(crate) stiffness_ratio: Option<f64>,
    pub(crate) reference_force: Option<Quantity>,
    pub(crate) viscous_damping: Option<f64>,
    pub(crate) cells: Option<i64>,
    pub(crate) sliding_pairs: Option<bool>,
    pub(crate) rolling_resistance: Option<f64>,
    pub(crate) rolling_stiffness: Option<f64>,
    pub(crate) rolling_damping: Option<f64>,
    pub(crate) twisting_resistance: Option<f64>,
    pub(crate) twisting_stiffness: Option<f64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawDynamics {
    pub(crate) rotation: Option<bool>,
    pub(crate) friction_without_rotation: Option<f64>,
    pub(crate) local_damping: Option<f64>,
    pub(crate) time_step: Option<RawTimeStep>,
    pub(crate) density_scaling: Option<f64>,
    pub(crate) skin: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawTimeStep {
    pub(crate) safety: Option<f64>,
    pub(crate) rayleigh: Option<f64>,
    pub(crate) fixed: Option<Quantity>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawPacking {
    pub(crate) file: Option<String>,
    pub(crate) count: Option<i64>,
    pub(crate) radii: Option<Vec<Quantity>>,
    pub(crate) fractions: Option<Vec<f64>>,
    pub(crate) initial_porosity: Option<f64>,
    pub(crate) target_porosity: Option<f64>,
    pub(crate) compaction_friction: Option<f64>,
    pub(crate) compaction_pressure: Option<Quantity>,
    pub(crate) thickness: Option<Quantity>,
    pub(crate) tile: Option<toml::Value>,
    pub(crate) grading: Option<toml::Value>,
    pub(crate) target_void_ratio: Option<f64>,
    pub(crate) relative_density: Option<Quantity>,
    pub(crate) void_ratio_limits: Option<RawLimits>,
}

#[derive(Deserialize, Clone, Copy)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawLimits {
    pub(crate) e_min: f64,
    pub(crate) e_max: f64,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawControl {
    pub(crate) inertial_number: Option<f64>,
    pub(crate) compaction_inertial_number: Option<f64>,
    pub(crate) gain: Option<f64>,
    pub(crate) integral_gain: Option<f64>,
    pub(crate) stress_tolerance: Option<f64>,
    pub(crate) unbalanced: Option<f64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawOutput {
    pub(crate) every: Option<i64>,
    pub(crate) checkpoint_every: Option<i64>,
    pub(crate) checkpoint_minutes: Option<f64>,
    pub(crate) rows_per_cycle: Option<i64>,
    pub(crate) stats: Option<bool>,
    pub(crate) vtk: Option<bool>,
}
