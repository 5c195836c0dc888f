//! Stress-path control (step 1 of the flow): a controller turns per-component targets into the
//! cell's velocity gradient L for the next step.
//!
//! Each of the six components (Voigt order 11, 22, 33, 12, 13, 23) is driven either by a strain
//! rate or by a stress target; `HoldMean` components share the stress that keeps the mean stress at
//! its target (triaxial paths at constant p); a volumetric servo can add an isotropic rate to the
//! rate-driven normal components to hold p (shear at constant p). Servo law (docs/physics.md, "Loading programmes"): strain
//! increment per step = gain × (target − measured) / K, with K the current affine stiffness of that
//! component, Σ k_n l_a² / V, and a cap on the rate. All strains and stresses are compression
//! positive; L is tension positive (ẋ = L x), so the symmetric part of L is −ε̇.

use crate::math::{set, Dim, VOIGT};
use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

/// How one component of the cell is driven.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Component {
    /// Prescribed strain rate (1/s, compression positive; shear components are tensor rates ε̇ab).
    Rate(f64),
    /// Servo to a stress target (Pa, compression positive).
    Stress(f64),
    /// Servo, sharing with the other `HoldMean` normal components the stress that keeps p at
    /// [`ControlSpec::mean_stress`].
    HoldMean,
}

/// The full control of a step: data, not flags.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ControlSpec {
    /// Mode of each Voigt component (11, 22, 33, 12, 13, 23).
    pub components: [Component; 6],
    /// Target mean stress p (Pa) for `HoldMean` components and for the volumetric servo.
    pub mean_stress: Option<f64>,
    /// Adds an isotropic strain rate to all rate-driven normal components to hold p.
    pub volumetric_servo: bool,
    /// Cap on the magnitude of any servo-computed strain rate (1/s).
    pub max_rate: f64,
    /// Servo gain: fraction of the affine estimate of the needed strain applied per step.
    pub gain: f64,
    /// Simple shear: a rate-driven shear component ab is applied as L_ab = −2ε̇ab, L_ba = 0
    /// (with spin) instead of the symmetric pure-shear gradient.
    pub simple_shear: bool,
}

impl ControlSpec {
    /// Every component at zero strain rate (a fixed cell).
    pub fn fixed() -> ControlSpec {
        ControlSpec {
            components: [Component::Rate(0.0); 6],
            mean_stress: None,
            volumetric_servo: false,
            max_rate: 0.0,
            gain: 0.0,
            simple_shear: false,
        }
    }

    /// Velocity gradient for the next step from the measured stress, the current servo stiffness
    /// `stiff` (Pa per unit strain, Voigt order) and the step `dt`.
    pub fn velocity_gradient(&self, dim: Dim, stress: &DMat3, stiff: &[f64; 6], dt: f64) -> DMat3 {
        let sig = |c: usize| {
            let (a, b) = VOIGT[c];
            stress.col(b)[a]
        };
        let servo = |target: f64, measured: f64, k: f64| -> f64 {
            let r = if k > 0.0 {
                self.gain * (target - measured) / (k * dt)
            } else {
                (target - measured).signum() * self.max_rate
            };
            r.clamp(-self.max_rate, self.max_rate)
        };
        let normals: &[usize] = match dim {
            Dim::Three => &[0, 1, 2],
            Dim::Two => &[0, 1],
        };
        let nd = normals.len() as f64;
        // Shared target of HoldMean components: d p − Σ other normal stresses, split evenly.
        let hold_target = self.mean_stress.map(|p| {
            let (mut other, mut count) = (0.0, 0.0);
            for &c in normals {
                if self.components[c] == Component::HoldMean {
                    count += 1.0;
                } else {
                    other += sig(c);
                }
            }
            if count > 0.0 {
                (nd * p - other) / count
            } else {
                p
            }
        });
        let mut rate = [0.0; 6];
        for c in 0..6 {
            if !dim.has_component(c) {
                continue;
            }
            rate[c] = match self.components[c] {
                Component::Rate(r) => r,
                Component::Stress(t) => servo(t, sig(c), stiff[c]),
                Component::HoldMean => servo(hold_target.unwrap_or(0.0), sig(c), stiff[c]),
            };
        }
        if self.volumetric_servo {
            if let Some(p_t) = self.mean_stress {
                let p: f64 = normals.iter().map(|&c| sig(c)).sum::<f64>() / nd;
                let k: f64 = normals.iter().map(|&c| stiff[c]).sum::<f64>() / nd;
                let rv = servo(p_t, p, k);
                for &c in normals {
                    if matches!(self.components[c], Component::Rate(_)) {
                        rate[c] += rv;
                    }
                }
            }
        }
        let mut l = DMat3::ZERO;
        for c in 0..6 {
            let (a, b) = VOIGT[c];
            if a == b {
                set(&mut l, a, a, -rate[c]);
            } else if self.simple_shear && matches!(self.components[c], Component::Rate(_)) {
                set(&mut l, a, b, -2.0 * rate[c]);
            } else {
                set(&mut l, a, b, -rate[c]);
                set(&mut l, b, a, -rate[c]);
            }
        }
        if dim == Dim::Two {
            l.z_axis = DVec3::ZERO;
            l.x_axis.z = 0.0;
            l.y_axis.z = 0.0;
        }
        l
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn hold_mean_targets_complement() {
        // Triaxial: σ11 = 130 kPa measured, p = 100 kPa → σ22 = σ33 target = (300 − 130)/2 = 85 kPa.
        let mut c = ControlSpec::fixed();
        c.components[1] = Component::HoldMean;
        c.components[2] = Component::HoldMean;
        c.mean_stress = Some(100e3);
        c.gain = 1.0;
        c.max_rate = 1e9;
        let s = DMat3::from_diagonal(DVec3::new(130e3, 85e3, 95e3));
        let l = c.velocity_gradient(Dim::Three, &s, &[1e8; 6], 1.0);
        assert_eq!(l.y_axis.y, 0.0);
        // 33 is 10 kPa above its target: it must extend (L33 > 0) by 10e3/1e8.
        assert!((l.z_axis.z - 1e-4).abs() < 1e-15);
    }
}
