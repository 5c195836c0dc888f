//! Studies: a base scenario run at every combination (or the zipped lists) of the values given
//! to some of its keys, each point in its own run folder, and `study.csv` gathering what each
//! point's stages measured; plus the machinery calibrations share with them (dotted-key edits,
//! batches of runs, measures). The file format is in docs/study.md.

pub mod batch;
pub mod keys;
pub mod measures;
pub mod plots;

use crate::InputError;
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};

/// The study file version this build reads.
pub const VERSION: i64 = 1;

/// A scenario file that a study or a calibration starts from.
#[derive(Clone, Debug)]
pub struct Base {
    /// Its text.
    pub text: String,
    /// Its path as given (messages).
    pub file: PathBuf,
    /// The folder its relative paths are relative to.
    pub dir: PathBuf,
    /// Its TOML document, edited for each point.
    pub doc: toml_edit::DocumentMut,
}

impl Base {
    /// Reads the scenario `name` of the file `of` (relative to that file's folder); `key` names
    /// the setting in messages.
    pub fn read(name: &str, of: &Path, key: &str) -> Result<Base> {
        let file = of.parent().unwrap_or(Path::new("")).join(name);
        let text = std::fs::read_to_string(&file).map_err(|e| {
            InputError(format!(
                "{}: {key} = {name:?}: cannot read {} ({e}); the path is relative to this file",
                of.display(),
                file.display()
            ))
        })?;
        Base::from_text(text, file)
    }

    /// A base scenario from its text, as if read from `file`.
    pub fn from_text(text: String, file: PathBuf) -> Result<Base> {
        let dir = file.parent().map(Path::to_path_buf).unwrap_or_default();
        Base::with_dir(text, file, dir)
    }

    /// A base scenario from its text, named `file` in messages, its relative paths relative to
    /// `dir`.
    pub fn with_dir(text: String, file: PathBuf, dir: PathBuf) -> Result<Base> {
        // The scenario's own check first: its message is the one `conbal check` gives.
        crate::run::parse_scenario(&text, &file.display().to_string(), &dir)?;
        let doc = text
            .parse::<toml_edit::DocumentMut>()
            .map_err(|e| InputError(format!("{}: {e}", file.display())))?;
        Ok(Base {
            text,
            file,
            dir,
            doc,
        })
    }

    /// The scenario text with `edits` made (dotted keys and values), headed by a comment that
    /// says them.
    pub fn edited(
        &self,
        edits: &[(&str, &toml_edit::Value)],
        what: &str,
    ) -> Result<String, keys::KeyError> {
        let mut doc = self.doc.clone();
        for (k, v) in edits {
            keys::set(&mut doc, k, (*v).clone())?;
        }
        let said: Vec<String> = edits
            .iter()
            .map(|(k, v)| format!("{k} = {}", keys::text(v)))
            .collect();
        Ok(format!(
            "# {what} of {}: {}\n{doc}",
            self.file
                .file_name()
                .map(|n| n.to_string_lossy())
                .unwrap_or_default(),
            said.join(", ")
        ))
    }
}

/// A study or calibration file's TOML document, or the parser's message naming the file.
pub fn document(path: &Path) -> Result<toml_edit::DocumentMut> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| InputError(format!("{}: cannot read it ({e})", path.display())))?;
    text.parse::<toml_edit::DocumentMut>()
        .map_err(|e| InputError(format!("{}: not a TOML file:\n{e}", path.display())).into())
}

/// Refuses keys of `table` (at `at`, "" for the top level) other than `allowed`.
pub fn only_keys(
    table: &dyn toml_edit::TableLike,
    allowed: &[&str],
    file: &Path,
    at: &str,
) -> Result<()> {
    for (k, _) in table.iter() {
        if !allowed.contains(&k) {
            let place = if at.is_empty() {
                String::new()
            } else {
                format!("[{at}] ")
            };
            return Err(InputError(format!(
                "{}: {place}unknown key {k:?}; allowed: {}",
                file.display(),
                allowed.join(", ")
            ))
            .into());
        }
    }
    Ok(())
}

