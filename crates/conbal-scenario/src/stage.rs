//! `[[stage]]` tables: each stage type is a variant with its own keys. A key that does not belong
//! to the stage's type is an error naming the key and the type, so a misplaced key is never
//! silently ignored. Validation is complete here; turning a stage into the engine's
//! [`Stage`] only resolves rates from inertial numbers, which need the packing's mean diameter.

use crate::ctx::Ctx;
use crate::sections::control::Control;
use crate::units::{show, Kind, Quantity};
use crate::ScenarioError;
use conbal_core::glam::DMat3;
use conbal_core::math::{set, Dim};
use conbal_core::program::dynamic::DynamicSpec;
use conbal_core::program::locus::{self, LocusSpec, Prestrain};
use conbal_core::program::stiffness::StiffnessSpec;
use conbal_core::program::{
    normalize_direction, Anisotropic, Cyclic, CyclicAmplitude, EndRule, Isotropic, Lateral,
    Oedometer, Shear, Stage, StageKind, StrainPath, Triaxial,
};

/// Keys every stage type takes.
const COMMON: [&str; 4] = ["type", "name", "rate", "inertial_number"];

/// The stage types users write, with their own keys (beyond [`COMMON`]).
const TYPES: [(&str, &[&str]); 10] = [
    (
        "isotropic",
        &["stress", "max_steps", "stress_tolerance", "unbalanced"],
    ),
    (
        "anisotropic",
        &["stress", "max_steps", "stress_tolerance", "unbalanced"],
    ),
    (
        "oedometer",
        &[
            "stress",
            "axis",
            "max_steps",
            "stress_tolerance",
            "unbalanced",
        ],
    ),
    (
        "shear",
        &[
            "direction",
            "strain",
            "mean_stress",
            "kinematics",
            "max_steps",
        ],
    ),
    (
        "triaxial",
        &[
            "direction",
            "strain",
            "axial_strain",
            "lateral",
            "drainage",
            "mean_stress",
            "max_steps",
        ],
    ),
    ("strain", &["increments", "stress", "max_steps"]),
    (
        "cyclic",
        &[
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
    ),
    (
        "yield-locus",
        &["probes", "increment", "plane", "prestrain", "mean_stress"],
    ),
    (
        "dynamic-properties",
        &[
            "amplitudes",
            "cycles",
            "drainage",
            "direction",
            "kinematics",
            "mean_stress",
            "local_damping",
        ],
    ),
    ("stiffness", &["increment", "unbalanced", "max_steps"]),
];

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

/// How a stage's strain rate is set.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Rate {
    /// Given (1/s).
    Given(f64),
    /// From an inertial number I: γ̇ = I √(p/ρ) / d, d the packing's mean diameter.
    Inertial(f64),
}

/// What a stage does, validated, in SI units (see [`StageKind`] for the meaning of each).
#[derive(Clone, Debug, PartialEq)]
pub enum StageType {
    /// `isotropic`: servo every normal stress to `stress` (Pa), end in equilibrium.
    Isotropic {
        /// Target stress (Pa).
        stress: f64,
    },
    /// `anisotropic`: servo each normal stress to its target (Pa), every shear stress to zero.
    Anisotropic {
        /// Targets σ11, σ22, σ33 (Pa; σ33 unused in 2D).
        stresses: [f64; 3],
    },
    /// `oedometer`: K0 consolidation, the axial stress to `stress` (Pa), no lateral strain.
    Oedometer {
        /// Target axial stress (Pa).
        stress: f64,
        /// The axis (0, 1, 2).
        axis: usize,
    },
    /// `shear`: constant-p shear along a deviatoric direction by `strain`.
    Shear {
        /// Direction of unit shear invariant.
        direction: DMat3,
        /// Mean stress held (Pa).
        mean_stress: f64,
        /// Increment of γ (2D) or γoct (3D).
        strain: f64,
        /// Simple shear (with spin) instead of pure shear.
        simple: bool,
    },
    /// `triaxial` (3D): ε11 prescribed, σ22 = σ33 servo-controlled at constant p or held.
    Triaxial {
        /// Mean stress held (Pa).
        mean_stress: f64,
        /// Increment of γoct, or of |ε11| with `axial`.
        strain: f64,
        /// `strain` is the axial strain.
        axial: bool,
        /// Extension instead of compression.
        extension: bool,
        /// What the lateral sides do.
        lateral: Lateral,
    },
    /// `strain`: listed components by their increments, the others held or servo-controlled.
    Strain {
        /// Increments per Voigt component.
        increments: [f64; 6],
        /// Stress targets per Voigt component (Pa).
        stress: [Option<f64>; 6],
    },
    /// `cyclic`: cycles of ±amplitude along a direction at constant p.
    Cyclic {
        /// Direction of unit shear invariant.
        direction: DMat3,
        /// Mean stress held (Pa), when drained.
        mean_stress: f64,
        /// Constant volume instead of constant p.
        undrained: bool,
        /// End at this pore pressure ratio.
        until_ru: Option<f64>,
        /// End at this double-amplitude strain.
        until_double_amplitude: Option<f64>,
        /// Where the legs reverse.
        amplitude: CyclicAmplitude,
        /// Number of cycles.
        cycles: u32,
        /// Simple shear for shear components.
        simple: bool,
    },
    /// `dynamic-properties`: modulus reduction and damping.
    DynamicProperties(DynamicSpec),
    /// `stiffness`: the tangent stiffness by strain probes.
    Stiffness(StiffnessSpec),
    /// `yield-locus`: Phillips' probes, with optional prestraining.
    YieldLocus {
        /// Number of probes K.
        probes: usize,
        /// Yield criterion Δγ.
        increment: f64,
        /// The probing plane.
        plane: [DMat3; 2],
        /// Mean stress held (Pa).
        mean_stress: f64,
        /// Prestraining.
        prestrain: Option<Prestrain>,
    },
}

