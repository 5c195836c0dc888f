//! Peak and critical state of a triaxial stage from its `history.csv` rows (docs/physics.md,
//! "Peak and critical state"): the peak stress ratio η = q/p′ with its friction angle and the
//! dilatancy −dεv/dεq there, and the critical state as the means over the final part of the test
//! with a measure of how stationary they are.
//!
//! Strains of the stage from its start: the axial strain εa = ε11 (compression positive), the
//! volumetric εv (contraction positive) and the triaxial shear strain εq = εa − εv/3
//! (= 2/3 (ε1 − ε3) for ε2 = ε3). Friction angles from η: sin φ = 3η/(6 + η) in compression,
//! 3η/(6 − η) in extension (η = |q|/p′), the inverse of M = 6 sin φ / (3 ∓ sin φ).

use crate::history::Column;
use crate::table::Table;
use crate::StatsError;
use serde::Serialize;

/// The final part of a test over which the critical state is averaged: this fraction of its
/// axial strain.
pub const FINAL_PART: f64 = 0.25;

/// The least axial strain of a test for a critical state to be reported (10 %): before it, sands
/// are still dilating or contracting.
pub const MIN_CRITICAL_STRAIN: f64 = 0.10;

/// How stationary the final part must be to be called critical: its stress ratio changing by at
/// most this fraction of itself, and its dilatancy at most this in magnitude.
pub const STATIONARY: f64 = 0.05;

/// Axial strain around the peak over which the dilatancy is fitted (±0.5 %).
pub const PEAK_WINDOW: f64 = 0.005;

/// The peak of a stage: of the stress ratio in a drained test, of the deviator stress |q| in an
/// undrained one (whose stress ratio can be largest where p′ has nearly vanished).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Peak {
    /// Largest stress ratio η = |q|/p′.
    pub stress_ratio: f64,
    /// Its friction angle (degrees).
    pub friction_angle: f64,
    /// Axial strain at the peak (compression positive; a fraction).
    pub axial_strain: f64,
    /// Mean stress there (Pa).
    pub p: f64,
    /// Void ratio there.
    pub void_ratio: f64,
    /// Dilatancy −dεv/dεq there (positive when dilating), fitted over ±[`PEAK_WINDOW`].
    pub dilatancy: f64,
    /// The same against the axial strain, −dεv/dεa (Bolton's measure).
    pub dilatancy_axial: f64,
}

/// The critical state of a stage: means over its final part.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CriticalState {
    /// Mean stress ratio η = |q|/p′ (M).
    pub stress_ratio: f64,
    /// Its friction angle φcs (degrees).
    pub friction_angle: f64,
    /// Mean void ratio.
    pub void_ratio: f64,
    /// Mean p′ (Pa).
    pub p: f64,
    /// Mean |q| (Pa).
    pub q: f64,
    /// The axial strains the means are taken between.
    pub axial_strain: [f64; 2],
    /// Change of η over the final part (least-squares slope times its length) relative to η.
    pub stress_ratio_change: f64,
    /// Mean dilatancy −dεv/dεq over the final part (least-squares slope).
    pub dilatancy: f64,
    /// Both within [`STATIONARY`]: the state has stopped changing.
    pub stationary: bool,
}

/// What a shearing stage reached.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Shearing {
    /// The peak.
    pub peak: Peak,
    /// The critical state, if the test went to [`MIN_CRITICAL_STRAIN`].
    pub critical_state: Option<CriticalState>,
}

/// Friction angle (degrees) of stress ratio `eta` in triaxial compression (or `extension`).
pub fn friction_angle(eta: f64, extension: bool) -> f64 {
    let s = if extension {
        3.0 * eta / (6.0 - eta)
    } else {
        3.0 * eta / (6.0 + eta)
    };
    s.clamp(-1.0, 1.0).asin().to_degrees()
}

/// Least-squares slope of y on x (0 for fewer than two distinct x).
fn slope(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    if x.len() < 2 {
        return 0.0;
    }
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (a, b) in x.iter().zip(y) {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx) * (a - mx);
    }
    if sxx > 0.0 {
        sxy / sxx
    } else {
        0.0
    }
}

