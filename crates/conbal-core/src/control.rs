//! Stress-path control (step 1 of the flow): a controller turns per-component targets into the
//! cell's velocity gradient L for the next step.
//!
//! Each of the six components (Voigt order 11, 22, 33, 12, 13, 23) is driven either by a strain
//! rate or by a stress target; `HoldMean` components share the stress that keeps the mean stress at
//! its target (triaxial paths at constant p); a volumetric servo can add an isotropic rate to the
//! rate-driven normal components to hold p (shear at constant p). Servo law (docs/physics.md,
//! "Loading programmes"): a proportional–integral servo, strain increment per step
//! = (gain × e + integral gain × Σ e) / K, with e = target − measured, Σ e the error accumulated
//! over the stage's steps ([`ServoMemory`]), K the current affine stiffness of that component,
//! Σ k_n l_a² / V, and a cap on the rate. The integral removes the lag of a proportional servo
//! behind a target that the imposed strain keeps pushing away (a stress ramp), which otherwise
//! holds p a few per cent off at fast rates. All strains and stresses are compression
//! positive; L is tension positive (ẋ = L x), so the symmetric part of L is −ε̇.

use crate::math::{set, Dim, VOIGT};
use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};

/// Default servo gain: at 0.2 a stress error is mostly removed within some 10 to 20 steps
/// (the actual stiffness of a packing is a fraction of the affine one), fast enough to follow the
/// reversals of cyclic shear and stable from loose compaction to peak strength.
pub const DEFAULT_GAIN: f64 = 0.2;

/// Default integral gain for a proportional `gain`: gain²/8, which keeps the proportional–integral
/// pair damped (damping ratio √(2α) for an actual-to-affine stiffness ratio α; about 0.45 at
/// α = 0.1, overdamped at α ≥ 0.5).
pub fn default_integral_gain(gain: f64) -> f64 {
    gain * gain / 8.0
}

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

/// The servo's memory across the steps of a stage: the accumulated stress error (Pa, summed
/// over steps) of each Voigt component and of the mean stress, for the integral action.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ServoMemory {
    /// Σ (target − measured) of each component's servo (Pa).
    pub sum: [f64; 6],
    /// Σ (p target − p) of the volumetric servo (Pa).
    pub mean: f64,
}

impl ServoMemory {
    /// Whether every sum is finite.
    pub fn is_finite(&self) -> bool {
        self.mean.is_finite() && self.sum.iter().all(|x| x.is_finite())
    }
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
    /// Integral gain: fraction of the accumulated error (the sum of the per-step errors, Pa)
    /// applied per step, in the same affine units as `gain`.
    pub integral_gain: f64,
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
            integral_gain: 0.0,
            simple_shear: false,
        }
    }

    /// Velocity gradient for the next step from the measured stress, the current servo stiffness
    /// `stiff` (Pa per unit strain, Voigt order) and the step `dt`; adds this step's errors to
    /// `memory`.
    pub fn velocity_gradient(
        &self,
        dim: Dim,
        stress: &DMat3,
        stiff: &[f64; 6],
        dt: f64,
        memory: &mut ServoMemory,
    ) -> DMat3 {
        let sig = |c: usize| {
            let (a, b) = VOIGT[c];
            stress.col(b)[a]
        };
        // Proportional–integral servo; the error is accumulated only while the rate is not at
        // its cap, or when it pulls the rate back from the cap (no wind-up).
        let servo = |target: f64, measured: f64, k: f64, acc: &mut f64| -> f64 {
            let e = target - measured;
            if k > 0.0 {
                let r = (self.gain * e + self.integral_gain * (*acc + e)) / (k * dt);
                if r.abs() <= self.max_rate || e.signum() != r.signum() {
                    *acc += e;
                }
                r.clamp(-self.max_rate, self.max_rate)
            } else if e != 0.0 {
                e.signum() * self.max_rate
            } else {
                0.0
            }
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
                Component::Stress(t) => servo(t, sig(c), stiff[c], &mut memory.sum[c]),
                Component::HoldMean => servo(
                    hold_target.unwrap_or(0.0),
                    sig(c),
                    stiff[c],
                    &mut memory.sum[c],
                ),
            };
        }
        if self.volumetric_servo {
            if let Some(p_t) = self.mean_stress {
                let p: f64 = normals.iter().map(|&c| sig(c)).sum::<f64>() / nd;
                let k: f64 = normals.iter().map(|&c| stiff[c]).sum::<f64>() / nd;
                let rv = servo(p_t, p, k, &mut memory.mean);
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
        let l = c.velocity_gradient(Dim::Three, &s, &[1e8; 6], 1.0, &mut ServoMemory::default());
        assert_eq!(l.y_axis.y, 0.0);
        // 33 is 10 kPa above its target: it must extend (L33 > 0) by 10e3/1e8.
        assert!((l.z_axis.z - 1e-4).abs() < 1e-15);
    }

    /// A model plant, σ ← σ + α K Δε + d per step (α = 0.5 of the affine stiffness K, a drift d):
    /// a proportional servo settles where its correction balances the drift, e = −d / (α g); the
    /// proportional–integral one at zero. With the rate at its cap the error sum stops growing.
    #[test]
    fn integral_action_removes_the_lag_behind_a_ramp() {
        let (k, alpha, drift, target) = (1e8, 0.5, 100.0, 1e5);
        let settle = |integral_gain: f64, max_rate: f64| {
            let mut c = ControlSpec::fixed();
            c.components[0] = Component::Stress(target);
            c.gain = 0.2;
            c.integral_gain = integral_gain;
            c.max_rate = max_rate;
            let mut m = ServoMemory::default();
            let mut sigma = target;
            let mut sums = Vec::new();
            for _ in 0..5000 {
                let s = DMat3::from_diagonal(DVec3::new(sigma, 0.0, 0.0));
                let l = c.velocity_gradient(Dim::Three, &s, &[k; 6], 1.0, &mut m);
                sigma += alpha * k * (-l.x_axis.x) + drift;
                sums.push(m.sum[0]);
            }
            (target - sigma, sums)
        };
        let (e_p, _) = settle(0.0, 1.0);
        let lag = -drift / (alpha * 0.2);
        assert!((e_p - lag).abs() < 1e-6 * lag.abs(), "{e_p} vs {lag}");
        let (e_pi, _) = settle(default_integral_gain(0.2), 1.0);
        assert!(e_pi.abs() < 1e-6, "{e_pi}");
        // A cap below the drift's rate (drift / (α K) = 2e-6 per step): saturated, no wind-up.
        let (e_cap, sums) = settle(default_integral_gain(0.2), 1e-6);
        assert!(e_cap < -1e5, "the drift wins at the cap: {e_cap}");
        assert_eq!(sums[4999], sums[2000], "the error sum stops at the cap");
    }
}
