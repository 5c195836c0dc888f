//! Reading one `[[stage]]` table: its keys named `stage[N].key` in every error, with the
//! readers the stage types share (a strain, a direction, the kinematics, the drainage).

use crate::ctx::Ctx;
use crate::units::{show, Kind, Quantity};
use crate::ScenarioError;
use conbal_core::glam::DMat3;
use conbal_core::math::{set, Dim};
use conbal_core::program::normalize_direction;

/// The keys of one `[[stage]]` table, named `stage[N].key`.
pub(crate) struct Keys<'a> {
    /// The file's context (its name, the unit parser).
    pub(crate) cx: &'a Ctx<'a>,
    /// The table.
    pub(crate) t: &'a toml::Table,
    /// The stage's number in the file, from 1.
    pub(crate) n: usize,
}

impl Keys<'_> {
    /// The key's full name, `stage[N].key`.
    pub(crate) fn key(&self, k: &str) -> String {
        format!("stage[{}].{k}", self.n)
    }

    /// An error naming the key, the value and what is allowed.
    pub(crate) fn bad(&self, k: &str, v: impl std::fmt::Display, allowed: &str) -> ScenarioError {
        self.cx.bad(&self.key(k), v, allowed)
    }

    /// The key's value, if given.
    pub(crate) fn value(&self, k: &str) -> Option<&toml::Value> {
        self.t.get(k)
    }

    /// The key as a quantity (a number or a string with a unit), if given.
    pub(crate) fn quantity(&self, k: &str) -> Result<Option<Quantity>, ScenarioError> {
        self.value(k)
            .map(|v| quantity(self.cx, &self.key(k), v))
            .transpose()
    }

    /// The key as a plain number, if given.
    pub(crate) fn float(&self, k: &str, what: &str) -> Result<Option<f64>, ScenarioError> {
        self.value(k)
            .map(|v| {
                v.as_float()
                    .or_else(|| v.as_integer().map(|i| i as f64))
                    .ok_or_else(|| self.bad(k, v, what))
            })
            .transpose()
    }

    /// The key as an integer, if given.
    pub(crate) fn int(&self, k: &str, what: &str) -> Result<Option<i64>, ScenarioError> {
        self.value(k)
            .map(|v| v.as_integer().ok_or_else(|| self.bad(k, v, what)))
            .transpose()
    }

    /// The key as a string, if given.
    pub(crate) fn string(&self, k: &str, what: &str) -> Result<Option<&str>, ScenarioError> {
        self.value(k)
            .map(|v| v.as_str().ok_or_else(|| self.bad(k, v, what)))
            .transpose()
    }

    /// A required strain in (0, 1).
    pub(crate) fn strain(&self, k: &str) -> Result<f64, ScenarioError> {
        let q = self
            .quantity(k)?
            .ok_or_else(|| self.bad(k, "(missing)", "a strain, e.g. 0.01 or \"1 %\""))?;
        let v = self.cx.q(&self.key(k), &q, Kind::Ratio)?;
        if !(v > 0.0 && v < 1.0) {
            return Err(self.bad(k, show(&q), "a strain in (0, 1)"));
        }
        Ok(v)
    }

    /// `kinematics`: false for pure shear (the default), true for simple shear (with spin).
    pub(crate) fn simple(&self) -> Result<bool, ScenarioError> {
        let allowed = "\"pure\" or \"simple\" shear";
        match self.string("kinematics", allowed)? {
            None | Some("pure") => Ok(false),
            Some("simple") => Ok(true),
            Some(k) => Err(self.bad("kinematics", format!("{k:?}"), allowed)),
        }
    }

    /// `direction`, or the named direction `dflt`, normalized to unit γ invariant.
    pub(crate) fn direction(&self, dflt: &str, dim: Dim) -> Result<DMat3, ScenarioError> {
        let v = self
            .value("direction")
            .cloned()
            .unwrap_or_else(|| toml::Value::String(dflt.into()));
        direction(self.cx, &self.key("direction"), &v, dim)
    }

    /// `drainage`: false for "drained" (the default), true for "undrained", which takes no
    /// `mean_stress` (its volume is held and p is free).
    pub(crate) fn drainage(&self) -> Result<bool, ScenarioError> {
        let undrained = match self.string("drainage", "\"drained\" or \"undrained\"")? {
            None | Some("drained") => false,
            Some("undrained") => true,
            Some(d) => {
                return Err(self.bad(
                    "drainage",
                    format!("{d:?}"),
                    "\"drained\" (constant p) or \"undrained\" (constant volume)",
                ))
            }
        };
        if undrained && self.value("mean_stress").is_some() {
            return Err(self.bad(
                "mean_stress",
                "(given)",
                "no mean stress on an undrained stage: its volume is held and p is free",
            ));
        }
        Ok(undrained)
    }

    /// `unbalanced`, the unbalanced-force ratio of the stage's equilibrium, if given.
    pub(crate) fn unbalanced(&self) -> Result<Option<f64>, ScenarioError> {
        self.float("unbalanced", "a number")?
            .map(|u| {
                self.cx.range(
                    &self.key("unbalanced"),
                    u,
                    1e-7,
                    1.0,
                    "an unbalanced-force ratio in [1e-7, 1]",
                )
            })
            .transpose()
    }

    /// `max_steps`, the stage's step limit, if given.
    pub(crate) fn max_steps(&self) -> Result<Option<u64>, ScenarioError> {
        match self.int("max_steps", "a number of steps ≥ 1")? {
            Some(m) if m < 1 => Err(self.bad("max_steps", m, "a number of steps ≥ 1")),
            Some(m) => Ok(Some(m as u64)),
            None => Ok(None),
        }
    }
}

/// A value as a [`Quantity`]: a number, or a string with a unit.
pub(crate) fn quantity(cx: &Ctx, key: &str, v: &toml::Value) -> Result<Quantity, ScenarioError> {
    match v {
        toml::Value::String(s) => Ok(Quantity::Text(s.clone())),
        toml::Value::Float(x) => Ok(Quantity::Num(*x)),
        toml::Value::Integer(i) => Ok(Quantity::Num(*i as f64)),
        _ => Err(cx.bad(key, v, "a number or a quantity with a unit, e.g. \"1 %\"")),
    }
}

/// A direction of unit γ invariant rescaled to unit largest shear strain (the measure of cyclic
/// and dynamic-properties stages; the same in 2D).
pub(crate) fn max_shear(d: DMat3, dim: Dim) -> DMat3 {
    conbal_core::math::normalize_max_shear(&d, dim).unwrap_or(d)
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
