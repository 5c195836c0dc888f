//! Calibrations: the values of some keys of a base scenario (`[parameters]`, each within
//! bounds) that make its runs match a laboratory curve or scalar targets (`[target]`), found by
//! a seeded, bounded, derivative-free search ([`search`]) whose candidates run in parallel.
//! Every evaluation is a run folder under `evaluations/`; `calibration.csv`, `best.toml`,
//! `sensitivity.csv` and the plots go beside them. The file format is in docs/calibration.md.

pub mod output;
pub mod search;
pub mod target;

use crate::study::{self, batch, keys, Base};
use crate::InputError;
use anyhow::Result;
use std::path::{Path, PathBuf};
use target::{Curve, Target, Value};

/// One calibrated key and its bounds.
#[derive(Clone, Debug)]
pub struct Parameter {
    /// The dotted key.
    pub key: String,
    /// Lower bound (in `unit`).
    pub min: f64,
    /// Upper bound (in `unit`).
    pub max: f64,
    /// Searched in log x (both bounds > 0).
    pub log: bool,
    /// The unit the bounds were given in ("" for a bare number).
    pub unit: String,
    /// Both bounds integers: the values are rounded to integers.
    pub integer: bool,
}

impl Parameter {
    /// The value at `u` ∈ [0, 1] of the (scaled) range, to 6 significant digits (what a
    /// scenario file would say; the search's resolution is far coarser).
    pub fn at(&self, u: f64) -> f64 {
        let x = if self.log {
            (self.min.ln() + u * (self.max.ln() - self.min.ln())).exp()
        } else {
            self.min + u * (self.max - self.min)
        };
        let x = x.clamp(self.min, self.max);
        if self.integer {
            x.round()
        } else if x == 0.0 {
            x
        } else {
            let digits = 5 - x.abs().log10().floor() as i32;
            let r: f64 = format!("{:.*}", digits.max(0) as usize, x)
                .parse()
                .unwrap_or(x);
            // Rounding must not leave the bounds.
            r.clamp(self.min, self.max)
        }
    }

    /// The value `x` as the scenario takes it: a number, or a string with the bounds' unit.
    pub fn value(&self, x: f64) -> toml_edit::Value {
        match (self.unit.is_empty(), self.integer) {
            (true, true) => (x as i64).into(),
            (true, false) => x.into(),
            (false, _) => format!("{x} {}", self.unit).into(),
        }
    }
}

/// The search's settings of `[search]`.
#[derive(Clone, Debug)]
pub struct SearchSpec {
    /// Evaluations at most.
    pub evaluations: usize,
    /// The seed of the initial design.
    pub seed: u64,
    /// Candidates per batch after the design (default 2 per parameter); the results depend on
    /// it, not on `--jobs`.
    pub batch: usize,
    /// The resolution of the search: candidates closer than this fraction of every range to
    /// an evaluated one are not asked for.
    pub tolerance: f64,
    /// The packing seeds each candidate is run with (its misfit terms averaged over them);
    /// empty: the scenario's own seed, one run.
    pub specimens: Vec<i64>,
}

/// A calibration file.
#[derive(Clone, Debug)]
pub struct Calibration {
    /// The file (messages).
    pub file: PathBuf,
    /// Default output folder name.
    pub name: String,
    /// The base scenario.
    pub base: Base,
    /// What is searched.
    pub parameters: Vec<Parameter>,
    /// What is fitted.
    pub target: Target,
    /// How.
    pub search: SearchSpec,
}

fn bad(file: &Path, msg: String) -> anyhow::Error {
    InputError(format!("{}: {msg}", file.display())).into()
}

/// A bound: a number, or a number with a unit; returns the number, its unit and whether it is
/// an integer.
fn bound(
    v: Option<&toml_edit::Value>,
    key: &str,
    which: &str,
    file: &Path,
) -> Result<(f64, String, bool)> {
    let example = format!("\"{key}\" = {{ min = 0.1, max = 0.6 }} (or with a unit: {{ min = \"10 GPa\", max = \"80 GPa\" }})");
    match v {
        Some(toml_edit::Value::Integer(i)) => Ok((*i.value() as f64, String::new(), true)),
        Some(toml_edit::Value::Float(f)) if f.value().is_finite() => Ok((*f.value(), String::new(), false)),
        Some(toml_edit::Value::String(s)) => match conbal_scenario::units::split_unit(s.value()) {
            Some((x, u)) if x.is_finite() => Ok((x, u.to_string(), false)),
            _ => Err(bad(file, format!("[parameters] {key:?}: {which} = {:?} is not a number with a unit; e.g. {example}", s.value()))),
        },
        Some(other) => Err(bad(file, format!("[parameters] {key:?}: {which} = {}: a number; e.g. {example}", keys::text(other)))),
        None => Err(bad(file, format!("[parameters] {key:?}: {which} is required; e.g. {example}"))),
    }
}

