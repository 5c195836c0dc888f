//! The figures of one run from its `history.csv`: the general ones against the accumulated
//! shear strain, the triaxial ones and the cyclic ones, each family a method of [`Rows`].

use super::{critical_state_figure, cycle_colour, figure, Figure, Reversal, Series, StageInfo};
use crate::history::{Column, STRAIN, STRESS};
use crate::table::Table;
use crate::StatsError;
use conbal_core::glam::DMat3;
use conbal_core::math::{ddot, deviator, gamma_invariant, set, Dim, VOIGT};

/// A point of a stage's curve from its rows and one row.
type RowPoint<'a> = dyn Fn(&[usize], usize) -> (f64, f64) + 'a;
/// The same, for a stage whose information the point needs.
type StagePoint<'a> = dyn Fn(&StageInfo, &[usize], usize) -> (f64, f64) + 'a;

/// The figures of a run from its history: every run's τ–γ, εv–γ, stress path, p and
/// coordination against strain (strains from the end of compaction), and for the stages that
/// have them the triaxial plots (q–εa, εv–εa, q–p) and the cyclic plots (τ–γ loops, the τ–p
/// path, ru against cycles). Each stage's curve starts at the row that closed the stage before,
/// so consecutive stages join; stages of fewer than two points are left out.
pub fn run_figures(t: &Table, dim: Dim, stages: &[StageInfo]) -> Result<Vec<Figure>, StatsError> {
    let h = Rows::new(t, dim, stages)?;
    let mut figs = h.general();
    if h.per.iter().any(|(i, _)| triaxial(i)) {
        figs.extend(h.triaxial());
        figs.push(critical_state_figure(&[(
            String::new(),
            t,
            stages.to_vec(),
        )])?);
    }
    if h.per.iter().any(|(i, _)| cyclic(i)) {
        figs.extend(h.cyclic());
    }
    // A figure none of whose stages has a curve is left out.
    figs.retain(|f| !f.series.is_empty());
    Ok(figs)
}

/// A triaxial stage.
fn triaxial(i: &StageInfo) -> bool {
    i.kind == "triaxial"
}

/// A cyclic stage whose direction summary.json gives.
fn cyclic(i: &StageInfo) -> bool {
    i.kind == "cyclic" && i.direction.is_some()
}

/// The plots against the accumulated γ show the stages that shear one way: a consolidation
/// stage hardly moves γ (a vertical line that would set the ranges), and a cyclic stage's
/// invariant γ and τ fold its loops (it has its own plots, signed along its direction).
fn monotonic(i: &StageInfo) -> bool {
    !matches!(
        i.kind.as_str(),
        "isotropic" | "anisotropic" | "oedometer" | "compaction" | "cyclic"
    )
}

/// Any stage.
fn all(_: &StageInfo) -> bool {
    true
}

/// The trace of a tensor.
fn trace(m: &DMat3) -> f64 {
    m.x_axis.x + m.y_axis.y + m.z_axis.z
}

/// A symmetric tensor from six Voigt columns at one row.
fn tensor(cols: &[&[f64]], r: usize) -> DMat3 {
    let mut m = DMat3::ZERO;
    for (c, &(a, b)) in VOIGT.iter().enumerate() {
        set(&mut m, a, b, cols[c][r]);
        set(&mut m, b, a, cols[c][r]);
    }
    m
}

/// A history's columns and its rows by stage.
struct Rows<'a> {
    t: &'a Table,
    dim: Dim,
    /// Strain columns in Voigt order.
    e: Vec<&'a [f64]>,
    /// Stress columns in Voigt order (Pa).
    sig: Vec<&'a [f64]>,
    /// The strain at the end of the preparation (stage 0), the origin of γ and εv.
    reference: DMat3,
    tau: &'a [f64],
    p: &'a [f64],
    cn: &'a [f64],
    cnm: &'a [f64],
    /// Rows of each stage after the preparation, each led by the row before it (the stage's
    /// start).
    per: Vec<(StageInfo, Vec<usize>)>,
}

