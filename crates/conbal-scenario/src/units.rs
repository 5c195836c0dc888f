//! Quantities with units in values: "30 GPa", "132 kPa", "0.5 mm", "1 %".

use serde::Deserialize;

/// A scenario value that is a number or a string with a unit.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum Quantity {
    /// A bare number (SI, or dimensionless).
    Num(f64),
    /// A number with a unit, e.g. "30 GPa".
    Text(String),
}

/// Physical dimension of a quantity, with its accepted units (factor to SI).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// m.
    Length,
    /// Pa.
    Pressure,
    /// N.
    Force,
    /// kg/m³.
    Density,
    /// s.
    Time,
    /// 1/s.
    Rate,
    /// N/m.
    Stiffness,
    /// Dimensionless; "%" allowed.
    Ratio,
    /// rad.
    Angle,
}

impl Kind {
    /// Every kind, for a quantity whose kind is not known beforehand ([`any_to_si`]).
    pub const ALL: [Kind; 9] = [
        Kind::Length,
        Kind::Pressure,
        Kind::Force,
        Kind::Density,
        Kind::Time,
        Kind::Rate,
        Kind::Stiffness,
        Kind::Ratio,
        Kind::Angle,
    ];

    fn units(self) -> &'static [(&'static str, f64)] {
        match self {
            Kind::Length => &[
                ("m", 1.0),
                ("cm", 1e-2),
                ("mm", 1e-3),
                ("um", 1e-6),
                ("µm", 1e-6),
                ("nm", 1e-9),
            ],
            Kind::Pressure => &[("Pa", 1.0), ("kPa", 1e3), ("MPa", 1e6), ("GPa", 1e9)],
            Kind::Force => &[
                ("N", 1.0),
                ("mN", 1e-3),
                ("kN", 1e3),
                ("uN", 1e-6),
                ("µN", 1e-6),
            ],
            Kind::Density => &[
                ("kg/m3", 1.0),
                ("kg/m^3", 1.0),
                ("kg/m³", 1.0),
                ("g/cm3", 1e3),
                ("g/cm^3", 1e3),
            ],
            Kind::Time => &[
                ("s", 1.0),
                ("ms", 1e-3),
                ("us", 1e-6),
                ("µs", 1e-6),
                ("ns", 1e-9),
            ],
            Kind::Rate => &[("/s", 1.0), ("1/s", 1.0), ("s^-1", 1.0)],
            Kind::Stiffness => &[("N/m", 1.0), ("kN/m", 1e3), ("MN/m", 1e6), ("GN/m", 1e9)],
            Kind::Ratio => &[("%", 1e-2), ("", 1.0)],
            Kind::Angle => &[
                ("rad", 1.0),
                ("mrad", 1e-3),
                ("urad", 1e-6),
                ("µrad", 1e-6),
                ("deg", std::f64::consts::PI / 180.0),
                ("°", std::f64::consts::PI / 180.0),
            ],
        }
    }
    fn example(self) -> &'static str {
        match self {
            Kind::Length => "\"0.5 mm\"",
            Kind::Pressure => "\"132 kPa\"",
            Kind::Force => "\"1 N\"",
            Kind::Density => "\"2500 kg/m3\"",
            Kind::Time => "\"1e-7 s\"",
            Kind::Rate => "\"0.5 /s\"",
            Kind::Stiffness => "\"1e6 N/m\"",
            Kind::Ratio => "0.01 or \"1 %\"",
            Kind::Angle => "\"1e-3 rad\"",
        }
    }
    /// Human-readable list of accepted units.
    pub fn allowed(self) -> String {
        let u: Vec<&str> = self
            .units()
            .iter()
            .map(|(u, _)| *u)
            .filter(|u| !u.is_empty())
            .collect();
        format!(
            "a number with a unit ({}), e.g. {}",
            u.join(", "),
            self.example()
        )
    }
}

/// Converts a quantity to SI; the error is what is allowed.
pub fn to_si(q: &Quantity, kind: Kind) -> Result<f64, String> {
    match q {
        Quantity::Num(v) => {
            if kind == Kind::Ratio {
                Ok(*v)
            } else {
                Err(kind.allowed())
            }
        }
        Quantity::Text(s) => {
            // "e" may start a unit only if it is not an exponent; our units never start with e.
            let (v, unit) = split_unit(s).ok_or_else(|| kind.allowed())?;
            for (u, f) in kind.units() {
                if *u == unit {
                    return Ok(v * f);
                }
            }
            Err(kind.allowed())
        }
    }
}

/// The SI value of a number with any of the units above ("70 %" → 0.7, "100 kPa" → 1e5), or
/// `None` when `text` is not one (a name such as "toyoura"); a study's numeric columns.
pub fn any_to_si(text: &str) -> Option<f64> {
    // Per cent by a division, so that "70 %" shows as 0.7 (70 × 0.01 is 0.7000000000000001).
    if let Some((v, "%")) = split_unit(text) {
        return Some(v / 100.0);
    }
    let q = Quantity::Text(text.to_string());
    Kind::ALL.iter().find_map(|&k| to_si(&q, k).ok())
}

/// Splits a number with a unit into the number and the unit as written ("20 GPa" → (20,
/// "GPa"), "0.3" → (0.3, "")), or `None` when `text` does not start with a number.
pub fn split_unit(text: &str) -> Option<(f64, &str)> {
    let t = text.trim();
    let split = t
        .char_indices()
        .find(|(_, c)| !(c.is_ascii_digit() || matches!(c, '.' | '-' | '+' | 'e' | 'E')))
        .map(|(i, _)| i)
        .unwrap_or(t.len());
    let (num, unit) = t.split_at(split);
    Some((num.trim().parse().ok()?, unit.trim()))
}

/// Shows a quantity as the user wrote it.
pub fn show(q: &Quantity) -> String {
    match q {
        Quantity::Num(v) => format!("{v}"),
        Quantity::Text(s) => format!("{s:?}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn parses_units() {
        let t = |s: &str| Quantity::Text(s.into());
        assert_eq!(to_si(&t("30 GPa"), Kind::Pressure).unwrap(), 30e9);
        assert_eq!(to_si(&t("0.5 mm"), Kind::Length).unwrap(), 0.5e-3);
        assert_eq!(to_si(&t("0.97 µm"), Kind::Length).unwrap(), 0.97e-6);
        assert_eq!(to_si(&t("1 %"), Kind::Ratio).unwrap(), 0.01);
        assert_eq!(to_si(&t("2500 kg/m3"), Kind::Density).unwrap(), 2500.0);
        assert!(to_si(&t("30 GPa"), Kind::Length).is_err());
        assert!(to_si(&Quantity::Num(3.0), Kind::Length).is_err());
        assert_eq!(any_to_si("70 %"), Some(0.7));
        assert_eq!(any_to_si("100 kPa"), Some(1e5));
        assert_eq!(any_to_si("20 deg"), Some(20f64.to_radians()));
        assert_eq!(any_to_si("toyoura"), None);
        assert_eq!(split_unit("20 GPa"), Some((20.0, "GPa")));
        assert_eq!(split_unit(" 0.3 "), Some((0.3, "")));
        assert_eq!(split_unit("abc"), None);
    }
}