fn parameter(key: &str, item: &toml_edit::Item, file: &Path) -> Result<Parameter> {
    let t = item.as_table_like().ok_or_else(|| {
        bad(file, format!("[parameters] {key:?}: bounds {{ min, max }} (and optionally scale = \"log\"), e.g. \"{key}\" = {{ min = 0.1, max = 0.6 }}"))
    })?;
    study::only_keys(
        t,
        &["min", "max", "scale", "log"],
        file,
        &format!("parameters.\"{key}\""),
    )?;
    let (min, unit, imin) = bound(t.get("min").and_then(|i| i.as_value()), key, "min", file)?;
    let (max, unit_max, imax) = bound(t.get("max").and_then(|i| i.as_value()), key, "max", file)?;
    if unit != unit_max {
        return Err(bad(file, format!("[parameters] {key:?}: min is in {unit:?} and max in {unit_max:?}; give both in one unit")));
    }
    if min >= max {
        return Err(bad(
            file,
            format!("[parameters] {key:?}: min = {min} must be below max = {max}"),
        ));
    }
    let log = match (
        t.get("scale").map(|s| s.as_str()),
        t.get("log").map(|l| l.as_bool()),
    ) {
        (None | Some(Some("linear")), None | Some(Some(false))) => false,
        (Some(Some("log")), None | Some(Some(true))) | (None, Some(Some(true))) => true,
        _ => {
            return Err(bad(
                file,
                format!(
                    "[parameters] {key:?}: scale is \"linear\" (the default) or \"log\" \
                     (log = true says the same)"
                ),
            ))
        }
    };
    if log && min <= 0.0 {
        return Err(bad(
            file,
            format!("[parameters] {key:?}: scale = \"log\" needs min > 0 (min = {min})"),
        ));
    }
    Ok(Parameter {
        key: key.to_string(),
        min,
        max,
        log,
        unit,
        integer: imin && imax,
    })
}

/// The parameters of `[parameters]`: dotted keys (quoted, or nested tables) to bounds.
fn parameters(t: &dyn toml_edit::TableLike, file: &Path) -> Result<Vec<Parameter>> {
    let bounds = |i: &toml_edit::Item| {
        i.as_table_like()
            .is_some_and(|b| b.contains_key("min") || b.contains_key("max"))
    };
    study::dotted(t, &bounds)
        .into_iter()
        .map(|(key, item)| parameter(&key, item, file))
        .collect()
}