/// One validated `[[stage]]`.
#[derive(Clone, Debug, PartialEq)]
pub struct StageSpec {
    /// Name used in outputs.
    pub name: String,
    /// What it does.
    pub kind: StageType,
    /// How its rate is set.
    pub rate: Rate,
    /// The mean stress (Pa) that sets a rate from an inertial number.
    pub rate_pressure: f64,
    /// Step limit.
    pub max_steps: Option<u64>,
    /// Relative tolerance on its stress target.
    pub stress_tolerance: f64,
    /// Unbalanced-force ratio of its equilibrium.
    pub unbalanced: f64,
}

impl StageSpec {
    /// The engine's stage, with rates from `rate_of(inertial number, p)` (1/s) and the servo
    /// gains of `control`.
    pub fn to_stage(&self, rate_of: impl Fn(f64, f64) -> f64, control: &Control) -> Stage {
        let r = match self.rate {
            Rate::Given(r) => r,
            Rate::Inertial(i) => rate_of(i, self.rate_pressure),
        };
        let (kind, max_rate) = match &self.kind {
            StageType::Isotropic { stress } => {
                (StageKind::Isotropic(Isotropic { stress: *stress }), r)
            }
            StageType::Anisotropic { stresses } => (
                StageKind::Anisotropic(Anisotropic {
                    stresses: *stresses,
                }),
                r,
            ),
            StageType::Oedometer { stress, axis } => (
                StageKind::Oedometer(Oedometer {
                    stress: *stress,
                    axis: *axis,
                }),
                r,
            ),
            StageType::Shear {
                direction,
                mean_stress,
                strain,
                simple,
            } => (
                StageKind::Shear(Shear {
                    direction: *direction,
                    mean_stress: *mean_stress,
                    strain: *strain,
                    rate: r,
                    simple: *simple,
                }),
                10.0 * r,
            ),
            StageType::Triaxial {
                mean_stress,
                strain,
                axial,
                extension,
                lateral,
            } => (
                StageKind::Triaxial(Triaxial {
                    mean_stress: *mean_stress,
                    strain: *strain,
                    axial: *axial,
                    rate: r,
                    extension: *extension,
                    lateral: *lateral,
                }),
                10.0 * r,
            ),
            StageType::Strain { increments, stress } => (
                StageKind::Strain(StrainPath {
                    increments: *increments,
                    stress: *stress,
                    rate: r,
                }),
                10.0 * r,
            ),
            StageType::Cyclic {
                direction,
                mean_stress,
                undrained,
                until_ru,
                until_double_amplitude,
                amplitude,
                cycles,
                simple,
            } => (
                StageKind::Cyclic(Cyclic {
                    direction: *direction,
                    mean_stress: *mean_stress,
                    undrained: *undrained,
                    until_ru: *until_ru,
                    until_double_amplitude: *until_double_amplitude,
                    amplitude: *amplitude,
                    cycles: *cycles,
                    rate: r,
                    simple: *simple,
                }),
                10.0 * r,
            ),
            StageType::DynamicProperties(d) => (
                StageKind::DynamicProperties(DynamicSpec {
                    rate: r,
                    ..d.clone()
                }),
                10.0 * r,
            ),
            StageType::Stiffness(k) => (StageKind::Stiffness(*k), r),
            StageType::YieldLocus {
                probes,
                increment,
                plane,
                mean_stress,
                prestrain,
            } => (
                StageKind::YieldLocus(LocusSpec {
                    probes: *probes,
                    increment: *increment,
                    plane: *plane,
                    mean_stress: *mean_stress,
                    rate: r,
                    prestrain: prestrain.clone(),
                }),
                10.0 * r,
            ),
        };
        Stage {
            name: self.name.clone(),
            kind,
            end: EndRule {
                stress_tolerance: self.stress_tolerance,
                unbalanced: self.unbalanced,
                max_steps: self.max_steps,
            },
            max_rate,
            gain: control.gain,
            integral_gain: control.integral_gain,
        }
    }
}

