//! `[[stage]]` tables. Each stage type is one module of this one, which owns its keys, their
//! parsing and validation, and its conversion to the engine's [`StageKind`]; its behaviour (its
//! control, end rule and progress) is in `conbal_core::program`. A key that does not belong to
//! the stage's type is an error naming the key and the type, so a misplaced key is never
//! silently ignored. Validation is complete here; turning a stage into the engine's [`Stage`]
//! only sets rates from inertial numbers, which need the packing's mean diameter.

mod anisotropic;
mod cyclic;
mod dynamic;
mod isotropic;
mod keys;
mod oedometer;
mod shear;
mod stiffness;
mod strain;
mod triaxial;
mod yield_locus;

pub use cyclic::DEFAULT_DOUBLE_AMPLITUDE;
pub use dynamic::{default_amplitudes, DEFAULT_DYNAMIC_CYCLES};
use keys::Keys;

use crate::ctx::Ctx;
use crate::sections::control::Control;
use crate::units::Kind;
use crate::ScenarioError;
use conbal_core::math::Dim;
use conbal_core::program::{EndRule, Stage, StageKind};

/// Keys every stage type takes.
const COMMON: [&str; 4] = ["type", "name", "rate", "inertial_number"];

/// What a stage type's parser gives: the engine's stage (its rate still unset) and the mean
/// stress (Pa) that sets its rate from an inertial number.
type Parsed = Result<(StageKind, f64), ScenarioError>;

/// One stage type as users write it: its name, its own keys (beyond [`COMMON`]) and its
/// parser, which validates them and updates the [`Chain`] it passes on.
pub(crate) struct TypeDef {
    name: &'static str,
    keys: &'static [&'static str],
    parse: fn(&Keys, &mut Chain) -> Parsed,
}

/// The stage types, in the order error messages list them.
static TYPES: [TypeDef; 10] = [
    isotropic::TYPE,
    anisotropic::TYPE,
    oedometer::TYPE,
    shear::TYPE,
    triaxial::TYPE,
    strain::TYPE,
    cyclic::TYPE,
    yield_locus::TYPE,
    dynamic::TYPE,
    stiffness::TYPE,
];

/// How a stage's strain rate is set.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Rate {
    /// Given (1/s).
    Given(f64),
    /// From an inertial number I: γ̇ = I √(p/ρ) / d, d the packing's mean diameter.
    Inertial(f64),
}

/// One validated `[[stage]]`.
#[derive(Clone, Debug, PartialEq)]
pub struct StageSpec {
    /// Name used in outputs.
    pub name: String,
    /// What it does, validated, in SI units; its rate is set by [`StageSpec::to_stage`].
    pub kind: StageKind,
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
        let mut kind = self.kind.clone();
        let max_rate = kind.set_rate(r);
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
        let def = type_of(&s)?;
        for k in t.keys() {
            if !COMMON.contains(&k.as_str()) && !def.keys.contains(&k.as_str()) {
                let keys: Vec<&str> = COMMON[1..].iter().chain(def.keys).copied().collect();
                return Err(ScenarioError::ForeignKey {
                    file: cx.file.to_string(),
                    key: s.key(k),
                    kind: def.name.to_string(),
                    keys: keys.join(", "),
                });
            }
        }
        let c = self.control;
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
        let unbalanced = s.unbalanced()?.unwrap_or(c.unbalanced);
        let max_steps = s.max_steps()?;
        let (kind, rate_pressure) = (def.parse)(&s, self)?;
        Ok(StageSpec {
            name: match s.string("name", "a name")? {
                Some(name) => name.to_string(),
                None => kind.name().to_string(),
            },
            kind,
            rate,
            rate_pressure,
            max_steps,
            stress_tolerance,
            unbalanced,
        })
    }

    /// The stage's `mean_stress`, or the one the stages before set (an error naming the key
    /// when none did).
    fn mean(&self, s: &Keys) -> Result<f64, ScenarioError> {
        match s.quantity("mean_stress")? {
            Some(q) => self.cx.stress(&s.key("mean_stress"), &q, self.max_stress),
            None => self.p_current.ok_or_else(|| {
                s.bad(
                    "mean_stress",
                    "(missing)",
                    if self.p_scale.is_some() {
                        "a mean stress: the oedometer stage before sets none (its p follows from \
                         K0)"
                    } else {
                        "a mean stress; no earlier stage sets one"
                    },
                )
            }),
        }
    }
}

/// The stage's `type`, looked up in [`TYPES`] (an error listing them otherwise).
fn type_of(s: &Keys) -> Result<&'static TypeDef, ScenarioError> {
    let one_of = format!(
        "one of {}",
        TYPES
            .iter()
            .map(|t| format!("{:?}", t.name))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let kind = match s.value("type") {
        None => return Err(s.bad("type", "(missing)", &one_of)),
        Some(toml::Value::String(k)) => k,
        Some(v) => return Err(s.bad("type", v, &one_of)),
    };
    TYPES
        .iter()
        .find(|t| t.name == kind)
        .ok_or_else(|| s.bad("type", format!("{kind:?}"), &one_of))
}