fn target(doc: &toml_edit::DocumentMut, file: &Path) -> Result<Target> {
    let t = doc
        .get("target")
        .and_then(|t| t.as_table_like())
        .ok_or_else(|| {
            bad(
                file,
                "[target] is required: curve = \"lab.csv\" and/or [target.values]".into(),
            )
        })?;
    study::only_keys(
        t,
        &["curve", "stage", "weights", "smoothing", "values"],
        file,
        "target",
    )?;
    let smoothing = match t.get("smoothing") {
        None => None,
        Some(v) => Some(
            number(v)
                .filter(|x| *x >= 0.0)
                .ok_or_else(|| bad(file, "[target] smoothing: the strain window's width, a fraction or \"0.5 %\" (0 for none)".into()))?,
        ),
    };
    let mut weights = Vec::new();
    if let Some(w) = t.get("weights") {
        let w = w.as_table_like().ok_or_else(|| bad(file, "[target] weights = { stress_ratio = 1, volumetric_strain = 0.5 }: each curve quantity's weight".into()))?;
        for (k, v) in w.iter() {
            let x = v
                .as_float()
                .or_else(|| v.as_integer().map(|i| i as f64))
                .filter(|x| *x >= 0.0 && x.is_finite());
            let x = x.ok_or_else(|| bad(file, format!("[target] weights.{k}: a number ≥ 0")))?;
            weights.push((k.to_string(), x));
        }
    }
    let curve = match t.get("curve") {
        None => None,
        Some(c) => {
            let name = c.as_str().ok_or_else(|| {
                bad(
                    file,
                    "[target] curve = \"lab.csv\": the file of the laboratory curve".into(),
                )
            })?;
            let path = file.parent().unwrap_or(Path::new("")).join(name);
            Some(Curve::read(&path, &weights, smoothing)?)
        }
    };
    let stage = match t.get("stage") {
        None => None,
        Some(s) => Some(match (s.as_str(), s.as_integer()) {
            (Some(n), _) => n.to_string(),
            (_, Some(i)) => i.to_string(),
            _ => {
                return Err(bad(
                    file,
                    "[target] stage: the stage's name or number".into(),
                ))
            }
        }),
    };
    let mut values = Vec::new();
    if let Some(v) = t.get("values") {
        let v = v.as_table_like().ok_or_else(|| bad(file, "[target.values]: measures and their targets, e.g. \"drained.critical_state.friction_angle\" = 32".into()))?;
        values = flat_values(v, file)?;
    }
    if curve.is_none() && values.is_empty() {
        return Err(bad(
            file,
            "[target] gives nothing to fit: curve = \"lab.csv\" and/or [target.values]".into(),
        ));
    }
    if curve.is_none() && !weights.is_empty() {
        return Err(bad(
            file,
            "[target] weights are the curve's, and there is no curve".into(),
        ));
    }
    Ok(Target {
        curve,
        stage,
        values,
    })
}

/// A target value: a number, a number with a unit (in SI), or { value, scale }.
fn number(v: &toml_edit::Item) -> Option<f64> {
    v.as_float()
        .or_else(|| v.as_integer().map(|i| i as f64))
        .or_else(|| v.as_str().and_then(conbal_scenario::units::any_to_si))
        .filter(|x| x.is_finite())
}

fn flat_values(t: &dyn toml_edit::TableLike, file: &Path) -> Result<Vec<Value>> {
    let leaf = |i: &toml_edit::Item| {
        number(i).is_some() || i.as_table_like().is_some_and(|t| t.contains_key("value"))
    };
    let mut out = Vec::new();
    for (key, item) in study::dotted(t, &leaf) {
        if let Some(x) = number(item) {
            out.push(Value {
                measure: key,
                value: x,
                scale: if x != 0.0 { x.abs() } else { 1.0 },
            });
            continue;
        }
        match item.as_table_like() {
            Some(inner) => {
                study::only_keys(
                    inner,
                    &["value", "scale"],
                    file,
                    &format!("target.values.\"{key}\""),
                )?;
                let value = inner.get("value").and_then(number).ok_or_else(|| {
                    bad(file, format!("[target.values] {key:?}: value is a number"))
                })?;
                let scale = match inner.get("scale") {
                    None if value != 0.0 => value.abs(),
                    None => 1.0,
                    Some(s) => number(s).filter(|s| *s > 0.0).ok_or_else(|| {
                        bad(
                            file,
                            format!("[target.values] {key:?}: scale is a number > 0"),
                        )
                    })?,
                };
                out.push(Value {
                    measure: key,
                    value,
                    scale,
                });
            }
            None => {
                return Err(bad(
                    file,
                    format!(
                        "[target.values] {key:?} = {}: a number, or {{ value, scale }}",
                        item.to_string().trim()
                    ),
                ))
            }
        }
    }
    Ok(out)
}