/// The peak and critical state of the stage numbered `number` in `t` (a `history.csv`), a
/// triaxial stage in compression or `extension`, drained or `undrained`; `None` if it has fewer
/// than three rows.
pub fn triaxial(
    t: &Table,
    number: usize,
    extension: bool,
    undrained: bool,
) -> Result<Option<Shearing>, StatsError> {
    let stage = t.history(Column::Stage)?;
    let rows: Vec<usize> = (0..t.rows())
        .filter(|&r| stage[r] == number as f64)
        .collect();
    if rows.len() < 3 {
        return Ok(None);
    }
    let col = |c: Column| -> Result<Vec<f64>, StatsError> {
        let v = t.history(c)?;
        Ok(rows.iter().map(|&r| v[r]).collect())
    };
    let sign = if extension { -1.0 } else { 1.0 };
    let ea: Vec<f64> = col(Column::StageE11)?.iter().map(|x| sign * x).collect();
    let ev = col(Column::StageEv)?;
    let eq: Vec<f64> = ea
        .iter()
        .zip(&ev)
        .map(|(a, v)| a - sign * v / 3.0)
        .collect();
    let q = col(Column::Q)?;
    let p = col(Column::P)?;
    let e = col(Column::VoidRatio)?;
    let eta: Vec<f64> = q
        .iter()
        .zip(&p)
        .map(|(q, p)| if *p > 0.0 { sign * q / p } else { 0.0 })
        .collect();
    let peak_of = if undrained {
        q.iter().map(|x| sign * x).collect::<Vec<f64>>()
    } else {
        eta.clone()
    };
    let k = (0..eta.len())
        .max_by(|&a, &b| peak_of[a].total_cmp(&peak_of[b]))
        .unwrap_or(0);
    // Rows within the window around the peak; at least the peak's neighbours.
    let mut near: Vec<usize> = (0..ea.len())
        .filter(|&r| (ea[r] - ea[k]).abs() <= PEAK_WINDOW)
        .collect();
    if near.len() < 3 {
        near = (k.saturating_sub(1)..(k + 2).min(ea.len())).collect();
    }
    let pick = |v: &[f64], idx: &[usize]| idx.iter().map(|&r| v[r]).collect::<Vec<f64>>();
    let (nq, na, nv) = (pick(&eq, &near), pick(&ea, &near), pick(&ev, &near));
    let peak = Peak {
        stress_ratio: eta[k],
        friction_angle: friction_angle(eta[k], extension),
        axial_strain: ea[k],
        p: p[k],
        void_ratio: e[k],
        dilatancy: -slope(&nq, &nv),
        dilatancy_axial: -slope(&na, &nv),
    };
    let end = ea[ea.len() - 1];
    let critical_state = (end >= MIN_CRITICAL_STRAIN).then(|| {
        let from = end * (1.0 - FINAL_PART);
        let last: Vec<usize> = (0..ea.len()).filter(|&r| ea[r] >= from).collect();
        let mean = |v: &[f64]| last.iter().map(|&r| v[r]).sum::<f64>() / last.len() as f64;
        let m = mean(&eta);
        let (la, le) = (pick(&ea, &last), pick(&eta, &last));
        let change = slope(&la, &le) * (end - from) / m;
        let dilatancy = -slope(&pick(&eq, &last), &pick(&ev, &last));
        CriticalState {
            stress_ratio: m,
            friction_angle: friction_angle(m, extension),
            void_ratio: mean(&e),
            p: mean(&p),
            q: mean(&q).abs(),
            axial_strain: [from, end],
            stress_ratio_change: change,
            dilatancy,
            stationary: change.abs() <= STATIONARY && dilatancy.abs() <= STATIONARY,
        }
    });
    Ok(Some(Shearing {
        peak,
        critical_state,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::history::Column;

    /// A synthetic drained test with a known answer: η rises as a hyperbola to a peak of 1.4
    /// at εa = 3 % and settles to M = 1.2 by 20 %; εv dilates at a constant −dεv/dεq = 0.3
    /// around the peak and stops changing after 20 %. The function must return those numbers.
    #[test]
    fn peak_and_critical_state_of_a_known_curve() {
        let names: Vec<&str> = Column::ALL.iter().map(|c| c.name()).collect();
        let mut text = names.join(",") + "\n";
        let n = 400;
        for i in 0..=n {
            let ea = 0.4 * i as f64 / n as f64;
            let eta = if ea <= 0.03 {
                1.4 * (1.0 - (1.0 - ea / 0.03).powi(2))
            } else if ea <= 0.2 {
                1.4 - 0.2 * (ea - 0.03) / 0.17
            } else {
                1.2
            };
            // −dεv/dεq = 0.3 with εq = εa − εv/3: εv = −0.3 εa / (1 − 0.1) up to 20 %.
            let ev = -0.3 / 0.9 * ea.min(0.2);
            let p = 100e3;
            let row: Vec<String> = Column::ALL
                .iter()
                .map(|c| match c {
                    Column::Stage => "2".to_string(),
                    Column::StageE11 => ea.to_string(),
                    Column::StageEv => ev.to_string(),
                    Column::Q => (eta * p).to_string(),
                    Column::P => p.to_string(),
                    Column::VoidRatio => (0.7 - 0.5 * ev).to_string(),
                    _ => "0".to_string(),
                })
                .collect();
            text += &(row.join(",") + "\n");
        }
        let t = Table::parse(&text, "synthetic").unwrap();
        let s = triaxial(&t, 2, false, false).unwrap().unwrap();
        assert!((s.peak.stress_ratio - 1.4).abs() < 1e-12);
        assert!((s.peak.axial_strain - 0.03).abs() < 1e-12);
        assert!((s.peak.dilatancy - 0.3).abs() < 1e-9, "{:?}", s.peak);
        assert!((s.peak.dilatancy_axial - 0.3 / 0.9).abs() < 1e-9);
        // φ of 1.4: sin φ = 4.2/7.4.
        assert!((s.peak.friction_angle - (4.2f64 / 7.4).asin().to_degrees()).abs() < 1e-9);
        let cs = s.critical_state.unwrap();
        assert!((cs.stress_ratio - 1.2).abs() < 1e-12);
        // M = 1.2: φcs = asin(3.6/7.2) = 30°.
        assert!((cs.friction_angle - 30.0).abs() < 1e-9);
        assert!(cs.stationary && cs.dilatancy.abs() < 1e-12);
        assert_eq!(cs.axial_strain, [0.30000000000000004, 0.4]);
    }
}