/// Checks `version = 1`.
pub fn check_version(doc: &toml_edit::DocumentMut, file: &Path) -> Result<()> {
    match doc.get("version").and_then(|v| v.as_integer()) {
        Some(VERSION) => Ok(()),
        Some(v) => Err(InputError(format!(
            "{}: version = {v}: this conbal reads version {VERSION}",
            file.display()
        ))
        .into()),
        None => Err(InputError(format!(
            "{}: version = {VERSION} is required (the file format's version)",
            file.display()
        ))
        .into()),
    }
}

/// A required string `key` of `doc`.
pub fn string_key(
    doc: &toml_edit::DocumentMut,
    key: &str,
    file: &Path,
    example: &str,
) -> Result<String> {
    match doc.get(key) {
        Some(v) => v.as_str().map(str::to_string).ok_or_else(|| {
            InputError(format!(
                "{}: {key} = {}: a string, e.g. {key} = {example}",
                file.display(),
                v.to_string().trim()
            ))
            .into()
        }),
        None => Err(InputError(format!(
            "{}: {key} is required, e.g. {key} = {example}",
            file.display()
        ))
        .into()),
    }
}

/// A CSV cell: quoted when it holds a comma, a quote or a line break.
pub fn cell(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// A number in a CSV cell: empty when not finite (pandas reads it as NaN).
pub fn num(v: f64) -> String {
    if v.is_finite() {
        format!("{v}")
    } else {
        String::new()
    }
}

/// A varied value as a number: a bare number, or a quantity in SI ("70 %" → 0.7); `None` for
/// anything else (a name, a table).
pub fn numeric(v: &toml_edit::Value) -> Option<f64> {
    match v {
        toml_edit::Value::Integer(i) => Some(*i.value() as f64),
        toml_edit::Value::Float(f) => Some(*f.value()),
        toml_edit::Value::String(s) => conbal_scenario::units::any_to_si(s.value()),
        _ => None,
    }
}

/// A varied value in a study.csv cell: its number in SI when it has one, else its TOML text
/// without quotes.
pub fn shown(v: &toml_edit::Value) -> String {
    match (numeric(v), v) {
        (Some(x), _) => format!("{x}"),
        (None, toml_edit::Value::String(s)) => s.value().to_string(),
        (None, _) => keys::text(v),
    }
}

/// One varied key and its values.
#[derive(Clone, Debug)]
pub struct Varied {
    /// The dotted key.
    pub key: String,
    /// Its values, in the file's order.
    pub values: Vec<toml_edit::Value>,
}

/// A study: its base scenario and what varies.
#[derive(Clone, Debug)]
pub struct Study {
    /// The study file (messages).
    pub file: PathBuf,
    /// Default output folder name (`name`, else the file's stem).
    pub name: String,
    /// The base scenario.
    pub base: Base,
    /// The varied keys in the file's order.
    pub vary: Vec<Varied>,
    /// Zipped lists (the k-th values together) instead of every combination.
    pub zip: bool,
}

/// The leaves of a table of dotted keys, written quoted (`"material.friction" = ...`) or as
/// nested tables (`[vary.material]` then `friction = ...`): each key path and its item. A table
/// is walked into unless `leaf` says it is a value itself (bounds `{ min, max }`).
pub fn dotted<'t>(
    t: &'t dyn toml_edit::TableLike,
    leaf: &dyn Fn(&toml_edit::Item) -> bool,
) -> Vec<(String, &'t toml_edit::Item)> {
    fn walk<'t>(
        t: &'t dyn toml_edit::TableLike,
        at: &str,
        leaf: &dyn Fn(&toml_edit::Item) -> bool,
        out: &mut Vec<(String, &'t toml_edit::Item)>,
    ) {
        for (k, item) in t.iter() {
            let key = if at.is_empty() {
                k.to_string()
            } else {
                format!("{at}.{k}")
            };
            match item.as_table_like() {
                Some(inner) if !leaf(item) => walk(inner, &key, leaf, out),
                _ => out.push((key, item)),
            }
        }
    }
    let mut out = Vec::new();
    walk(t, "", leaf, &mut out);
    out
}