fn search_spec(doc: &toml_edit::DocumentMut, file: &Path, d: usize) -> Result<SearchSpec> {
    let empty = toml_edit::Table::new();
    let t = match doc.get("search") {
        None => &empty as &dyn toml_edit::TableLike,
        Some(s) => s.as_table_like().ok_or_else(|| {
            bad(
                file,
                "[search] is a table: evaluations, seed, tolerance".into(),
            )
        })?,
    };
    study::only_keys(
        t,
        &[
            "evaluations",
            "seed",
            "batch",
            "tolerance",
            "specimens",
            "method",
        ],
        file,
        "search",
    )?;
    let specimens = match t.get("specimens") {
        None => Vec::new(),
        Some(v) => {
            let list: Option<Vec<i64>> = v.as_array().and_then(|a| {
                a.iter()
                    .map(|x| x.as_integer().filter(|i| *i >= 0))
                    .collect()
            });
            match list {
                Some(l) if !l.is_empty() => {
                    if l.iter().enumerate().any(|(k, x)| l[..k].contains(x)) {
                        return Err(bad(file, "[search] specimens: each seed once".into()));
                    }
                    l
                }
                _ => return Err(bad(file, format!("[search] specimens = {}: the packing seeds to run each candidate with, e.g. [1, 2, 3]", v.to_string().trim()))),
            }
        }
    };
    let int = |k: &str, default: i64, min: i64| -> Result<i64> {
        match t.get(k) {
            None => Ok(default),
            Some(v) => v.as_integer().filter(|x| *x >= min).ok_or_else(|| {
                bad(
                    file,
                    format!(
                        "[search] {k} = {}: an integer ≥ {min}",
                        v.to_string().trim()
                    ),
                )
            }),
        }
    };
    let evaluations = int(
        "evaluations",
        10 * d as i64 + 10,
        search::design_size(d) as i64 + 1,
    )? as usize;
    let seed = int("seed", 1, 0)? as u64;
    let batch = int("batch", 2 * d as i64, 1)? as usize;
    let tolerance = match t.get("tolerance") {
        None => 0.01,
        Some(v) => v.as_float().filter(|x| *x > 0.0 && *x < 0.1).ok_or_else(|| bad(file, format!("[search] tolerance = {}: a fraction of each parameter's range in (0, 0.1), e.g. 0.01", v.to_string().trim())))?,
    };
    match t.get("method").map(|m| m.as_str()) {
        None | Some(Some("bayesian")) => {}
        Some(_) => return Err(bad(file, "[search] method: \"bayesian\" (a Latin-hypercube design, then Gaussian-process expected improvement) is the one there is".into())),
    }
    Ok(SearchSpec {
        evaluations,
        seed,
        batch,
        tolerance,
        specimens,
    })
}

impl Calibration {
    /// Reads and checks the calibration file `path`, its base scenario and its curve.
    pub fn read(path: &Path) -> Result<Calibration> {
        let doc = study::document(path)?;
        let scenario = study::string_key(&doc, "scenario", path, "\"base.toml\"")?;
        let base = Base::read(&scenario, path, "scenario")?;
        Calibration::from_document(&doc, path, base)
    }

    /// The calibration of the document `doc` (of the file `path`: messages, the default name,
    /// the folder its curve is relative to) over `base`, its `scenario` key not read.
    pub fn from_document(
        doc: &toml_edit::DocumentMut,
        path: &Path,
        base: Base,
    ) -> Result<Calibration> {
        study::only_keys(
            doc.as_table(),
            &[
                "version",
                "scenario",
                "name",
                "parameters",
                "target",
                "search",
            ],
            path,
            "",
        )?;
        study::check_version(doc, path)?;
        let name = match doc.get("name") {
            None => path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "calibration".into()),
            Some(_) => study::string_key(doc, "name", path, "\"calibrate-rolling\"")?,
        };
        let table = doc.get("parameters").and_then(|p| p.as_table_like()).ok_or_else(|| {
            bad(path, "[parameters] is required: the dotted keys to calibrate with their bounds, e.g. \"contact.rolling_resistance\" = { min = 0.05, max = 0.6 }".into())
        })?;
        let params = parameters(table, path)?;
        if params.is_empty() {
            return Err(bad(path, "[parameters] names no key".into()));
        }
        for (k, p) in params.iter().enumerate() {
            if params[..k].iter().any(|q| q.key == p.key) {
                return Err(bad(path, format!("[parameters] names {:?} twice", p.key)));
            }
            let mut d = base.doc.clone();
            keys::set(&mut d, &p.key, p.value(p.at(0.5)))
                .map_err(|e| bad(path, format!("[parameters] {e}")))?;
        }
        let target = target(doc, path)?;
        let search = search_spec(doc, path, params.len())?;
        let cal = Calibration {
            file: path.to_path_buf(),
            name,
            base,
            parameters: params,
            target,
            search,
        };
        // The middle of the box must be a valid scenario: a key's type or unit is checked here.
        let mid = cal.candidate(&vec![0.5; cal.parameters.len()], None)?;
        crate::run::parse_scenario(&mid, "the middle of the parameters' box", &cal.base.dir)
            .map_err(|e| {
                bad(
                    path,
                    format!(
                        "[parameters] at the middle of their bounds the scenario is refused: {e}"
                    ),
                )
            })?;
        Ok(cal)
    }

    /// The most candidates the search asks for at once (the design, or a batch): more jobs
    /// would wait.
    pub fn widest(&self) -> usize {
        search::design_size(self.parameters.len()).max(self.search.batch)
    }

    /// The parameter values `values` as a scenario says them: `key = value, ...`.
    pub fn said(&self, values: &[f64]) -> String {
        self.parameters
            .iter()
            .zip(values)
            .map(|(p, x)| format!("{} = {}", p.key, keys::text(&p.value(*x))))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// The parameter values at `u` in the unit cube.
    pub fn values(&self, u: &[f64]) -> Vec<f64> {
        self.parameters
            .iter()
            .zip(u)
            .map(|(p, &u)| p.at(u))
            .collect()
    }

    /// The scenario text of the candidate at `u` (with packing seed `seed`, if given).
    pub fn candidate(&self, u: &[f64], seed: Option<i64>) -> Result<String> {
        let mut vals: Vec<toml_edit::Value> = self
            .parameters
            .iter()
            .zip(self.values(u))
            .map(|(p, x)| p.value(x))
            .collect();
        let mut edits: Vec<(&str, &toml_edit::Value)> = Vec::new();
        if let Some(s) = seed {
            vals.push(s.into());
        }
        for (k, v) in vals.iter().enumerate() {
            edits.push((
                self.parameters
                    .get(k)
                    .map(|p| p.key.as_str())
                    .unwrap_or("seed"),
                v,
            ));
        }
        self.base
            .edited(&edits, "A candidate of a calibration")
            .map_err(|e| bad(&self.file, format!("[parameters] {e}")))
    }
}

