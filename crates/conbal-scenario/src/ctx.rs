//! Validation helpers shared by the sections: the file being read, and checks that turn a bad
//! value into a [`ScenarioError`] naming the key, the value and what is allowed.

use crate::units::{show, to_si, Kind, Quantity};
use crate::ScenarioError;

/// The scenario being validated.
pub(crate) struct Ctx<'a> {
    pub(crate) file: &'a str,
}

impl Ctx<'_> {
    /// The error for `key` = `value`, which is not `allowed`.
    pub(crate) fn bad(
        &self,
        key: &str,
        value: impl std::fmt::Display,
        allowed: &str,
    ) -> ScenarioError {
        ScenarioError::Invalid {
            file: self.file.to_string(),
            key: key.to_string(),
            value: value.to_string(),
            allowed: allowed.to_string(),
        }
    }
    /// A quantity of `kind` in SI units, finite.
    pub(crate) fn q(&self, key: &str, q: &Quantity, kind: Kind) -> Result<f64, ScenarioError> {
        let v = to_si(q, kind).map_err(|a| self.bad(key, show(q), &a))?;
        if !v.is_finite() {
            return Err(self.bad(key, show(q), "a finite number"));
        }
        Ok(v)
    }
    /// A positive quantity of `kind` in SI units.
    pub(crate) fn positive(
        &self,
        key: &str,
        q: &Quantity,
        kind: Kind,
    ) -> Result<f64, ScenarioError> {
        let v = self.q(key, q, kind)?;
        if v <= 0.0 {
            return Err(self.bad(key, show(q), "a positive value"));
        }
        Ok(v)
    }
    /// A stress target (Pa): positive, and at most `max`, 1 % of the grain's shear modulus (beyond,
    /// Hertz overlaps are no longer small and the targets no longer soil stresses).
    pub(crate) fn stress(&self, key: &str, q: &Quantity, max: f64) -> Result<f64, ScenarioError> {
        let v = self.positive(key, q, Kind::Pressure)?;
        if v > max {
            return Err(self.bad(
                key,
                show(q),
                &format!(
                    "a stress up to 1 % of the grain's shear modulus ({max:.4e} Pa): beyond it \
                     contact overlaps are not small"
                ),
            ));
        }
        Ok(v)
    }

    /// A finite number in [lo, hi].
    pub(crate) fn range(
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