/// The varied keys of `[vary]`, each a non-empty list of values.
fn vary_leaves(t: &dyn toml_edit::TableLike, file: &Path) -> Result<Vec<Varied>> {
    let mut out = Vec::new();
    for (key, item) in dotted(t, &|_| false) {
        match item {
            toml_edit::Item::Value(toml_edit::Value::Array(a)) if !a.is_empty() => {
                out.push(Varied {
                    key,
                    values: a.iter().cloned().collect(),
                });
            }
            toml_edit::Item::Value(toml_edit::Value::Array(_)) => {
                return Err(InputError(format!(
                    "{}: [vary] {key:?} = []: give at least one value",
                    file.display()
                ))
                .into());
            }
            other => {
                return Err(InputError(format!(
                    "{}: [vary] {key:?} = {}: a list of the values to run, e.g. \
                     \"material.friction\" = [0.3, 0.5]",
                    file.display(),
                    other.to_string().trim()
                ))
                .into())
            }
        }
    }
    Ok(out)
}

impl Study {
    /// Reads and checks the study file `path` (and its base scenario).
    pub fn read(path: &Path) -> Result<Study> {
        let doc = document(path)?;
        let scenario = string_key(&doc, "scenario", path, "\"base.toml\"")?;
        let base = Base::read(&scenario, path, "scenario")?;
        Study::from_document(&doc, path, base)
    }

    /// The study of the document `doc` (of the file `file`, for messages and the default name)
    /// over `base`, its `scenario` key not read.
    pub fn from_document(doc: &toml_edit::DocumentMut, path: &Path, base: Base) -> Result<Study> {
        only_keys(
            doc.as_table(),
            &["version", "scenario", "name", "combine", "vary"],
            path,
            "",
        )?;
        check_version(doc, path)?;
        let zip = match doc.get("combine").map(|v| v.as_str()) {
            None | Some(Some("grid")) => false,
            Some(Some("zip")) => true,
            Some(_) => {
                return Err(InputError(format!(
                    "{}: combine = {}: \"grid\" (every combination, the default) or \"zip\" \
                     (the k-th values of every list together)",
                    path.display(),
                    doc["combine"].to_string().trim()
                ))
                .into())
            }
        };
        let name = match doc.get("name") {
            None => path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "study".into()),
            Some(_) => string_key(doc, "name", path, "\"friction-sweep\"")?,
        };
        let table = doc
            .get("vary")
            .and_then(|v| v.as_table_like())
            .ok_or_else(|| {
                InputError(format!(
                    "{}: [vary] is required: the dotted keys of the scenario to vary, with \
                     their values, e.g. \"material.friction\" = [0.3, 0.5]",
                    path.display()
                ))
            })?;
        let vary = vary_leaves(table, path)?;
        if vary.is_empty() {
            return Err(InputError(format!("{}: [vary] names no key", path.display())).into());
        }
        let study = Study {
            file: path.to_path_buf(),
            name,
            base,
            vary,
            zip,
        };
        study.check()?;
        Ok(study)
    }

    /// Refuses zipped lists of unequal lengths and keys the scenario cannot take.
    fn check(&self) -> Result<()> {
        if self.zip {
            let n = self.vary[0].values.len();
            if let Some(v) = self.vary.iter().find(|v| v.values.len() != n) {
                return Err(InputError(format!(
                    "{}: combine = \"zip\" takes lists of one length: {:?} has {}, {:?} has {n}",
                    self.file.display(),
                    v.key,
                    v.values.len(),
                    self.vary[0].key
                ))
                .into());
            }
        }
        for (k, v) in self.vary.iter().enumerate() {
            if let Some(w) = self.vary[..k].iter().find(|w| w.key == v.key) {
                return Err(InputError(format!(
                    "{}: [vary] names {:?} twice",
                    self.file.display(),
                    w.key
                ))
                .into());
            }
            let mut doc = self.base.doc.clone();
            keys::set(&mut doc, &v.key, v.values[0].clone())
                .map_err(|e| InputError(format!("{}: [vary] {e}", self.file.display())))?;
        }
        Ok(())
    }

    /// The value indices of each point: every combination (the first key slowest), or zipped.
    pub fn combinations(&self) -> Vec<Vec<usize>> {
        if self.zip {
            return (0..self.vary[0].values.len())
                .map(|k| vec![k; self.vary.len()])
                .collect();
        }
        let mut out = vec![Vec::new()];
        for v in &self.vary {
            out = out
                .into_iter()
                .flat_map(|c| {
                    (0..v.values.len()).map(move |k| {
                        let mut c = c.clone();
                        c.push(k);
                        c
                    })
                })
                .collect();
        }
        out
    }

    /// The short name of each key in point labels: its last part, or the whole key where two
    /// last parts agree.
    fn short_names(&self) -> Vec<String> {
        let last = |k: &str| k.rsplit('.').next().unwrap_or(k).to_string();
        self.vary
            .iter()
            .map(|v| {
                let l = last(&v.key);
                if self.vary.iter().filter(|w| last(&w.key) == l).count() > 1 {
                    v.key.clone()
                } else {
                    l
                }
            })
            .collect()
    }

    /// The points, each with its folder under `out/points/`, named by its values.
    pub fn points(&self, out: &Path) -> Result<Vec<StudyPoint>> {
        let short = self.short_names();
        let mut points: Vec<StudyPoint> = Vec::new();
        for combo in self.combinations() {
            let values: Vec<toml_edit::Value> = combo
                .iter()
                .zip(&self.vary)
                .map(|(&k, v)| v.values[k].clone())
                .collect();
            let label = short
                .iter()
                .zip(&values)
                .map(|(s, v)| format!("{s}={}", keys::text(v).trim_matches('"')))
                .collect::<Vec<_>>()
                .join(" ");
            let mut folder = folder_name(&label);
            let mut n = 2;
            while points.iter().any(|p| p.folder == folder) {
                folder = format!("{}-{n}", folder_name(&label));
                n += 1;
            }
            let edits: Vec<(&str, &toml_edit::Value)> = self
                .vary
                .iter()
                .map(|v| v.key.as_str())
                .zip(&values)
                .collect();
            let text = self
                .base
                .edited(&edits, "A point of a study")
                .map_err(|e| InputError(format!("{}: [vary] {e}", self.file.display())))?;
            points.push(StudyPoint {
                values,
                point: batch::Point {
                    label,
                    dir: out.join("points").join(&folder),
                    text,
                    base: self.base.dir.clone(),
                },
                folder,
            });
        }
        Ok(points)
    }
}

