//! `[control]`: the defaults of every stage's control (rates from inertial numbers, servo gain,
//! the end criteria of stress-target stages).

use super::RawControl;
use crate::ctx::Ctx;
use crate::ScenarioError;
use conbal_core::control::{default_integral_gain, DEFAULT_GAIN};

/// The defaults of `[control]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Control {
    /// Inertial number of the default rates.
    pub inertial: f64,
    /// Inertial number of the compaction's servo-rate cap.
    pub compaction_inertial: f64,
    /// Servo gain.
    pub gain: f64,
    /// Servo integral gain.
    pub integral_gain: f64,
    /// Relative tolerance on stress targets.
    pub tol: f64,
    /// Unbalanced-force ratio of equilibrium.
    pub unbalanced: f64,
}

/// The control defaults of `[control]`.
pub(crate) fn parse(cx: &Ctx, rcn: &RawControl) -> Result<Control, ScenarioError> {
    let gain = cx.range(
        "control.gain",
        rcn.gain.unwrap_or(DEFAULT_GAIN),
        1e-6,
        1.0,
        "a servo gain in (0, 1]",
    )?;
    let integral_gain = match rcn.integral_gain {
        Some(h) => cx.range(
            "control.integral_gain",
            h,
            0.0,
            gain,
            &format!("an integral gain in [0, gain = {gain}]"),
        )?,
        None => default_integral_gain(gain),
    };
    Ok(Control {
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
        gain,
        integral_gain,
        tol: cx.range(
            "control.stress_tolerance",
            rcn.stress_tolerance.unwrap_or(0.002),
            1e-6,
            0.5,
            "a relative tolerance in [1e-6, 0.5]",
        )?,
        unbalanced: cx.range(
            "control.unbalanced",
            rcn.unbalanced.unwrap_or(0.005),
            1e-7,
            1.0,
            "an unbalanced-force ratio in [1e-7, 1]",
        )?,
    })
}