impl<'a> Rows<'a> {
    fn new(t: &'a Table, dim: Dim, stages: &[StageInfo]) -> Result<Rows<'a>, StatsError> {
        let stage = t.history(Column::Stage)?;
        let e: Vec<&[f64]> = STRAIN
            .iter()
            .map(|c| t.history(*c))
            .collect::<Result<_, _>>()?;
        let sig: Vec<&[f64]> = STRESS
            .iter()
            .map(|c| t.history(*c))
            .collect::<Result<_, _>>()?;
        // The preparation of a generated packing (stage 0) is left out; strains from its end.
        let reference = (0..t.rows())
            .rfind(|&r| stage[r] == 0.0)
            .map(|r| tensor(&e, r))
            .unwrap_or(DMat3::ZERO);
        let n_stages = stage.iter().fold(0.0f64, |a, b| a.max(*b)) as usize;
        let info = |k: usize| {
            let mut i = stages
                .iter()
                .find(|s| s.number == k)
                .cloned()
                .unwrap_or_else(|| StageInfo::named(k, "stage"));
            // Legends name a stage by its number and name, as the files do.
            i.name = format!("{k} {}", i.name);
            i
        };
        let mut per: Vec<(StageInfo, Vec<usize>)> = Vec::new();
        for k in 1..=n_stages {
            let rows: Vec<usize> = (0..t.rows()).filter(|&r| stage[r] as usize == k).collect();
            if let Some(&first) = rows.first() {
                let lead = (first > 0).then(|| first - 1);
                per.push((info(k), lead.into_iter().chain(rows).collect()));
            }
        }
        Ok(Rows {
            t,
            dim,
            e,
            sig,
            reference,
            tau: t.history(Column::TauOct)?,
            p: t.history(Column::P)?,
            cn: t.history(Column::Cn)?,
            cnm: t.history(Column::CnMech)?,
            per,
        })
    }

    fn strain(&self, r: usize) -> DMat3 {
        tensor(&self.e, r)
    }

    fn stress(&self, r: usize) -> DMat3 {
        tensor(&self.sig, r)
    }

    /// γ (2D) or γoct (3D) since the end of the preparation.
    fn gamma(&self, r: usize) -> f64 {
        gamma_invariant(&(self.strain(r) - self.reference), self.dim)
    }

    /// One curve per selected stage, its points `f(rows, row)`.
    fn series_of(&self, sel: &dyn Fn(&StageInfo) -> bool, f: &RowPoint<'_>) -> Vec<Series> {
        self.per
            .iter()
            .filter(|(i, _)| sel(i))
            .map(|(i, rows)| Series {
                colour: None,
                marker: false,
                label: i.name.clone(),
                points: rows.iter().map(|&r| f(rows, r)).collect(),
            })
            .collect()
    }

    /// τ–γ, εv–γ, the deviatoric stress path, p–γ and the coordination numbers against γ.
    fn general(&self) -> Vec<Figure> {
        let (tn, gn) = match self.dim {
            Dim::Two => ("τ (kPa)", "γ (%)"),
            Dim::Three => ("τoct (kPa)", "γoct (%)"),
        };
        let (tau, p, cn, cnm) = (self.tau, self.p, self.cn, self.cnm);
        let mut cn_series = self.series_of(&monotonic, &|_, r| (100.0 * self.gamma(r), cn[r]));
        for s in cn_series.iter_mut() {
            s.label = format!("{} (cn)", s.label);
        }
        for (i, rows) in self.per.iter().filter(|(i, _)| monotonic(i)) {
            cn_series.push(Series {
                colour: None,
                marker: false,
                label: format!("{} (cn_mech)", i.name),
                points: rows
                    .iter()
                    .map(|&r| (100.0 * self.gamma(r), cnm[r]))
                    .collect(),
            });
        }
        let (s11, s22, s12) = (self.sig[0], self.sig[1], self.sig[3]);
        let ev = |r: usize| trace(&(self.strain(r) - self.reference));
        vec![
            figure(
                "tau_gamma",
                "Shear stress against shear strain",
                gn,
                tn,
                self.series_of(&monotonic, &|_, r| (100.0 * self.gamma(r), 1e-3 * tau[r])),
            ),
            figure(
                "ev_gamma",
                "Volumetric strain (contraction positive)",
                gn,
                "εv (%)",
                self.series_of(&monotonic, &|_, r| (100.0 * self.gamma(r), 100.0 * ev(r))),
            ),
            figure(
                "stress_path",
                "Stress path in the deviatoric plane",
                "σ11 − σ22 (kPa)",
                "2σ12 (kPa)",
                self.series_of(&all, &|_, r| (1e-3 * (s11[r] - s22[r]), 2e-3 * s12[r])),
            ),
            figure(
                "p_gamma",
                "Mean stress",
                gn,
                "p (kPa)",
                self.series_of(&monotonic, &|_, r| (100.0 * self.gamma(r), 1e-3 * p[r])),
            ),
            figure(
                "cn_gamma",
                "Coordination number",
                gn,
                "contacts per particle",
                cn_series,
            ),
        ]
    }

    /// Triaxial stages: q = σ11 − (σ22 + σ33)/2, εv and q/p against the axial strain since the
    /// stage start, and the q–p path.
    fn triaxial(&self) -> Vec<Figure> {
        let (sig, e, p) = (&self.sig, &self.e, self.p);
        let q = |r: usize| 1e-3 * (sig[0][r] - 0.5 * (sig[1][r] + sig[2][r]));
        let ea = |rows: &[usize], r: usize| 100.0 * (e[0][r] - e[0][rows[0]]);
        let stress_ratio = |r: usize| {
            if p[r] > 0.0 {
                1e3 * q(r) / p[r]
            } else {
                f64::NAN
            }
        };
        vec![
            figure(
                "triaxial_q_ea",
                "Triaxial: deviator stress against axial strain",
                "εa (%)",
                "q (kPa)",
                self.series_of(&triaxial, &|rows, r| (ea(rows, r), q(r))),
            ),
            figure(
                "triaxial_ev_ea",
                "Triaxial: volumetric strain (contraction positive)",
                "εa (%)",
                "εv (%)",
                self.series_of(&triaxial, &|rows, r| {
                    (
                        ea(rows, r),
                        100.0 * trace(&(self.strain(r) - self.strain(rows[0]))),
                    )
                }),
            ),
            figure(
                "triaxial_q_p",
                "Triaxial: stress path",
                "p (kPa)",
                "q (kPa)",
                self.series_of(&triaxial, &|_, r| (1e-3 * p[r], q(r))),
            ),
            figure(
                "triaxial_eta_ea",
                "Triaxial: stress ratio against axial strain",
                "εa (%)",
                "q/p",
                self.series_of(&triaxial, &|rows, r| (ea(rows, r), stress_ratio(r))),
            ),
        ]
    }

    /// The strain along a cyclic stage's direction since the stage start, and τ along it.
    fn along(&self, i: &StageInfo, rows: &[usize], r: usize) -> (f64, f64) {
        let v = i.direction.unwrap_or([0.0; 6]);
        let mut d = DMat3::ZERO;
        for (c, &(a, b)) in VOIGT.iter().enumerate() {
            set(&mut d, a, b, v[c]);
            set(&mut d, b, a, v[c]);
        }
        let de = deviator(&(self.strain(r) - self.strain(rows[0])), self.dim);
        let ts = deviator(&self.stress(r), self.dim);
        (
            ddot(&de, &d) / ddot(&d, &d),
            0.5 * ddot(&ts, &d) / ddot(&d, &d),
        )
    }

    /// What a stage's legs reverse at: (stress-controlled, amplitude).
    fn reversal(&self, i: &StageInfo, rows: &[usize]) -> (bool, f64) {
        match i.reversal {
            Some(Reversal::Strain(a)) => (false, a),
            Some(Reversal::Stress(t)) => (true, t),
            Some(Reversal::StressRatio(c)) => (true, c * self.sig[1][rows[0]]),
            Some(Reversal::MeanStressRatio(c)) => (true, c * self.p[rows[0]]),
            None => (false, 0.0),
        }
    }

    /// Cycles at each row: the engine's count (`cycles`), or for a history without it the
    /// controlled quantity's travel over four amplitudes a cycle.
    fn counts(&self, i: &StageInfo, rows: &[usize]) -> Vec<f64> {
        if let Ok(c) = self.t.history(Column::Cycles) {
            return rows
                .iter()
                .enumerate()
                .map(|(k, &r)| if k == 0 { 0.0 } else { c[r] })
                .collect();
        }
        let (stress_ctl, amp) = self.reversal(i, rows);
        let mut n = 0.0;
        let mut last = self.along(i, rows, rows[0]);
        rows.iter()
            .map(|&r| {
                let now = self.along(i, rows, r);
                let d = if stress_ctl {
                    (now.1 - last.1).abs()
                } else {
                    (now.0 - last.0).abs()
                };
                if amp > 0.0 {
                    n += d / (4.0 * amp);
                }
                last = now;
                n
            })
            .collect()
    }

    /// One curve per cycle of every cyclic stage, from blue (the first) to red (the last), each
    /// joined to the next; the first and the last named in the legend.
    fn by_cycle(&self, f: &StagePoint<'_>) -> Vec<Series> {
        let mut out = Vec::new();
        for (i, rows) in self.per.iter().filter(|(i, _)| cyclic(i)) {
            let n = self.counts(i, rows);
            let total = n.last().map_or(1, |x| (x.ceil() as usize).max(1));
            let mut cur: Vec<(f64, f64)> = Vec::new();
            let mut k = 0usize;
            let mut parts: Vec<(usize, Vec<(f64, f64)>)> = Vec::new();
            for (j, &r) in rows.iter().enumerate() {
                let pt = f(i, rows, r);
                let cycle = ((n[j] - 1e-9).max(0.0).floor() as usize).min(total - 1);
                if cycle != k && !cur.is_empty() {
                    let last = *cur.last().expect("a point");
                    parts.push((k, std::mem::replace(&mut cur, vec![last])));
                    k = cycle;
                }
                cur.push(pt);
            }
            parts.push((k, cur));
            let count = parts.len();
            for (m, (c, pts)) in parts.into_iter().enumerate() {
                let label = if m == 0 {
                    format!("{}, cycle {}", i.name, c + 1)
                } else if m + 1 == count {
                    format!("cycle {}", c + 1)
                } else {
                    String::new()
                };
                out.push(Series {
                    colour: Some(cycle_colour(c, total)),
                    marker: false,
                    label,
                    points: pts,
                });
            }
        }
        out
    }

    /// Cyclic stages: τ along the stage's direction against the strain along it (the loops)
    /// and against p (the path), with ±τa of the stress-controlled stages; ru against cycles.
    fn cyclic(&self) -> Vec<Figure> {
        let p = self.p;
        let levels: Vec<(f64, String)> = self
            .per
            .iter()
            .filter(|(i, _)| cyclic(i))
            .filter_map(|(i, rows)| match self.reversal(i, rows) {
                (true, t) if t > 0.0 => Some(t),
                _ => None,
            })
            .flat_map(|t| {
                [
                    (1e-3 * t, "±τa".to_string()),
                    (-1e-3 * t, "±τa".to_string()),
                ]
            })
            .collect();
        let mut loops = figure(
            "cyclic_loops",
            "Cyclic stages: stress–strain loops along the stage's direction",
            "γ along the direction, from the stage start (%)",
            "τ along the direction (kPa)",
            self.by_cycle(&|i, rows, r| {
                let (x, t) = self.along(i, rows, r);
                (100.0 * x, 1e-3 * t)
            }),
        );
        loops.levels = levels.clone();
        let mut path = figure(
            "cyclic_path",
            "Cyclic stages: stress path (the undrained \"butterfly\")",
            "p (kPa)",
            "τ along the direction (kPa)",
            self.by_cycle(&|i, rows, r| (1e-3 * p[r], 1e-3 * self.along(i, rows, r).1)),
        );
        path.levels = levels;
        let ru = figure(
            "cyclic_ru",
            "Cyclic stages: pore pressure ratio against cycles",
            "cycles N",
            "ru = 1 − p / p0",
            self.per
                .iter()
                .filter(|(i, _)| cyclic(i))
                .map(|(i, rows)| {
                    let p0 = p[rows[0]];
                    let n = self.counts(i, rows);
                    let points = rows
                        .iter()
                        .zip(&n)
                        .map(|(&r, &c)| (c, if p0 > 0.0 { 1.0 - p[r] / p0 } else { 0.0 }))
                        .collect();
                    Series::new(i.name.clone(), points)
                })
                .collect(),
        );
        vec![loops, path, ru]
    }
}