/// A folder name from a label: letters, digits and `.-_=` kept, `%` as `pct`, the rest `_`.
pub fn folder_name(label: &str) -> String {
    let mut s = String::new();
    for c in label.chars() {
        match c {
            c if c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '_' | '=') => s.push(c),
            '%' => s.push_str("pct"),
            ' ' => s.push('_'),
            _ => s.push('_'),
        }
    }
    let s = s.trim_matches('_').to_string();
    if s.len() > 150 {
        // Long labels: a prefix and a checksum of the whole, so names stay distinct.
        format!("{}-{:08x}", &s[..120], crc32fast::hash(label.as_bytes()))
    } else if s.is_empty() {
        "point".into()
    } else {
        s
    }
}

/// A point of a study: its values of the varied keys and its run.
#[derive(Clone, Debug)]
pub struct StudyPoint {
    /// The value of each varied key.
    pub values: Vec<toml_edit::Value>,
    /// Its folder's name under `points/`.
    pub folder: String,
    /// Its run.
    pub point: batch::Point,
}

/// A study's result: one row per point.
pub struct Table {
    /// The varied keys.
    pub keys: Vec<String>,
    /// The measure columns, in order of first appearance.
    pub measures: Vec<String>,
    /// Each point, its outcome and its measures (empty when it did not finish).
    pub rows: Vec<(StudyPoint, batch::Outcome, measures::Measures)>,
    /// The column prefix and type of each stage (of the first finished point).
    pub stages: Vec<(String, String)>,
}