/// Reads the keys of one `[[stage]]` table, naming them `stage[N].key`.
struct Keys<'a> {
    cx: &'a Ctx<'a>,
    t: &'a toml::Table,
    n: usize,
}

impl Keys<'_> {
    fn key(&self, k: &str) -> String {
        format!("stage[{}].{k}", self.n)
    }
    fn bad(&self, k: &str, v: impl std::fmt::Display, allowed: &str) -> ScenarioError {
        self.cx.bad(&self.key(k), v, allowed)
    }
    fn value(&self, k: &str) -> Option<&toml::Value> {
        self.t.get(k)
    }
    fn quantity(&self, k: &str) -> Result<Option<Quantity>, ScenarioError> {
        self.value(k)
            .map(|v| quantity(self.cx, &self.key(k), v))
            .transpose()
    }
    fn float(&self, k: &str, what: &str) -> Result<Option<f64>, ScenarioError> {
        self.value(k)
            .map(|v| {
                v.as_float()
                    .or_else(|| v.as_integer().map(|i| i as f64))
                    .ok_or_else(|| self.bad(k, v, what))
            })
            .transpose()
    }
    fn int(&self, k: &str, what: &str) -> Result<Option<i64>, ScenarioError> {
        self.value(k)
            .map(|v| v.as_integer().ok_or_else(|| self.bad(k, v, what)))
            .transpose()
    }
    fn string(&self, k: &str, what: &str) -> Result<Option<&str>, ScenarioError> {
        self.value(k)
            .map(|v| v.as_str().ok_or_else(|| self.bad(k, v, what)))
            .transpose()
    }
}

/// A value as a [`Quantity`]: a number, or a string with a unit.
fn quantity(cx: &Ctx, key: &str, v: &toml::Value) -> Result<Quantity, ScenarioError> {
    match v {
        toml::Value::String(s) => Ok(Quantity::Text(s.clone())),
        toml::Value::Float(x) => Ok(Quantity::Num(*x)),
        toml::Value::Integer(i) => Ok(Quantity::Num(*i as f64)),
        _ => Err(cx.bad(key, v, "a number or a quantity with a unit, e.g. \"1 %\"")),
    }
}

/// The state the stages pass on: the mean stress the last stress-target stage set, the
/// defaults of `[control]`, the dimension.
pub(crate) struct Chain<'a> {
    pub(crate) cx: &'a Ctx<'a>,
    pub(crate) control: Control,
    pub(crate) dim: Dim,
    /// Mean stress set so far (Pa): the compaction pressure, then each consolidation stage's
    /// (none after an oedometer stage, whose p follows from the packing's K0).
    pub(crate) p_current: Option<f64>,
    /// The stress scale the stages start from (Pa), for rates from inertial numbers: p where it
    /// is known, an oedometer stage's axial stress after it.
    pub(crate) p_scale: Option<f64>,
    /// The largest stress target allowed (Pa).
    pub(crate) max_stress: f64,
}

