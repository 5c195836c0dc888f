//! conbal-scenario: scenario files. Versioned TOML (`version = 1`), units in values, unknown keys
//! rejected; parsed into raw structs, then validated into a typed [`Scenario`] with errors that name
//! the key, the bad value and what is allowed.
#![warn(missing_docs)]

pub mod contact;
pub mod units;

use conbal_core::glam::DMat3;
use conbal_core::law::mindlin_deresiewicz::{cells_allowed, MdLaw};
use conbal_core::law::LawSpec;
use conbal_core::law::{hertz_mindlin, LawName, NormalModel, SpringLaw, TangentialModel};
use conbal_core::material::Material;
use conbal_core::math::{set, Dim};
use conbal_core::packing::{self, PackingSpec};
use conbal_core::program::{normalize_direction, EndRule, Progress, Run, Stage, StageKind};
use conbal_core::state::{Dynamics, TimeStep, World};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use units::{show, to_si, Kind, Quantity};

/// An invalid scenario: which key, what value, what is allowed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ScenarioError {
    /// The TOML does not parse or has unknown/missing keys (message from the parser, with line).
    #[error("{file}: {msg}")]
    Syntax {
        /// File name.
        file: String,
        /// Parser message.
        msg: String,
    },
    /// A value is out of range or of the wrong kind.
    #[error("{file}: `{key}` = {value}: {allowed}")]
    Invalid {
        /// File name.
        file: String,
        /// Dotted key, e.g. `material.poisson_ratio`.
        key: String,
        /// The value as written.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// A file the scenario names cannot be read.
    #[error("{file}: `{key}` = {path:?}: cannot read the file ({msg})")]
    MissingFile {
        /// Scenario file.
        file: String,
        /// Key naming the file.
        key: String,
        /// Path as resolved.
        path: String,
        /// OS message.
        msg: String,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Raw {
    version: i64,
    name: Option<String>,
    dimension: i64,
    seed: Option<u64>,
    material: RawMaterial,
    contact: RawContact,
    #[serde(default)]
    dynamics: RawDynamics,
    packing: RawPacking,
    #[serde(default)]
    control: RawControl,
    #[serde(default)]
    output: RawOutput,
    #[serde(default)]
    stage: Vec<RawStage>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMaterial {
    preset: Option<String>,
    shear_modulus: Option<Quantity>,
    poisson_ratio: Option<f64>,
    density: Option<Quantity>,
    friction: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawContact {
    law: String,
    normal_stiffness: Option<Quantity>,
    tangential_stiffness: Option<Quantity>,
    stiffness_ratio: Option<f64>,
    reference_force: Option<Quantity>,
    viscous_damping: Option<f64>,
    cells: Option<i64>,
    sliding_pairs: Option<bool>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawDynamics {
    rotation: Option<bool>,
    friction_without_rotation: Option<f64>,
    local_damping: Option<f64>,
    time_step: Option<RawTimeStep>,
    density_scaling: Option<f64>,
    skin: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTimeStep {
    safety: Option<f64>,
    rayleigh: Option<f64>,
    fixed: Option<Quantity>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPacking {
    file: Option<String>,
    count: Option<i64>,
    radii: Option<Vec<Quantity>>,
    fractions: Option<Vec<f64>>,
    initial_porosity: Option<f64>,
    target_porosity: Option<f64>,
    compaction_friction: Option<f64>,
    compaction_pressure: Option<Quantity>,
    thickness: Option<Quantity>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawControl {
    inertial_number: Option<f64>,
    compaction_inertial_number: Option<f64>,
    gain: Option<f64>,
    stress_tolerance: Option<f64>,
    unbalanced: Option<f64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawOutput {
    every: Option<i64>,
    checkpoint_every: Option<i64>,
    stats: Option<bool>,
    vtk: Option<bool>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStage {
    #[serde(rename = "type")]
    kind: String,
    name: Option<String>,
    stress: Option<toml::Value>,
    mean_stress: Option<Quantity>,
    direction: Option<toml::Value>,
    strain: Option<Quantity>,
    amplitude: Option<Quantity>,
    cycles: Option<i64>,
    rate: Option<Quantity>,
    inertial_number: Option<f64>,
    kinematics: Option<String>,
    increments: Option<BTreeMap<String, Quantity>>,
    max_steps: Option<i64>,
    stress_tolerance: Option<f64>,
    unbalanced: Option<f64>,
    probes: Option<i64>,
    increment: Option<Quantity>,
    plane: Option<Vec<toml::Value>>,
    prestrain: Option<RawPrestrain>,
}

#[derive(Deserialize, Clone)]
#[serde(deny_unknown_fields)]
struct RawPrestrain {
    direction: Option<toml::Value>,
    levels: Option<Vec<Quantity>>,
}

/// Where the particles come from.
#[derive(Clone, Debug, PartialEq)]
pub enum PackingSource {
    /// Random generation then compaction.
    Generate {
        /// Generation parameters.
        spec: PackingSpec,
        /// Porosity to reach by compaction (friction lowered step by step if needed).
        target_porosity: Option<f64>,
        /// Compaction friction.
        compaction_friction: f64,
        /// Compaction pressure (Pa).
        compaction_pressure: f64,
    },
    /// Imported from a CSV file (resolved path).
    File(PathBuf),
}

/// Output settings.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct OutputConfig {
    /// A history row every this many steps.
    pub every: u64,
    /// A checkpoint every this many steps (0: only at stage ends).
    pub checkpoint_every: u64,
    /// Statistics of the final state of every stage (`stats-stage-K-NAME/`).
    pub stats: bool,
    /// VTK files of every checkpointed state in `vtk/`, with `vtk/run.pvd`.
    pub vtk: bool,
}

/// A validated scenario.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// Name (default: the file stem).
    pub name: String,
    /// Dimension.
    pub dim: Dim,
    /// Material.
    pub material: Material,
    /// Contact law.
    pub law: LawSpec,
    /// Integration.
    pub dynamics: Dynamics,
    /// Particles.
    pub packing: PackingSource,
    /// Output.
    pub output: OutputConfig,
    raw_stages: Vec<RawStage>,
    control: ControlDefaults,
    file: String,
    thickness: Option<f64>,
}

#[derive(Clone, Copy, Debug)]
struct ControlDefaults {
    inertial: f64,
    compaction_inertial: f64,
    gain: f64,
    tol: f64,
    unbalanced: f64,
}

impl Clone for RawStage {
    fn clone(&self) -> Self {
        RawStage {
            kind: self.kind.clone(),
            name: self.name.clone(),
            stress: self.stress.clone(),
            mean_stress: self.mean_stress.clone(),
            direction: self.direction.clone(),
            strain: self.strain.clone(),
            amplitude: self.amplitude.clone(),
            cycles: self.cycles,
            rate: self.rate.clone(),
            inertial_number: self.inertial_number,
            kinematics: self.kinematics.clone(),
            increments: self.increments.clone(),
            max_steps: self.max_steps,
            stress_tolerance: self.stress_tolerance,
            unbalanced: self.unbalanced,
            probes: self.probes,
            increment: self.increment.clone(),
            plane: self.plane.clone(),
            prestrain: self.prestrain.clone(),
        }
    }
}

impl std::fmt::Debug for RawStage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "RawStage({})", self.kind)
    }
}

struct Ctx<'a> {
    file: &'a str,
}

impl Ctx<'_> {
    fn bad(&self, key: &str, value: impl std::fmt::Display, allowed: &str) -> ScenarioError {
        ScenarioError::Invalid {
            file: self.file.to_string(),
            key: key.to_string(),
            value: value.to_string(),
            allowed: allowed.to_string(),
        }
    }
    fn q(&self, key: &str, q: &Quantity, kind: Kind) -> Result<f64, ScenarioError> {
        let v = to_si(q, kind).map_err(|a| self.bad(key, show(q), &a))?;
        if !v.is_finite() {
            return Err(self.bad(key, show(q), "a finite number"));
        }
        Ok(v)
    }
    fn positive(&self, key: &str, q: &Quantity, kind: Kind) -> Result<f64, ScenarioError> {
        let v = self.q(key, q, kind)?;
        if v <= 0.0 {
            return Err(self.bad(key, show(q), "a positive value"));
        }
        Ok(v)
    }
    fn range(
        &self,
        key: &str,
        v: f64,
        lo: f64,
        hi: f64,
        allowed: &str,
    ) -> Result<f64, ScenarioError> {
        if !(v.is_finite() && v >= lo && v <= hi) {
            return Err(self.bad(key, v, allowed));
        }
        Ok(v)
    }
}

/// Parses and validates scenario text. `file` names it in errors; `base` resolves relative paths.
pub fn parse(text: &str, file: &str, base: &Path) -> Result<Scenario, ScenarioError> {
    let raw: Raw = toml::from_str(text).map_err(|e| ScenarioError::Syntax {
        file: file.to_string(),
        msg: e.to_string().trim_end().replace('\n', " | "),
    })?;
    let cx = Ctx { file };
    if raw.version != 1 {
        return Err(cx.bad(
            "version",
            raw.version,
            "1 (the only scenario format version)",
        ));
    }
    let dim = match raw.dimension {
        2 => Dim::Two,
        3 => Dim::Three,
        d => return Err(cx.bad("dimension", d, "2 (monolayer) or 3")),
    };
    let name = raw.name.clone().unwrap_or_else(|| {
        Path::new(file)
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "run".into())
    });
    if name.is_empty() || name.contains(['/', '\\']) {
        return Err(cx.bad(
            "name",
            format!("{name:?}"),
            "a non-empty name without path separators",
        ));
    }

    // Material.
    let rm = &raw.material;
    let mut mat = match rm.preset.as_deref() {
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
    mat = Some(material);
    let material = mat.unwrap_or(material);

    // Dynamics.
    let rd = &raw.dynamics;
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
    let skin_frac = cx.range(
        "dynamics.skin",
        rd.skin.unwrap_or(0.1),
        1e-3,
        2.0,
        "a skin as a fraction of the smallest radius, in [0.001, 2]",
    )?;

    // Contact law.
    let rc = &raw.contact;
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
        LawName::HertzMindlin => LawSpec::Spring(hertz_mindlin(&material, mu_contact, damping)),
        LawName::MindlinDeresiewicz => {
            let mut l = MdLaw::new(material.e_star(), material.g_star(), mu_contact, damping);
            if let Some(c) = rc.cells {
                if !usize::try_from(c).is_ok_and(cells_allowed) {
                    return Err(cx.bad(
                        "contact.cells",
                        c.to_string(),
                        "an even number of cells in [4, 1024] (default 64)",
                    ));
                }
                l.cells = c as usize;
            }
            if let Some(p) = rc.sliding_pairs {
                l.sliding_pairs = p;
            }
            LawSpec::Md(l)
        }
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

    // Control defaults.
    let rcn = &raw.control;
    let control = ControlDefaults {
        inertial: cx.range(
            "control.inertial_number",
            rcn.inertial_number.unwrap_or(1e-3),
            1e-7,
            0.1,
            "an inertial number in [1e-7, 0.1]",
        )?,
        compaction_inertial: cx.range(
            "control.compaction_inertial_number",
            rcn.compaction_inertial_number.unwrap_or(0.02),
            1e-7,
            0.5,
            "an inertial number in [1e-7, 0.5]",
        )?,
        gain: cx.range(
            "control.gain",
            rcn.gain.unwrap_or(0.05),
            1e-6,
            1.0,
            "a servo gain in (0, 1]",
        )?,
        tol: cx.range(
            "control.stress_tolerance",
            rcn.stress_tolerance.unwrap_or(0.002),
            1e-6,
            0.5,
            "a relative tolerance in (0, 0.5]",
        )?,
        unbalanced: cx.range(
            "control.unbalanced",
            rcn.unbalanced.unwrap_or(0.005),
            1e-7,
            1.0,
            "an unbalanced-force ratio in (0, 1]",
        )?,
    };

    // Output.
    let every = raw.output.every.unwrap_or(100);
    if every < 1 {
        return Err(cx.bad("output.every", every, "a number of steps ≥ 1"));
    }
    let ck = raw.output.checkpoint_every.unwrap_or(0);
    if ck < 0 {
        return Err(cx.bad(
            "output.checkpoint_every",
            ck,
            "a number of steps ≥ 0 (0: only at stage ends)",
        ));
    }

    // Packing.
    let rp = &raw.packing;
    let thickness = match &rp.thickness {
        Some(q) => {
            if dim == Dim::Three {
                return Err(cx.bad("packing.thickness", show(q), "only for 2D monolayers"));
            }
            Some(cx.positive("packing.thickness", q, Kind::Length)?)
        }
        None => None,
    };
    let packing = if let Some(f) = &rp.file {
        for (k, given) in [
            ("count", rp.count.is_some()),
            ("radii", rp.radii.is_some()),
            ("fractions", rp.fractions.is_some()),
            ("target_porosity", rp.target_porosity.is_some()),
        ] {
            if given {
                return Err(cx.bad(
                    &format!("packing.{k}"),
                    "(given)",
                    "not with `packing.file` (an imported packing is used as it is)",
                ));
            }
        }
        let path = base.join(f);
        if let Err(e) = std::fs::metadata(&path) {
            return Err(ScenarioError::MissingFile {
                file: file.into(),
                key: "packing.file".into(),
                path: path.display().to_string(),
                msg: e.to_string(),
            });
        }
        PackingSource::File(path)
    } else {
        let count = rp.count.ok_or_else(|| {
            cx.bad(
                "packing.count",
                "(missing)",
                "a number of spheres ≥ 2, or `packing.file`",
            )
        })?;
        if !(2..=50_000_000).contains(&count) {
            return Err(cx.bad("packing.count", count, "a number of spheres in [2, 5e7]"));
        }
        let radii_q = rp.radii.as_ref().ok_or_else(|| {
            cx.bad(
                "packing.radii",
                "(missing)",
                "one to three radii, e.g. [\"0.5 mm\", \"0.75 mm\"]",
            )
        })?;
        if radii_q.is_empty() || radii_q.len() > 3 {
            return Err(cx.bad(
                "packing.radii",
                format!("({} values)", radii_q.len()),
                "one to three radii",
            ));
        }
        let mut radii = Vec::new();
        for (i, q) in radii_q.iter().enumerate() {
            radii.push(cx.positive(&format!("packing.radii[{i}]"), q, Kind::Length)?);
        }
        let fractions = match &rp.fractions {
            Some(f) => f.clone(),
            None if radii.len() == 1 => vec![1.0],
            None => {
                return Err(cx.bad(
                    "packing.fractions",
                    "(missing)",
                    "number fractions, one per radius, summing to 1",
                ))
            }
        };
        if fractions.len() != radii.len() {
            return Err(cx.bad(
                "packing.fractions",
                format!("({} values)", fractions.len()),
                &format!("one number fraction per radius ({})", radii.len()),
            ));
        }
        for (i, f) in fractions.iter().enumerate() {
            cx.range(
                &format!("packing.fractions[{i}]"),
                *f,
                0.0,
                1.0,
                "a number fraction in [0, 1]",
            )?;
        }
        let sum: f64 = fractions.iter().sum();
        if (sum - 1.0).abs() > 1e-6 {
            return Err(cx.bad(
                "packing.fractions",
                format!("{fractions:?} (sum {sum})"),
                "number fractions summing to 1",
            ));
        }
        let (lo_init, hi) = if dim == Dim::Two {
            (0.45, 0.95)
        } else {
            (0.62, 0.97)
        };
        let init = cx.range("packing.initial_porosity", rp.initial_porosity.unwrap_or(if dim == Dim::Two { 0.55 } else { 0.7 }), lo_init, hi,
            &format!("a loose-gas porosity in [{lo_init}, {hi}] (random sequential addition jams below {lo_init})"))?;
        // Densest packings: 1 − π/(2√3) = 0.0931 for equal discs on a plane, 1 − π/(3√2) = 0.2595
        // for equal spheres; mixtures can go lower, so their floor is looser.
        let floor = match (dim, radii.len()) {
            (Dim::Two, 1) => 0.0931,
            (Dim::Two, _) => 0.05,
            (Dim::Three, 1) => 0.2595,
            (Dim::Three, _) => 0.2,
        };
        let target = match rp.target_porosity {
            Some(t) => Some(cx.range("packing.target_porosity", t, floor, init,
                &format!("a porosity reachable by compaction: above {floor} (densest packing of these sizes) and below the initial {init}"))?),
            None => None,
        };
        let cf = cx.range(
            "packing.compaction_friction",
            rp.compaction_friction.unwrap_or(mu_contact),
            0.0,
            10.0,
            "a friction coefficient ≥ 0",
        )?;
        let first_stress = raw.stage.iter().find_map(|s| match &s.stress {
            Some(toml::Value::String(t)) => to_si(&Quantity::Text(t.clone()), Kind::Pressure).ok(),
            _ => None,
        });
        let cp = match &rp.compaction_pressure {
            Some(q) => cx.positive("packing.compaction_pressure", q, Kind::Pressure)?,
            None => first_stress.unwrap_or(100e3),
        };
        PackingSource::Generate {
            spec: PackingSpec {
                dim,
                count: count as usize,
                radii,
                fractions,
                initial_porosity: init,
                seed: raw.seed.unwrap_or(1),
                thickness,
            },
            target_porosity: target,
            compaction_friction: cf,
            compaction_pressure: cp,
        }
    };
    let dynamics = Dynamics {
        rotation,
        local_damping,
        density_scaling,
        time_step,
        skin: skin_frac,
        retune_every: 100,
    };
    if raw.stage.is_empty() {
        return Err(cx.bad("stage", "(none)", "at least one [[stage]]"));
    }
    let sc = Scenario {
        name,
        dim,
        material,
        law,
        dynamics,
        packing,
        output: OutputConfig {
            every: every as u64,
            checkpoint_every: ck as u64,
            stats: raw.output.stats.unwrap_or(false),
            vtk: raw.output.vtk.unwrap_or(false),
        },
        raw_stages: raw.stage,
        control,
        file: file.to_string(),
        thickness,
    };
    // Validate stages now with a nominal diameter, so `check` reports every error before a run.
    sc.stages(1e-3)?;
    Ok(sc)
}

fn direction(cx: &Ctx, key: &str, v: &toml::Value, dim: Dim) -> Result<DMat3, ScenarioError> {
    let mut d = DMat3::ZERO;
    let allowed = "\"compression\" (ε11 − ε22), \"extension\", \"shear\" (γ12), or a table of components {e11, e22, e33, e12, e13, e23}";
    match v {
        toml::Value::String(s) => match s.as_str() {
            "compression" | "extension" => {
                let sgn = if s == "compression" { 1.0 } else { -1.0 };
                match dim {
                    Dim::Two => {
                        set(&mut d, 0, 0, sgn);
                        set(&mut d, 1, 1, -sgn);
                    }
                    Dim::Three => {
                        set(&mut d, 0, 0, sgn);
                        set(&mut d, 1, 1, -0.5 * sgn);
                        set(&mut d, 2, 2, -0.5 * sgn);
                    }
                }
            }
            "shear" => {
                set(&mut d, 0, 1, 1.0);
                set(&mut d, 1, 0, 1.0);
            }
            _ => return Err(cx.bad(key, format!("{s:?}"), allowed)),
        },
        toml::Value::Table(t) => {
            for (k, val) in t {
                let (a, b) = match k.as_str() {
                    "e11" => (0, 0),
                    "e22" => (1, 1),
                    "e33" => (2, 2),
                    "e12" => (0, 1),
                    "e13" => (0, 2),
                    "e23" => (1, 2),
                    _ => {
                        return Err(cx.bad(
                            &format!("{key}.{k}"),
                            val,
                            "a component e11, e22, e33, e12, e13 or e23",
                        ))
                    }
                };
                if dim == Dim::Two && (a == 2 || b == 2) {
                    return Err(cx.bad(
                        &format!("{key}.{k}"),
                        val,
                        "in-plane components only in 2D (e11, e22, e12)",
                    ));
                }
                let x = val
                    .as_float()
                    .or_else(|| val.as_integer().map(|i| i as f64))
                    .ok_or_else(|| cx.bad(&format!("{key}.{k}"), val, "a number"))?;
                set(&mut d, a, b, x);
                set(&mut d, b, a, x);
            }
        }
        _ => return Err(cx.bad(key, v, allowed)),
    }
    normalize_direction(&d, dim)
        .ok_or_else(|| cx.bad(key, v, "a direction with a non-zero deviatoric part"))
}

impl Scenario {
    /// Builds the stages; `mean_diameter` (m) sets rates from inertial numbers.
    pub fn stages(&self, mean_diameter: f64) -> Result<Vec<Stage>, ScenarioError> {
        let cx = Ctx { file: &self.file };
        let c = self.control;
        let rho = self.material.density;
        let rate_of = |i: f64, p: f64| i * (p / rho).sqrt() / mean_diameter;
        let mut out = Vec::new();
        let mut p_current: Option<f64> = match &self.packing {
            PackingSource::Generate {
                compaction_pressure,
                ..
            } => Some(*compaction_pressure),
            PackingSource::File(_) => None,
        };
        if let PackingSource::Generate {
            target_porosity,
            compaction_friction,
            compaction_pressure,
            ..
        } = &self.packing
        {
            out.push(Stage {
                name: "compaction".into(),
                kind: StageKind::Compact {
                    pressure: *compaction_pressure,
                    friction: *compaction_friction,
                    target_porosity: *target_porosity,
                },
                end: EndRule {
                    stress_tolerance: c.tol.max(0.01),
                    unbalanced: c.unbalanced.max(0.01),
                    max_steps: Some(20_000_000),
                },
                max_rate: rate_of(c.compaction_inertial, *compaction_pressure),
                gain: c.gain,
            });
        }
        for (idx, s) in self.raw_stages.iter().enumerate() {
            let key = |k: &str| format!("stage[{}].{k}", idx + 1);
            let stress_q = |p: Option<&toml::Value>| -> Result<Option<f64>, ScenarioError> {
                match p {
                    None => Ok(None),
                    Some(toml::Value::String(t)) => Ok(Some(cx.positive(
                        &key("stress"),
                        &Quantity::Text(t.clone()),
                        Kind::Pressure,
                    )?)),
                    Some(v) => Err(cx.bad(&key("stress"), v, &Kind::Pressure.allowed())),
                }
            };
            let inertial = match s.inertial_number {
                Some(i) => cx.range(
                    &key("inertial_number"),
                    i,
                    1e-7,
                    0.1,
                    "an inertial number in [1e-7, 0.1]",
                )?,
                None => c.inertial,
            };
            let mean = |p_cur: Option<f64>| -> Result<f64, ScenarioError> {
                match &s.mean_stress {
                    Some(q) => cx.positive(&key("mean_stress"), q, Kind::Pressure),
                    None => p_cur.ok_or_else(|| {
                        cx.bad(
                            &key("mean_stress"),
                            "(missing)",
                            "a mean stress; no earlier stage sets one",
                        )
                    }),
                }
            };
            let strain = |k: &str, q: &Option<Quantity>| -> Result<f64, ScenarioError> {
                let q = q.as_ref().ok_or_else(|| {
                    cx.bad(&key(k), "(missing)", "a strain, e.g. 0.01 or \"1 %\"")
                })?;
                let v = cx.q(&key(k), q, Kind::Ratio)?;
                if !(v > 0.0 && v < 1.0) {
                    return Err(cx.bad(&key(k), show(q), "a strain in (0, 1)"));
                }
                Ok(v)
            };
            let rate = |p: f64| -> Result<f64, ScenarioError> {
                match &s.rate {
                    Some(q) => cx.positive(&key("rate"), q, Kind::Rate),
                    None => Ok(rate_of(inertial, p)),
                }
            };
            let simple = match s.kinematics.as_deref() {
                None | Some("pure") => false,
                Some("simple") => true,
                Some(k) => {
                    return Err(cx.bad(
                        &key("kinematics"),
                        format!("{k:?}"),
                        "\"pure\" or \"simple\" shear",
                    ))
                }
            };
            let mut end = EndRule {
                stress_tolerance: match s.stress_tolerance {
                    Some(t) => cx.range(
                        &key("stress_tolerance"),
                        t,
                        1e-6,
                        0.5,
                        "a relative tolerance in (0, 0.5]",
                    )?,
                    None => c.tol,
                },
                unbalanced: match s.unbalanced {
                    Some(u) => cx.range(
                        &key("unbalanced"),
                        u,
                        1e-7,
                        1.0,
                        "an unbalanced-force ratio in (0, 1]",
                    )?,
                    None => c.unbalanced,
                },
                max_steps: None,
            };
            if let Some(m) = s.max_steps {
                if m < 1 {
                    return Err(cx.bad(&key("max_steps"), m, "a number of steps ≥ 1"));
                }
                end.max_steps = Some(m as u64);
            }
            let dir = |dflt: Option<&str>| -> Result<DMat3, ScenarioError> {
                match (&s.direction, dflt) {
                    (Some(v), _) => direction(&cx, &key("direction"), v, self.dim),
                    (None, Some(d)) => direction(
                        &cx,
                        &key("direction"),
                        &toml::Value::String(d.into()),
                        self.dim,
                    ),
                    (None, None) => Err(cx.bad(&key("direction"), "(missing)", "a direction")),
                }
            };
            let (kind, max_rate) = match s.kind.as_str() {
                "isotropic" => {
                    let st = stress_q(s.stress.as_ref())?.ok_or_else(|| {
                        cx.bad(
                            &key("stress"),
                            "(missing)",
                            "a target stress, e.g. \"132 kPa\"",
                        )
                    })?;
                    p_current = Some(st);
                    (StageKind::Isotropic { stress: st }, rate(st)?)
                }
                "shear" => {
                    let p = mean(p_current)?;
                    let r = rate(p)?;
                    (
                        StageKind::Shear {
                            direction: dir(Some("compression"))?,
                            mean_stress: p,
                            strain: strain("strain", &s.strain)?,
                            rate: r,
                            simple,
                        },
                        10.0 * r,
                    )
                }
                "triaxial" => {
                    if self.dim == Dim::Two {
                        return Err(cx.bad(
                            &key("type"),
                            "\"triaxial\"",
                            "a 3D stage; in 2D use \"shear\"",
                        ));
                    }
                    let p = mean(p_current)?;
                    let r = rate(p)?;
                    let ext = match &s.direction {
                        None => false,
                        Some(toml::Value::String(d)) if d == "compression" => false,
                        Some(toml::Value::String(d)) if d == "extension" => true,
                        Some(v) => {
                            return Err(cx.bad(
                                &key("direction"),
                                v,
                                "\"compression\" or \"extension\"",
                            ))
                        }
                    };
                    (
                        StageKind::Triaxial {
                            mean_stress: p,
                            strain: strain("strain", &s.strain)?,
                            rate: r,
                            extension: ext,
                        },
                        10.0 * r,
                    )
                }
                "cyclic" => {
                    let p = mean(p_current)?;
                    let r = rate(p)?;
                    let cycles = s.cycles.ok_or_else(|| {
                        cx.bad(&key("cycles"), "(missing)", "a number of cycles ≥ 1")
                    })?;
                    if !(1..=1_000_000).contains(&cycles) {
                        return Err(cx.bad(
                            &key("cycles"),
                            cycles,
                            "a number of cycles in [1, 1e6]",
                        ));
                    }
                    (
                        StageKind::Cyclic {
                            direction: dir(Some("compression"))?,
                            mean_stress: p,
                            amplitude: strain("amplitude", &s.amplitude)?,
                            cycles: cycles as u32,
                            rate: r,
                            simple,
                        },
                        10.0 * r,
                    )
                }
                "strain" => {
                    let incs = s.increments.as_ref().ok_or_else(|| {
                        cx.bad(
                            &key("increments"),
                            "(missing)",
                            "a table of strain increments, e.g. { e11 = 0.001 }",
                        )
                    })?;
                    let mut inc = [0.0; 6];
                    for (k, q) in incs {
                        let i = ["e11", "e22", "e33", "e12", "e13", "e23"]
                            .iter()
                            .position(|n| n == k)
                            .ok_or_else(|| {
                                cx.bad(
                                    &key(&format!("increments.{k}")),
                                    show(q),
                                    "a component e11, e22, e33, e12, e13 or e23",
                                )
                            })?;
                        if !self.dim.has_component(i) {
                            return Err(cx.bad(
                                &key(&format!("increments.{k}")),
                                show(q),
                                "in-plane components only in 2D (e11, e22, e12)",
                            ));
                        }
                        let v = cx.q(&key(&format!("increments.{k}")), q, Kind::Ratio)?;
                        if v.abs() >= 1.0 {
                            return Err(cx.bad(
                                &key(&format!("increments.{k}")),
                                show(q),
                                "a strain increment of magnitude < 1",
                            ));
                        }
                        inc[i] = v;
                    }
                    let mut stress = [None; 6];
                    match &s.stress {
                        None => {}
                        Some(toml::Value::Table(t)) => {
                            for (k, v) in t {
                                let i = ["s11", "s22", "s33", "s12", "s13", "s23"]
                                    .iter()
                                    .position(|n| n == k)
                                    .ok_or_else(|| {
                                        cx.bad(
                                            &key(&format!("stress.{k}")),
                                            v,
                                            "a component s11, s22, s33, s12, s13 or s23",
                                        )
                                    })?;
                                if inc[i] != 0.0 {
                                    return Err(cx.bad(
                                        &key(&format!("stress.{k}")),
                                        v,
                                        "a component without a strain increment",
                                    ));
                                }
                                let q = match v {
                                    toml::Value::String(t) => Quantity::Text(t.clone()),
                                    _ => Quantity::Num(f64::NAN),
                                };
                                stress[i] =
                                    Some(cx.q(&key(&format!("stress.{k}")), &q, Kind::Pressure)?);
                            }
                        }
                        Some(v) => {
                            return Err(cx.bad(
                                &key("stress"),
                                v,
                                "a table of stress targets, e.g. { s22 = \"100 kPa\" }",
                            ))
                        }
                    }
                    if inc.iter().all(|x| *x == 0.0) {
                        return Err(cx.bad(
                            &key("increments"),
                            "(all zero)",
                            "at least one non-zero strain increment",
                        ));
                    }
                    let p = p_current.unwrap_or(100e3);
                    let r = rate(p)?;
                    (
                        StageKind::Strain {
                            increments: inc,
                            stress,
                            rate: r,
                        },
                        10.0 * r,
                    )
                }
                "yield-locus" => {
                    let p = mean(p_current)?;
                    let r = rate(p)?;
                    let probes = match s.probes {
                        None => 16,
                        Some(k) if (4..=360).contains(&k) => k as usize,
                        Some(k) => {
                            return Err(cx.bad(&key("probes"), k, "a number of probes in [4, 360]"))
                        }
                    };
                    let increment = match &s.increment {
                        None => 0.024e-2,
                        Some(q) => {
                            let v = cx.q(&key("increment"), q, Kind::Ratio)?;
                            if !(v > 0.0 && v < 0.1) {
                                return Err(cx.bad(
                                    &key("increment"),
                                    show(q),
                                    "a yield strain increment in (0, 0.1), e.g. \"0.024 %\"",
                                ));
                            }
                            v
                        }
                    };
                    // The default plane: compression (triaxial in 3D) and shear γ12.
                    let names: [toml::Value; 2] = ["compression".into(), "shear".into()];
                    let given = match &s.plane {
                        None => names,
                        Some(v) if v.len() == 2 => [v[0].clone(), v[1].clone()],
                        Some(v) => {
                            return Err(cx.bad(
                                &key("plane"),
                                format!("{} directions", v.len()),
                                "two deviatoric directions, e.g. [\"compression\", \"shear\"]",
                            ))
                        }
                    };
                    let d1 = direction(&cx, &key("plane[1]"), &given[0], self.dim)?;
                    let d2 = direction(&cx, &key("plane[2]"), &given[1], self.dim)?;
                    let plane = conbal_core::program::locus::plane(&d1, &d2, self.dim).ok_or_else(|| {
                        cx.bad(
                            &key("plane"),
                            format!("[{}, {}]", given[0], given[1]),
                            "two directions that are not parallel",
                        )
                    })?;
                    let prestrain = match &s.prestrain {
                        None => None,
                        Some(pr) => {
                            let dk = key("prestrain.direction");
                            let dv = pr.direction.as_ref().ok_or_else(|| {
                                cx.bad(&dk, "(missing)", "a direction, e.g. \"compression\"")
                            })?;
                            let d = direction(&cx, &dk, dv, self.dim)?;
                            let c = conbal_core::program::locus::plane_coords(&plane, &d, self.dim);
                            if c[0].hypot(c[1]) < 1e-6 {
                                return Err(cx.bad(
                                    &dk,
                                    dv,
                                    "a direction with a component in the probing plane",
                                ));
                            }
                            let lk = key("prestrain.levels");
                            let qs = pr.levels.as_ref().ok_or_else(|| {
                                cx.bad(&lk, "(missing)", "levels, e.g. [\"0.98 %\", \"2.33 %\"]")
                            })?;
                            if qs.is_empty() {
                                return Err(cx.bad(&lk, "[]", "at least one prestrain level"));
                            }
                            let mut levels = Vec::new();
                            for q in qs {
                                let v = cx.q(&lk, q, Kind::Ratio)?;
                                let last = levels.last().copied().unwrap_or(0.0);
                                if !(v > last && v < 1.0) {
                                    return Err(cx.bad(
                                        &lk,
                                        show(q),
                                        "increasing strains in (0, 1), each above the one before",
                                    ));
                                }
                                if v <= 2.0 * increment {
                                    return Err(cx.bad(
                                        &lk,
                                        show(q),
                                        "a level above twice the increment (the unloading)",
                                    ));
                                }
                                levels.push(v);
                            }
                            Some(conbal_core::program::locus::Prestrain {
                                direction: d,
                                levels,
                            })
                        }
                    };
                    (
                        StageKind::YieldLocus(conbal_core::program::locus::LocusSpec {
                            probes,
                            increment,
                            plane,
                            mean_stress: p,
                            rate: r,
                            prestrain,
                        }),
                        10.0 * r,
                    )
                }
                k => {
                    return Err(cx.bad(
                        &key("type"),
                        format!("{k:?}"),
                        "one of \"isotropic\", \"shear\", \"triaxial\", \"strain\", \"cyclic\", \"yield-locus\"",
                    ))
                }
            };
            let locus_keys = s.probes.is_some()
                || s.increment.is_some()
                || s.plane.is_some()
                || s.prestrain.is_some();
            if locus_keys && s.kind != "yield-locus" {
                return Err(cx.bad(
                    &key("type"),
                    format!("{:?}", s.kind),
                    "\"yield-locus\" for the keys probes, increment, plane and prestrain",
                ));
            }
            if !matches!(s.kind.as_str(), "isotropic" | "strain") && s.stress.is_some() {
                return Err(cx.bad(
                    &key("stress"),
                    "(given)",
                    "only for \"isotropic\" and \"strain\" stages; use `mean_stress`",
                ));
            }
            out.push(Stage {
                name: s
                    .name
                    .clone()
                    .unwrap_or_else(|| format!("{}-{}", idx + 1, s.kind)),
                kind,
                end,
                max_rate,
                gain: c.gain,
            });
        }
        Ok(out)
    }

    /// Builds the initial run: generates or imports the packing, then the world and its stages.
    pub fn build(&self) -> Result<Run, ScenarioError> {
        let cx = Ctx { file: &self.file };
        let (mut cell, particles) = match &self.packing {
            PackingSource::Generate { spec, .. } => packing::generate(spec)
                .map_err(|e| cx.bad("packing", "(generation)", &e.to_string()))?,
            PackingSource::File(path) => {
                let text =
                    std::fs::read_to_string(path).map_err(|e| ScenarioError::MissingFile {
                        file: self.file.clone(),
                        key: "packing.file".into(),
                        path: path.display().to_string(),
                        msg: e.to_string(),
                    })?;
                packing::from_csv(&text, self.dim).map_err(|e| {
                    cx.bad(
                        "packing.file",
                        format!("{:?}", path.display().to_string()),
                        &format!("a packing CSV ({e})"),
                    )
                })?
            }
        };
        let mean_d = 2.0 * particles.radius.iter().sum::<f64>() / particles.len() as f64;
        if self.dim == Dim::Two {
            cell.thickness = self.thickness.unwrap_or(
                if matches!(self.packing, PackingSource::File(_)) && cell.thickness > 0.0 {
                    cell.thickness
                } else {
                    mean_d
                },
            );
            cell.h.z_axis = conbal_core::glam::DVec3::new(0.0, 0.0, cell.thickness);
        }
        let mut dynamics = self.dynamics.clone();
        let r_min = particles
            .radius
            .iter()
            .cloned()
            .fold(f64::INFINITY, f64::min);
        dynamics.skin *= r_min;
        let world = World::new(cell, particles, self.material, self.law, dynamics);
        let stages = self.stages(mean_d)?;
        Ok(Run {
            world,
            stages,
            progress: Progress::default(),
        })
    }
}