impl Table {
    /// `study.csv`: `point`, `status`, `error`, `folder`, `seconds`, the varied keys, then the
    /// measures.
    pub fn csv(&self) -> String {
        let mut s = String::from("point,status,error,folder,seconds");
        for k in self.keys.iter().chain(&self.measures) {
            s.push(',');
            s.push_str(&cell(k));
        }
        s.push('\n');
        for (p, o, m) in &self.rows {
            s.push_str(&format!(
                "{},{},{},{},{}",
                cell(&p.point.label),
                o.status.name(),
                cell(o.status.error()),
                cell(&format!("points/{}", p.folder)),
                num(o.seconds)
            ));
            for v in &p.values {
                s.push(',');
                s.push_str(&cell(&shown(v)));
            }
            for k in &self.measures {
                let v = m
                    .iter()
                    .find(|(n, _)| n == k)
                    .map(|(_, v)| *v)
                    .unwrap_or(f64::NAN);
                s.push(',');
                s.push_str(&num(v));
            }
            s.push('\n');
        }
        s
    }

    /// The column `measure` over the rows (NaN where not measured).
    pub fn column(&self, measure: &str) -> Vec<f64> {
        self.rows
            .iter()
            .map(|(_, _, m)| {
                m.iter()
                    .find(|(n, _)| n == measure)
                    .map(|(_, v)| *v)
                    .unwrap_or(f64::NAN)
            })
            .collect()
    }
}

/// What a study run found: its table and the counts by status.
pub struct Done {
    /// The table written as `study.csv`.
    pub table: Table,
    /// The output folder.
    pub out: PathBuf,
    /// Whether an interrupt stopped it.
    pub interrupted: bool,
}

impl Study {
    /// Runs the points missing from `out` (reusing finished ones, resuming interrupted ones),
    /// then writes `out/study.csv` and the plots in `out/plots`.
    pub fn run(&self, out: &Path, opt: &batch::Options) -> Result<Done> {
        batch::own_folder(out, "study")?;
        let points = self.points(out)?;
        // A key or value every point refuses is the file's mistake: say it before running.
        let refused: Vec<String> = points
            .iter()
            .filter(|p| !batch::is_finished(&p.point.dir, &p.point.text))
            .map(|p| {
                crate::run::parse_scenario(&p.point.text, &p.point.label, &p.point.base)
                    .err()
                    .map(|e| e.to_string())
            })
            .collect::<Option<Vec<_>>>()
            .unwrap_or_default();
        if !refused.is_empty() && refused.len() == points.len() {
            return Err(InputError(format!(
                "{}: every point's scenario is refused; the first ({}):\n{}",
                self.file.display(),
                points[0].point.label,
                refused[0]
            ))
            .into());
        }
        std::fs::create_dir_all(out.join("points"))
            .with_context(|| format!("cannot create {}", out.join("points").display()))?;
        let runs: Vec<batch::Point> = points.iter().map(|p| p.point.clone()).collect();
        let outcomes = batch::run(&runs, opt, "points");
        let mut rows = Vec::new();
        let mut names: Vec<String> = Vec::new();
        for (p, o) in points.into_iter().zip(outcomes) {
            let (o, m) = if o.status.finished() {
                match measures::of_run(&p.point.dir) {
                    Ok(m) => (o, m),
                    Err(e) => (
                        batch::Outcome {
                            status: batch::Status::Failed(format!(
                                "its outputs cannot be read: {e:#}"
                            )),
                            seconds: o.seconds,
                        },
                        Vec::new(),
                    ),
                }
            } else {
                (o, Vec::new())
            };
            for (k, _) in &m {
                if !names.contains(k) {
                    names.push(k.clone());
                }
            }
            rows.push((p, o, m));
        }
        let interrupted = rows.iter().any(|(_, o, _)| {
            matches!(o.status, batch::Status::Interrupted | batch::Status::NotRun)
        });
        let stages = rows
            .iter()
            .find(|(_, o, _)| o.status.finished())
            .map(|(p, _, _)| measures::stage_types(&p.point.dir))
            .unwrap_or_default();
        let table = Table {
            keys: self.vary.iter().map(|v| v.key.clone()).collect(),
            measures: names,
            rows,
            stages,
        };
        crate::io::write_atomic(&out.join("study.csv"), table.csv().as_bytes())?;
        plots::write(&table, &out.join("plots"))?;
        Ok(Done {
            table,
            out: out.to_path_buf(),
            interrupted,
        })
    }
}
