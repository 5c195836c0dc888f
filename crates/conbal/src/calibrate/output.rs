//! What a calibration writes: `calibration.csv` (one row per evaluation, kept current as the
//! search goes), `best.toml` (the best candidate's scenario), `sensitivity.csv` (the misfit
//! beside the optimum along each parameter) and the plots (`plots/fit-QUANTITY` the target
//! against the best fit, `plots/misfit--KEY` the misfit of every evaluation against each
//! parameter).

use super::{target, Calibration, Done, Record};
use crate::io::write_atomic;
use crate::study::{cell, folder_name, num};
use anyhow::Result;
use conbal_stats::plot::{Figure, Series};
use std::path::Path;

/// The misfit-term columns: the curve quantities, then the scalar targets.
fn term_names(cal: &Calibration) -> Vec<String> {
    let mut v: Vec<String> = cal
        .target
        .curve
        .iter()
        .flat_map(|c| {
            c.columns
                .iter()
                .filter(|(_, _, w)| *w > 0.0)
                .map(|(q, _, _)| format!("curve.{q}"))
        })
        .collect();
    v.extend(cal.target.values.iter().map(|t| t.measure.clone()));
    v
}

/// Writes `calibration.csv` for `records`, `best` the index of the best (none while the search
/// goes on).
pub fn write_csv(
    cal: &Calibration,
    records: &[Record],
    best: Option<usize>,
    out: &Path,
) -> Result<()> {
    let terms = term_names(cal);
    let best = best.map(|b| records[b].number);
    let mut s =
        String::from("evaluation,phase,status,error,folder,seconds,misfit,modelled_misfit,best");
    for p in &cal.parameters {
        s.push(',');
        s.push_str(&cell(&p.key));
    }
    for t in &terms {
        s.push(',');
        s.push_str(&cell(&format!("term:{t}")));
    }
    s.push('\n');
    for r in records {
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{}",
            r.number,
            r.phase.name(),
            r.outcome.status.name(),
            cell(r.outcome.status.error()),
            cell(&format!(
                "evaluations/{}",
                r.dir
                    .file_name()
                    .map(|n| n.to_string_lossy())
                    .unwrap_or_default()
            )),
            num(r.outcome.seconds),
            num(r.misfit),
            num(r.modelled),
            if best == Some(r.number) { "yes" } else { "" }
        ));
        for v in &r.values {
            s.push_str(&format!(",{v}"));
        }
        for t in &terms {
            let v = r
                .terms
                .iter()
                .find(|(n, _)| n == t)
                .map(|(_, v)| *v)
                .unwrap_or(f64::NAN);
            s.push(',');
            s.push_str(&num(v));
        }
        s.push('\n');
    }
    write_atomic(&out.join("calibration.csv"), s.as_bytes())
}

/// For each parameter: the nearest evaluations below and above the best along it alone (the
/// other parameters at their best values), with their misfits.
fn sensitivity(done: &Done, b: usize) -> Vec<(Option<&Record>, Option<&Record>)> {
    let best = &done.records[b];
    (0..best.u.len())
        .map(|k| {
            let along = |r: &&Record| {
                r.misfit.is_finite()
                    && r.number != best.number
                    && r.u
                        .iter()
                        .zip(&best.u)
                        .enumerate()
                        .all(|(j, (a, c))| j == k || a == c)
            };
            let below = done
                .records
                .iter()
                .filter(along)
                .filter(|r| r.u[k] < best.u[k])
                .max_by(|a, c| a.u[k].total_cmp(&c.u[k]));
            let above = done
                .records
                .iter()
                .filter(along)
                .filter(|r| r.u[k] > best.u[k])
                .min_by(|a, c| a.u[k].total_cmp(&c.u[k]));
            (below, above)
        })
        .collect()
}

/// Writes `calibration.csv`, `best.toml`, `sensitivity.csv` and the plots of `done`.
pub fn write_all(cal: &Calibration, done: &Done) -> Result<()> {
    write_csv(cal, &done.records, done.best, &done.out)?;
    let Some(b) = done.best else { return Ok(()) };
    let best = &done.records[b];
    let text = std::fs::read_to_string(best.dir.join("scenario.toml"))?;
    write_atomic(
        &done.out.join("best.toml"),
        format!(
            "# The best fit of {} after {} evaluations: misfit {:.6}, modelled {:.6} (evaluation {}); {}\n{text}",
            cal.file.file_name().map(|n| n.to_string_lossy()).unwrap_or_default(),
            done.records.len(),
            best.misfit,
            best.modelled,
            best.number,
            cal.said(&best.values)
        )
        .as_bytes(),
    )?;
    let mut s =
        String::from("parameter,best,misfit,below,misfit_below,above,misfit_above,curvature\n");
    for (p, (lo, hi)) in cal.parameters.iter().zip(sensitivity(done, b)) {
        let k = cal
            .parameters
            .iter()
            .position(|q| q.key == p.key)
            .unwrap_or(0);
        let x = |r: Option<&Record>| r.map(|r| r.values[k]).unwrap_or(f64::NAN);
        let m = |r: Option<&Record>| r.map(|r| r.misfit).unwrap_or(f64::NAN);
        // The second difference of the misfit in the parameter's own unit (its curvature there).
        let (x0, x1, x2) = (x(lo), best.values[k], x(hi));
        let (m0, m1, m2) = (m(lo), best.misfit, m(hi));
        let curvature = 2.0 * ((m2 - m1) / (x2 - x1) - (m1 - m0) / (x1 - x0)) / (x2 - x0);
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{}\n",
            cell(&p.key),
            x1,
            num(m1),
            num(x0),
            num(m0),
            num(x2),
            num(m2),
            num(curvature)
        ));
    }
    write_atomic(&done.out.join("sensitivity.csv"), s.as_bytes())?;
    plots(cal, done, b)
}