/// One evaluation's record.
#[derive(Clone, Debug)]
pub struct Record {
    /// Its number (from 1) and folder name.
    pub number: usize,
    /// Why it was asked for.
    pub phase: search::Phase,
    /// Where in the unit cube.
    pub u: Vec<f64>,
    /// The parameter values.
    pub values: Vec<f64>,
    /// How its run ended.
    pub outcome: batch::Outcome,
    /// Its misfit terms (empty when it did not finish).
    pub terms: Vec<(String, f64)>,
    /// Its misfit (NaN when it did not finish).
    pub misfit: f64,
    /// The final model's misfit there (NaN until the search ends, or without a model).
    pub modelled: f64,
    /// Its run folder (the first specimen's).
    pub dir: PathBuf,
    /// Every specimen's run folder.
    pub dirs: Vec<PathBuf>,
}

/// A calibration's result.
pub struct Done {
    /// Every evaluation in order.
    pub records: Vec<Record>,
    /// The best record's index: the lowest modelled misfit.
    pub best: Option<usize>,
    /// The search's record.
    pub trace: search::Trace,
    /// The output folder.
    pub out: PathBuf,
}

impl Calibration {
    /// Runs the search into `out` (reusing finished evaluations of an earlier call), then
    /// writes `calibration.csv`, `best.toml`, `sensitivity.csv` and the plots.
    pub fn run(&self, out: &Path, opt: &batch::Options) -> Result<Done> {
        batch::own_folder(out, "calibration")?;
        std::fs::create_dir_all(out.join("evaluations")).map_err(|e| {
            anyhow::anyhow!("cannot create {}: {e}", out.join("evaluations").display())
        })?;
        let settings = search::Settings {
            dimension: self.parameters.len(),
            evaluations: self.search.evaluations,
            seed: self.search.seed,
            batch: self.search.batch,
            tolerance: self.search.tolerance,
        };
        let mut records: Vec<Record> = Vec::new();
        let mut fatal: Option<anyhow::Error> = None;
        let specimens: Vec<Option<i64>> = if self.search.specimens.is_empty() {
            vec![None]
        } else {
            self.search.specimens.iter().map(|&s| Some(s)).collect()
        };
        let trace = search::minimise(&settings, |batch, phase| {
            let mut points = Vec::new();
            for (j, u) in batch.iter().enumerate() {
                let number = records.len() + j + 1;
                let said: Vec<String> = self
                    .parameters
                    .iter()
                    .zip(self.values(u))
                    .map(|(p, x)| {
                        format!(
                            "{}={}",
                            p.key.rsplit('.').next().unwrap_or(&p.key),
                            keys::text(&p.value(x)).trim_matches('"')
                        )
                    })
                    .collect();
                for seed in &specimens {
                    let text = match self.candidate(u, *seed) {
                        Ok(t) => t,
                        Err(e) => {
                            fatal = Some(e);
                            return None;
                        }
                    };
                    let (folder, label) = match seed {
                        None => (
                            format!("{number:04}"),
                            format!("#{number} {}", said.join(" ")),
                        ),
                        Some(s) => (
                            format!("{number:04}-seed-{s}"),
                            format!("#{number} {} seed={s}", said.join(" ")),
                        ),
                    };
                    points.push(batch::Point {
                        label,
                        dir: out.join("evaluations").join(folder),
                        text,
                        base: self.base.dir.clone(),
                    });
                }
            }
            let outcomes = batch::run(&points, opt, "evaluations");
            let mut misfits = Vec::new();
            let mut stop = false;
            let per = specimens.len();
            for (j, u) in batch.iter().enumerate() {
                let (ps, os) = (
                    &points[j * per..(j + 1) * per],
                    &outcomes[j * per..(j + 1) * per],
                );
                stop |= os.iter().any(|o| {
                    matches!(o.status, batch::Status::Interrupted | batch::Status::NotRun)
                });
                let dirs: Vec<PathBuf> = ps.iter().map(|p| p.dir.clone()).collect();
                // The evaluation's outcome: the first specimen's that did not finish, else done.
                let o = os
                    .iter()
                    .find(|o| !o.status.finished())
                    .or(os.first())
                    .cloned()
                    .expect("one specimen at least");
                let o = batch::Outcome {
                    status: o.status,
                    seconds: os.iter().map(|o| o.seconds).sum(),
                };
                let (terms, misfit, o) = match self.evaluate(&dirs, &o) {
                    Ok((t, m)) => (t, m, o),
                    Err(e) if e.downcast_ref::<InputError>().is_some() => {
                        fatal = Some(e);
                        (Vec::new(), f64::NAN, o)
                    }
                    Err(e) => (
                        Vec::new(),
                        f64::NAN,
                        batch::Outcome {
                            status: batch::Status::Failed(format!(
                                "its outputs cannot be read: {e:#}"
                            )),
                            seconds: o.seconds,
                        },
                    ),
                };
                misfits.push(misfit);
                records.push(Record {
                    number: records.len() + 1,
                    phase,
                    u: u.clone(),
                    values: self.values(u),
                    outcome: o,
                    terms,
                    misfit,
                    modelled: f64::NAN,
                    dir: dirs[0].clone(),
                    dirs,
                });
            }
            // What is known so far, in case the search stops here.
            if let Err(e) = output::write_csv(self, &records, None, out) {
                fatal = Some(e);
            }
            (!stop && fatal.is_none()).then_some(misfits)
        });
        if let Some(e) = fatal {
            return Err(e);
        }
        let best = trace.best;
        for (r, m) in records.iter_mut().zip(&trace.modelled) {
            r.modelled = *m;
        }
        let done = Done {
            records,
            best,
            trace,
            out: out.to_path_buf(),
        };
        output::write_all(self, &done)?;
        Ok(done)
    }

    /// The misfit terms and misfit of a finished evaluation (NaN when it did not finish): each
    /// term the mean of its specimens' (`dirs`).
    fn evaluate(&self, dirs: &[PathBuf], o: &batch::Outcome) -> Result<(Vec<(String, f64)>, f64)> {
        if !o.status.finished() {
            return Ok((Vec::new(), f64::NAN));
        }
        let mut sum: Vec<(String, f64)> = Vec::new();
        for dir in dirs {
            let curve = match &self.target.curve {
                Some(c) => Some(target::run_curve(
                    dir,
                    c.strain,
                    self.target.stage.as_deref(),
                )?),
                None => None,
            };
            let measures = if self.target.values.is_empty() {
                Vec::new()
            } else {
                study::measures::of_run(dir)?
            };
            let terms = target::terms(&self.target, curve.as_ref(), &measures)?;
            if sum.is_empty() {
                sum = terms;
            } else {
                for (s, (_, t)) in sum.iter_mut().zip(terms) {
                    s.1 += t;
                }
            }
        }
        for s in &mut sum {
            s.1 /= dirs.len() as f64;
        }
        let m = target::misfit(&sum, &self.target);
        Ok((sum, m))
    }
}