impl Chain<'_> {
    /// Validates the `[[stage]]` table `t`, the file's stage `n` (from 1, the numbering of every
    /// output).
    pub(crate) fn stage(&mut self, t: &toml::Table, n: usize) -> Result<StageSpec, ScenarioError> {
        let cx = self.cx;
        let s = Keys { cx, t, n };
        let types: Vec<&str> = TYPES.iter().map(|(name, _)| *name).collect();
        let one_of = format!(
            "one of {}",
            types
                .iter()
                .map(|t| format!("{t:?}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        let kind = match s.value("type") {
            None => return Err(s.bad("type", "(missing)", &one_of)),
            Some(toml::Value::String(k)) => k.clone(),
            Some(v) => return Err(s.bad("type", v, &one_of)),
        };
        let Some(own) = TYPES.iter().find(|(name, _)| *name == kind).map(|t| t.1) else {
            return Err(s.bad("type", format!("{kind:?}"), &one_of));
        };
        for k in t.keys() {
            if !COMMON.contains(&k.as_str()) && !own.contains(&k.as_str()) {
                let keys: Vec<&str> = COMMON[1..].iter().chain(own.iter()).copied().collect();
                return Err(ScenarioError::ForeignKey {
                    file: cx.file.to_string(),
                    key: s.key(k),
                    kind: kind.clone(),
                    keys: keys.join(", "),
                });
            }
        }
        let c = self.control;
        let dim = self.dim;
        let inertial = match s.float("inertial_number", "a number")? {
            Some(i) => cx.range(
                &s.key("inertial_number"),
                i,
                1e-7,
                0.1,
                "an inertial number in [1e-7, 0.1]",
            )?,
            None => c.inertial,
        };
        let rate = match s.quantity("rate")? {
            Some(q) => Rate::Given(cx.positive(&s.key("rate"), &q, Kind::Rate)?),
            None => Rate::Inertial(inertial),
        };
        let mean = |p_cur: Option<f64>| -> Result<f64, ScenarioError> {
            match s.quantity("mean_stress")? {
                Some(q) => cx.stress(&s.key("mean_stress"), &q, self.max_stress),
                None => p_cur.ok_or_else(|| {
                    s.bad(
                        "mean_stress",
                        "(missing)",
                        if self.p_scale.is_some() {
                            "a mean stress: the oedometer stage before sets none (its p follows \
                             from K0)"
                        } else {
                            "a mean stress; no earlier stage sets one"
                        },
                    )
                }),
            }
        };
        let strain = |k: &str| -> Result<f64, ScenarioError> {
            let q = s
                .quantity(k)?
                .ok_or_else(|| s.bad(k, "(missing)", "a strain, e.g. 0.01 or \"1 %\""))?;
            let v = cx.q(&s.key(k), &q, Kind::Ratio)?;
            if !(v > 0.0 && v < 1.0) {
                return Err(s.bad(k, show(&q), "a strain in (0, 1)"));
            }
            Ok(v)
        };
        let simple = match s.string("kinematics", "\"pure\" or \"simple\" shear")? {
            None | Some("pure") => false,
            Some("simple") => true,
            Some(k) => {
                return Err(s.bad(
                    "kinematics",
                    format!("{k:?}"),
                    "\"pure\" or \"simple\" shear",
                ))
            }
        };
        let stress_tolerance = match s.float("stress_tolerance", "a number")? {
            Some(t) => cx.range(
                &s.key("stress_tolerance"),
                t,
                1e-6,
                0.5,
                "a relative tolerance in [1e-6, 0.5]",
            )?,
            None => c.tol,
        };
        let unbalanced = match s.float("unbalanced", "a number")? {
            Some(u) => cx.range(
                &s.key("unbalanced"),
                u,
                1e-7,
                1.0,
                "an unbalanced-force ratio in [1e-7, 1]",
            )?,
            None => c.unbalanced,
        };
        let max_steps = match s.int("max_steps", "a number of steps ≥ 1")? {
            Some(m) if m < 1 => return Err(s.bad("max_steps", m, "a number of steps ≥ 1")),
            Some(m) => Some(m as u64),
            None => None,
        };
        let dir = |dflt: &str| -> Result<DMat3, ScenarioError> {
            let v = s
                .value("direction")
                .cloned()
                .unwrap_or_else(|| toml::Value::String(dflt.into()));
            direction(cx, &s.key("direction"), &v, dim)
        };
        let (kind, rate_pressure) = match kind.as_str() {
            "isotropic" => {
                let st = match s.value("stress") {
                    None => {
                        return Err(s.bad(
                            "stress",
                            "(missing)",
                            "a target stress, e.g. \"132 kPa\"",
                        ))
                    }
                    Some(toml::Value::String(t)) => cx.stress(
                        &s.key("stress"),
                        &Quantity::Text(t.clone()),
                        self.max_stress,
                    )?,
                    Some(v) => return Err(s.bad("stress", v, &Kind::Pressure.allowed())),
                };
                self.p_current = Some(st);
                self.p_scale = Some(st);
                (StageType::Isotropic { stress: st }, st)
            }
            "anisotropic" => {
                let stresses = principal_stresses(&s, dim, self.max_stress)?;
                let p = stresses[..dim.n()].iter().sum::<f64>() / dim.n() as f64;
                self.p_current = Some(p);
                self.p_scale = Some(p);
                (StageType::Anisotropic { stresses }, p)
            }
            "oedometer" => {
                let st = match s.quantity("stress")? {
                    None => {
                        return Err(s.bad(
                            "stress",
                            "(missing)",
                            "a target axial stress, e.g. \"100 kPa\"",
                        ))
                    }
                    Some(q) => cx.stress(&s.key("stress"), &q, self.max_stress)?,
                };
                let axes = if dim == Dim::Two {
                    "1 or 2"
                } else {
                    "1, 2 or 3"
                };
                let axis = match s.int("axis", axes)? {
                    None => 1,
                    Some(a) if a >= 1 && a <= dim.n() as i64 => (a - 1) as usize,
                    Some(a) => return Err(s.bad("axis", a, axes)),
                };
                self.p_current = None;
                self.p_scale = Some(st);
                (StageType::Oedometer { stress: st, axis }, st)
            }
            "shear" => {
                let p = mean(self.p_current)?;
                (
                    StageType::Shear {
                        direction: dir("compression")?,
                        mean_stress: p,
                        strain: strain("strain")?,
                        simple,
                    },
                    p,
                )
            }
            "triaxial" => {
                if dim == Dim::Two {
                    return Err(s.bad("type", "\"triaxial\"", "a 3D stage; in 2D use \"shear\""));
                }
                let undrained = drainage(&s)?;
                let lateral = match (s.string("lateral", LATERAL)?, undrained) {
                    (None, true) => Lateral::Undrained,
                    (Some(_), true) => {
                        return Err(s.bad(
                            "lateral",
                            "(given with drainage = \"undrained\")",
                            "no lateral condition on an undrained triaxial stage: its volume \
                             is held (ε22 = ε33 = −ε11/2)",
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
                        "no mean stress with lateral = \"constant\": σ22 and σ33 are held at \
                         their stage-start values and p rises with q",
                    ));
                }
                // Undrained stages hold the volume, not p: only the rate needs a stress scale.
                let p = match (undrained, self.p_current.or(self.p_scale)) {
                    (true, Some(scale)) => scale,
                    _ => mean(self.p_current)?,
                };
                let extension = match s.value("direction") {
                    None => false,
                    Some(toml::Value::String(d)) if d == "compression" => false,
                    Some(toml::Value::String(d)) if d == "extension" => true,
                    Some(v) => {
                        return Err(s.bad("direction", v, "\"compression\" or \"extension\""))
                    }
                };
                let (strain, axial) = match (s.value("strain"), s.value("axial_strain")) {
                    (Some(_), Some(_)) => {
                        return Err(s.bad(
                            "axial_strain",
                            "(given with strain)",
                            "one of strain (γoct) and axial_strain (|ε11|)",
                        ))
                    }
                    (None, Some(_)) => (strain("axial_strain")?, true),
                    _ => (strain("strain")?, false),
                };
                // Undrained or at constant cell pressure, p ends where the packing takes it.
                if lateral != Lateral::MeanStress {
                    self.p_current = None;
                }
                (
                    StageType::Triaxial {
                        mean_stress: p,
                        strain,
                        axial,
                        extension,
                        lateral,
                    },
                    p,
                )
            }
            "cyclic" => {
                let undrained = drainage(&s)?;
                // Undrained stages hold the volume, not p: only the rate needs a stress scale.
                let p = match (undrained, self.p_current.or(self.p_scale)) {
                    (true, Some(scale)) if s.value("mean_stress").is_none() => scale,
                    _ => mean(self.p_current)?,
                };
                let cycles = s
                    .int("cycles", "a number of cycles ≥ 1")?
                    .ok_or_else(|| s.bad("cycles", "(missing)", "a number of cycles ≥ 1"))?;
                if !(1..=1_000_000).contains(&cycles) {
                    return Err(s.bad("cycles", cycles, "a number of cycles in [1, 1e6]"));
                }
                let (until_ru, mut until_double_amplitude) = cyclic_until(&s)?;
                let amplitude = cyclic_amplitude(&s, self.max_stress)?;
                if !matches!(amplitude, CyclicAmplitude::Strain(_)) {
                    // A stress that can no longer be reached (liquefaction) must not cycle forever.
                    until_double_amplitude.get_or_insert(DEFAULT_DOUBLE_AMPLITUDE);
                }
                (
                    StageType::Cyclic {
                        direction: max_shear(dir("compression")?, dim),
                        mean_stress: p,
                        undrained,
                        until_ru,
                        until_double_amplitude,
                        amplitude,
                        cycles: cycles as u32,
                        simple,
                    },
                    p,
                )
            }
            "strain" => {
                let (increments, stress) = strain_path(&s, dim, self.max_stress)?;
                (
                    StageType::Strain { increments, stress },
                    self.p_current.unwrap_or(100e3),
                )
            }
            "yield-locus" => {
                let p = mean(self.p_current)?;
                yield_locus(&s, dim, p)?
            }
            "dynamic-properties" => {
                let undrained = drainage(&s)?;
                let p = mean(self.p_current)?;
                let cycles = match s.int("cycles", "a number of cycles in [2, 1000]")? {
                    None => DEFAULT_DYNAMIC_CYCLES,
                    Some(c) if (2..=1000).contains(&c) => c as u32,
                    Some(c) => return Err(s.bad("cycles", c, "a number of cycles in [2, 1000]")),
                };
                (
                    StageType::DynamicProperties(DynamicSpec {
                        amplitudes: amplitudes(&s)?,
                        cycles,
                        undrained,
                        direction: max_shear(dir("shear")?, dim),
                        simple: simple || s.value("kinematics").is_none(),
                        mean_stress: p,
                        rate: 0.0,
                        local_damping: match s.float("local_damping", "a number in [0, 1)")? {
                            None => None,
                            Some(a) if (0.0..1.0).contains(&a) => Some(a),
                            Some(a) => return Err(s.bad("local_damping", a, "a number in [0, 1)")),
                        },
                    }),
                    p,
                )
            }
            "stiffness" => {
                let increment = match s.quantity("increment")? {
                    None => 1e-6,
                    Some(q) => {
                        let x = cx.q(&s.key("increment"), &q, Kind::Ratio)?;
                        if !(1e-9..=1e-3).contains(&x) {
                            return Err(s.bad("increment", show(&q), "a strain in [1e-9, 1e-3]"));
                        }
                        x
                    }
                };
                (
                    StageType::Stiffness(StiffnessSpec {
                        increment,
                        steps: 100,
                        // Probes need a closer equilibrium than stage ends: 1e-4 unless given.
                        unbalanced: if s.value("unbalanced").is_some() {
                            unbalanced
                        } else {
                            1e-4
                        },
                        max_relax: max_steps.unwrap_or(50_000),
                    }),
                    self.p_current.unwrap_or(100e3),
                )
            }
            _ => unreachable!("the type was checked against TYPES"),
        };
        Ok(StageSpec {
            name: match s.string("name", "a name")? {
                Some(name) => name.to_string(),
                None => kind_name(&kind).to_string(),
            },
            kind,
            rate,
            rate_pressure,
            max_steps,
            stress_tolerance,
            unbalanced,
        })
    }
}

/// `drainage`: false for "drained" (the default), true for "undrained", which takes no
/// `mean_stress` (its volume is held and p is free).
fn drainage(s: &Keys) -> Result<bool, ScenarioError> {
    let undrained = match s.string("drainage", "\"drained\" or \"undrained\"")? {
        None | Some("drained") => false,
        Some("undrained") => true,
        Some(d) => {
            return Err(s.bad(
                "drainage",
                format!("{d:?}"),
                "\"drained\" (constant p) or \"undrained\" (constant volume)",
            ))
        }
    };
    if undrained && s.value("mean_stress").is_some() {
        return Err(s.bad(
            "mean_stress",
            "(given)",
            "no mean stress on an undrained stage: its volume is held and p is free",
        ));
    }
    Ok(undrained)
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

/// A direction of unit γ invariant rescaled to unit largest shear strain (the measure of cyclic
/// and dynamic-properties stages; the same in 2D).
fn max_shear(d: DMat3, dim: Dim) -> DMat3 {
    conbal_core::math::normalize_max_shear(&d, dim).unwrap_or(d)
}

/// What `lateral` of a triaxial stage allows.
const LATERAL: &str = "\"mean-stress\" (σ22 = σ33 servo-controlled so that p is constant) or \
                       \"constant\" (σ22, σ33 held at their stage-start values)";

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

/// The user-facing name of a stage type.
fn kind_name(k: &StageType) -> &'static str {
    match k {
        StageType::Isotropic { .. } => "isotropic",
        StageType::Anisotropic { .. } => "anisotropic",
        StageType::Oedometer { .. } => "oedometer",
        StageType::Shear { .. } => "shear",
        StageType::Triaxial { .. } => "triaxial",
        StageType::Strain { .. } => "strain",
        StageType::Cyclic { .. } => "cyclic",
        StageType::YieldLocus { .. } => "yield-locus",
        StageType::DynamicProperties(_) => "dynamic-properties",
        StageType::Stiffness(_) => "stiffness",
    }
}

/// The `stress` table of an `anisotropic` stage: every normal component of `dim`
/// (`{ s11 = "200 kPa", s22 = "100 kPa", s33 = "100 kPa" }`), each a compressive stress.
fn principal_stresses(s: &Keys, dim: Dim, max_stress: f64) -> Result<[f64; 3], ScenarioError> {
    let names: &[&str] = match dim {
        Dim::Two => &["s11", "s22"],
        Dim::Three => &["s11", "s22", "s33"],
    };
    let allowed = format!(
        "a table of the principal stresses {} along the cell's axes, e.g. {{ {} }}",
        names.join(", "),
        names
            .iter()
            .map(|n| format!("{n} = \"100 kPa\""))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let t = match s.value("stress") {
        Some(toml::Value::Table(t)) => t,
        None => return Err(s.bad("stress", "(missing)", &allowed)),
        Some(v) => return Err(s.bad("stress", v, &allowed)),
    };
    for k in t.keys() {
        if !names.contains(&k.as_str()) {
            return Err(s.bad(&format!("stress.{k}"), &t[k], &allowed));
        }
    }
    let mut out = [0.0; 3];
    for (a, n) in names.iter().enumerate() {
        let key = format!("stress.{n}");
        let v = t
            .get(*n)
            .ok_or_else(|| s.bad(&key, "(missing)", &allowed))?;
        out[a] =
            s.cx.stress(&s.key(&key), &quantity(s.cx, &s.key(&key), v)?, max_stress)?;
    }
    Ok(out)
}

/// The `increments` and `stress` tables of a `strain` stage.
#[allow(clippy::type_complexity)]
fn strain_path(
    s: &Keys,
    dim: Dim,
    max_stress: f64,
) -> Result<([f64; 6], [Option<f64>; 6]), ScenarioError> {
    let cx = s.cx;
    let incs = match s.value("increments") {
        Some(toml::Value::Table(t)) => t,
        None => {
            return Err(s.bad(
                "increments",
                "(missing)",
                "a table of strain increments, e.g. { e11 = 0.001 }",
            ))
        }
        Some(v) => {
            return Err(s.bad(
                "increments",
                v,
                "a table of strain increments, e.g. { e11 = 0.001 }",
            ))
        }
    };
    let mut inc = [0.0; 6];
    for (k, v) in incs {
        let key = format!("increments.{k}");
        let q = quantity(cx, &s.key(&key), v)?;
        let i = ["e11", "e22", "e33", "e12", "e13", "e23"]
            .iter()
            .position(|n| n == k)
            .ok_or_else(|| s.bad(&key, show(&q), "a component e11, e22, e33, e12, e13 or e23"))?;
        if !dim.has_component(i) {
            return Err(s.bad(
                &key,
                show(&q),
                "in-plane components only in 2D (e11, e22, e12)",
            ));
        }
        let x = cx.q(&s.key(&key), &q, Kind::Ratio)?;
        if x.abs() >= 1.0 {
            return Err(s.bad(&key, show(&q), "a strain increment of magnitude < 1"));
        }
        inc[i] = x;
    }
    let mut stress = [None; 6];
    match s.value("stress") {
        None => {}
        Some(toml::Value::Table(t)) => {
            for (k, v) in t {
                let key = format!("stress.{k}");
                let i = ["s11", "s22", "s33", "s12", "s13", "s23"]
                    .iter()
                    .position(|n| n == k)
                    .ok_or_else(|| s.bad(&key, v, "a component s11, s22, s33, s12, s13 or s23"))?;
                if inc[i] != 0.0 {
                    return Err(s.bad(&key, v, "a component without a strain increment"));
                }
                let q = match v {
                    toml::Value::String(t) => Quantity::Text(t.clone()),
                    _ => Quantity::Num(f64::NAN),
                };
                let v = cx.q(&s.key(&key), &q, Kind::Pressure)?;
                if v.abs() > max_stress {
                    return Err(s.bad(
                        &key,
                        v,
                        &format!("a stress of magnitude up to 1 % of the grain's shear modulus ({max_stress:.4e} Pa)"),
                    ));
                }
                stress[i] = Some(v);
            }
        }
        Some(v) => {
            return Err(s.bad(
                "stress",
                v,
                "a table of stress targets, e.g. { s22 = \"100 kPa\" }",
            ))
        }
    }
    if inc.iter().all(|x| *x == 0.0) {
        return Err(s.bad(
            "increments",
            "(all zero)",
            "at least one non-zero strain increment",
        ));
    }
    Ok((inc, stress))
}

/// The probes, criterion, plane and prestrain of a `yield-locus` stage at mean stress `p`.
fn yield_locus(s: &Keys, dim: Dim, p: f64) -> Result<(StageType, f64), ScenarioError> {
    let cx = s.cx;
    let probes = match s.int("probes", "a number of probes in [4, 360]")? {
        None => 16,
        Some(k) if (4..=360).contains(&k) => k as usize,
        Some(k) => return Err(s.bad("probes", k, "a number of probes in [4, 360]")),
    };
    let increment = match s.quantity("increment")? {
        None => 0.024e-2,
        Some(q) => {
            let v = cx.q(&s.key("increment"), &q, Kind::Ratio)?;
            if !(v > 0.0 && v < 0.1) {
                return Err(s.bad(
                    "increment",
                    show(&q),
                    "a yield strain increment in (0, 0.1), e.g. \"0.024 %\"",
                ));
            }
            v
        }
    };
    // The default plane: compression (triaxial in 3D) and shear γ12.
    let names: [toml::Value; 2] = ["compression".into(), "shear".into()];
    let plane_allowed = "two deviatoric directions, e.g. [\"compression\", \"shear\"]";
    let given = match s.value("plane") {
        None => names,
        Some(toml::Value::Array(v)) if v.len() == 2 => [v[0].clone(), v[1].clone()],
        Some(toml::Value::Array(v)) => {
            return Err(s.bad("plane", format!("{} directions", v.len()), plane_allowed))
        }
        Some(v) => return Err(s.bad("plane", v, plane_allowed)),
    };
    let d1 = direction(cx, &s.key("plane[1]"), &given[0], dim)?;
    let d2 = direction(cx, &s.key("plane[2]"), &given[1], dim)?;
    let plane = locus::plane(&d1, &d2, dim).ok_or_else(|| {
        s.bad(
            "plane",
            format!("[{}, {}]", given[0], given[1]),
            "two directions that are not parallel",
        )
    })?;
    let prestrain = match s.value("prestrain") {
        None => None,
        Some(toml::Value::Table(pr)) => {
            if let Some(k) = pr.keys().find(|k| *k != "direction" && *k != "levels") {
                return Err(s.bad(
                    &format!("prestrain.{k}"),
                    "(given)",
                    "`direction` and `levels` only",
                ));
            }
            let dk = "prestrain.direction";
            let dv = pr
                .get("direction")
                .ok_or_else(|| s.bad(dk, "(missing)", "a direction, e.g. \"compression\""))?;
            let d = direction(cx, &s.key(dk), dv, dim)?;
            let c = locus::plane_coords(&plane, &d, dim);
            if c[0].hypot(c[1]) < 1e-6 {
                return Err(s.bad(dk, dv, "a direction with a component in the probing plane"));
            }
            let lk = "prestrain.levels";
            let levels_allowed = "levels, e.g. [\"0.98 %\", \"2.33 %\"]";
            let qs = match pr.get("levels") {
                Some(toml::Value::Array(a)) => a,
                Some(v) => return Err(s.bad(lk, v, levels_allowed)),
                None => return Err(s.bad(lk, "(missing)", levels_allowed)),
            };
            if qs.is_empty() {
                return Err(s.bad(lk, "[]", "at least one prestrain level"));
            }
            let mut levels = Vec::new();
            for v in qs {
                let q = quantity(cx, &s.key(lk), v)?;
                let x = cx.q(&s.key(lk), &q, Kind::Ratio)?;
                let last = levels.last().copied().unwrap_or(0.0);
                if !(x > last && x < 1.0) {
                    return Err(s.bad(
                        lk,
                        show(&q),
                        "increasing strains in (0, 1), each above the one before",
                    ));
                }
                if x <= 2.0 * increment {
                    return Err(s.bad(
                        lk,
                        show(&q),
                        "a level above twice the increment (the unloading)",
                    ));
                }
                levels.push(x);
            }
            Some(Prestrain {
                direction: d,
                levels,
            })
        }
        Some(v) => {
            return Err(s.bad(
                "prestrain",
                v,
                "a table { direction = ..., levels = [...] }",
            ))
        }
    };
    Ok((
        StageType::YieldLocus {
            probes,
            increment,
            plane,
            mean_stress: p,
            prestrain,
        },
        p,
    ))
}

/// A deviatoric direction: a name or a table of strain components, normalized to unit shear
/// invariant.
pub(crate) fn direction(
    cx: &Ctx,
    key: &str,
    v: &toml::Value,
    dim: Dim,
) -> Result<DMat3, ScenarioError> {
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