fn plots(cal: &Calibration, done: &Done, b: usize) -> Result<()> {
    let dir = done.out.join("plots");
    std::fs::create_dir_all(&dir)?;
    let best = &done.records[b];
    if let Some(c) = &cal.target.curve {
        let runs = best
            .dirs
            .iter()
            .map(|d| target::run_curve(d, c.strain, cal.target.stage.as_deref()))
            .collect::<Result<Vec<_>>>()?;
        for (q, y, _) in &c.columns {
            let (label, scale) = match q.as_str() {
                "stress_ratio" if c.strain == target::Strain::Axial => ("stress ratio q/p", 1.0),
                "stress_ratio" => ("stress ratio τ/p", 1.0),
                "volumetric_strain" => ("volumetric strain εv (%, compression +)", 100.0),
                _ => ("pore pressure ratio ru", 1.0),
            };
            let mut lab = Series::new(
                "target",
                c.x.iter()
                    .zip(y)
                    .map(|(x, y)| (100.0 * x, scale * y))
                    .collect(),
            );
            lab.marker = true;
            let mut series = vec![lab];
            for (k, run) in runs.iter().enumerate() {
                let sim = &run
                    .columns
                    .iter()
                    .find(|(n, _)| n == q)
                    .expect("every quantity")
                    .1;
                let name = if k == 0 {
                    format!(
                        "best fit (evaluation {}, misfit {:.4})",
                        best.number, best.misfit
                    )
                } else {
                    String::new()
                };
                let mut s = Series::new(
                    name,
                    run.x
                        .iter()
                        .zip(sim)
                        .map(|(x, y)| (100.0 * x, scale * y))
                        .collect(),
                );
                s.colour = Some(conbal_stats::plot::palette(1));
                series.push(s);
            }
            let f = Figure {
                name: format!("fit-{q}"),
                title: format!(
                    "{}: the target and the best fit",
                    c.file.rsplit('/').next().unwrap_or(&c.file)
                ),
                x: format!("{} (%)", c.strain.name().replace('_', " ")),
                y: label.into(),
                series,
                equal: false,
                levels: Vec::new(),
                log_x: false,
            };
            conbal_stats::plot::write(&f, &dir)?;
        }
    }
    let sens = sensitivity(done, b);
    for (k, p) in cal.parameters.iter().enumerate() {
        let all: Vec<(f64, f64)> = done
            .records
            .iter()
            .filter(|r| r.misfit.is_finite())
            .map(|r| (r.values[k], r.misfit))
            .collect();
        let mut every = Series::new("every evaluation", all);
        every.marker = true;
        let mut line: Vec<(f64, f64)> = [sens[k].0, Some(best), sens[k].1]
            .into_iter()
            .flatten()
            .map(|r| (r.values[k], r.misfit))
            .collect();
        line.sort_by(|a, c| a.0.total_cmp(&c.0));
        let mut modelled: Vec<(f64, f64)> = done
            .records
            .iter()
            .filter(|r| r.modelled.is_finite())
            .map(|r| (r.values[k], r.modelled))
            .collect();
        modelled.sort_by(|a, c| a.0.total_cmp(&c.0));
        let mut model = Series::new("modelled misfit at each evaluation", modelled);
        model.colour = Some([120, 120, 120]);
        let mut series = vec![every, model];
        if line.len() >= 2 {
            series.push(Series::new(
                "beside the best, along this parameter alone",
                line,
            ));
        }
        let mut at = Series::new(
            format!(
                "best: {}",
                crate::study::keys::text(&p.value(best.values[k])).trim_matches('"')
            ),
            vec![(best.values[k], best.misfit)],
        );
        at.marker = true;
        series.push(at);
        let unit = if p.unit.is_empty() {
            String::new()
        } else {
            format!(" ({})", p.unit)
        };
        let f = Figure {
            name: format!("misfit--{}", folder_name(&p.key)),
            title: format!("Misfit against {}", p.key),
            x: format!("{}{unit}", p.key),
            y: "misfit".into(),
            series,
            equal: false,
            levels: Vec::new(),
            log_x: false,
        };
        conbal_stats::plot::write(&f, &dir)?;
    }
    Ok(())
}
