//! `conbal._conbal`: the Python module over the conbal library. Nothing is implemented twice:
//! scenarios are parsed and validated by `conbal-scenario`, runs are written by the command
//! line's own writer (`conbal::run`), the engine is `conbal-core`, statistics are
//! `conbal-stats`. The GIL is released while the engine steps; a pending KeyboardInterrupt is
//! polled every 20 ms and stops the work after the current step.

use conbal::io::checkpoint;
use conbal::run::{parse_scenario, run_scenario, thread_count};
use conbal_core::program::{Flow, Observer, Run};
use conbal_core::step::Pipeline;
use glam_shim::{m3, v3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::{
    PyKeyError, PyKeyboardInterrupt, PyRuntimeError, PyTypeError, PyValueError,
};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString};
use std::path::{Path, PathBuf};

create_exception!(
    _conbal,
    ScenarioError,
    PyValueError,
    "An invalid scenario, laboratory file or checkpoint: the command line's message."
);
create_exception!(
    _conbal,
    RunError,
    PyRuntimeError,
    "A run that stopped on a failure (non-finite forces, a runaway particle, a lost cell)."
);

/// Small conversions of glam's types to flat arrays.
mod glam_shim {
    use conbal_core::glam::{DMat3, DVec3};
    /// A vector as [x, y, z].
    pub fn v3(v: DVec3) -> [f64; 3] {
        v.to_array()
    }
    /// A matrix as rows: m3(m)[a][b] = m_ab.
    pub fn m3(m: &DMat3) -> [[f64; 3]; 3] {
        let c = m.to_cols_array_2d();
        let mut r = [[0.0; 3]; 3];
        for (a, row) in r.iter_mut().enumerate() {
            for (b, x) in row.iter_mut().enumerate() {
                *x = c[b][a];
            }
        }
        r
    }
}

/// The Python exception of a library error: interrupts, bad input, run failures.
fn to_py(e: anyhow::Error) -> PyErr {
    if e.downcast_ref::<conbal::interrupt::Interrupted>().is_some() {
        PyKeyboardInterrupt::new_err("interrupted")
    } else if e.downcast_ref::<conbal::InputError>().is_some() {
        ScenarioError::new_err(format!("{e:#}"))
    } else {
        RunError::new_err(format!("{e:#}"))
    }
}

/// The host's interrupt check: a pending KeyboardInterrupt (or another signal's exception).
fn python_interrupted() -> bool {
    Python::with_gil(|py| py.check_signals().is_err())
}

/// Runs `f` without the GIL on `threads` workers: the global pool when it has that size (set on
/// first use), else a pool of its own.
fn engine<T: Send>(
    py: Python<'_>,
    threads: Option<usize>,
    f: impl FnOnce() -> T + Send,
) -> PyResult<T> {
    conbal::interrupt::set_poll(python_interrupted);
    conbal::interrupt::clear();
    let n = thread_count(threads).map_err(to_py)?;
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build_global();
    let out = if rayon::current_num_threads() == n {
        py.allow_threads(f)
    } else {
        let pool = pool_of(n)?;
        py.allow_threads(|| pool.install(f))
    };
    Ok(out)
}

/// A pool of `n` workers other than the global one, built once per size (building one spawns
/// its threads: some 100 µs).
fn pool_of(n: usize) -> PyResult<std::sync::Arc<rayon::ThreadPool>> {
    use std::collections::HashMap;
    use std::sync::{Arc, Mutex, OnceLock};
    static POOLS: OnceLock<Mutex<HashMap<usize, Arc<rayon::ThreadPool>>>> = OnceLock::new();
    let mut pools = POOLS
        .get_or_init(|| Mutex::new(HashMap::new()))
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    if let Some(p) = pools.get(&n) {
        return Ok(p.clone());
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        .build()
        .map_err(|e| RunError::new_err(e.to_string()))?;
    let pool = Arc::new(pool);
    pools.insert(n, pool.clone());
    Ok(pool)
}

/// A scenario: the text of a scenario file, where it came from, and edits by dotted keys.
#[pyclass(module = "conbal._conbal")]
#[derive(Clone)]
struct Scenario {
    doc: toml_edit::DocumentMut,
    file: String,
    base: PathBuf,
}

/// The TOML document of `text`, or the parser's message as a ScenarioError.
fn document(text: &str, file: &str) -> PyResult<toml_edit::DocumentMut> {
    text.parse::<toml_edit::DocumentMut>().map_err(|_| {
        match parse_scenario(text, file, Path::new(".")) {
            Err(e) => to_py(e),
            Ok(_) => ScenarioError::new_err(format!("{file}: not a TOML document")),
        }
    })
}

/// A Python value as a TOML value: bool, int, float, str, list, dict.
fn toml_value(v: &Bound<'_, PyAny>) -> PyResult<toml_edit::Value> {
    if v.is_instance_of::<PyBool>() {
        return Ok(v.extract::<bool>()?.into());
    }
    if v.is_instance_of::<PyInt>() {
        return Ok(v.extract::<i64>()?.into());
    }
    if v.is_instance_of::<PyFloat>() {
        return Ok(v.extract::<f64>()?.into());
    }
    if v.is_instance_of::<PyString>() {
        return Ok(v.extract::<String>()?.into());
    }
    // numpy's scalars and 0-d arrays: an integer type has __index__, a float one __float__ (a
    // numpy.bool_ has neither as an int, and is taken as a bool).
    if v.hasattr("dtype")? {
        let kind: String = v.getattr("dtype")?.getattr("kind")?.extract()?;
        match kind.as_str() {
            "b" => return Ok(v.call_method0("__bool__")?.extract::<bool>()?.into()),
            "i" | "u" => return Ok(v.call_method0("__index__")?.extract::<i64>()?.into()),
            "f" => return Ok(v.call_method0("__float__")?.extract::<f64>()?.into()),
            _ => {}
        }
    }
    if let Ok(t) = v.downcast::<pyo3::types::PyTuple>() {
        let mut a = toml_edit::Array::new();
        for x in t.iter() {
            a.push(toml_value(&x)?);
        }
        return Ok(toml_edit::Value::Array(a));
    }
    if let Ok(l) = v.downcast::<PyList>() {
        let mut a = toml_edit::Array::new();
        for x in l.iter() {
            a.push(toml_value(&x)?);
        }
        return Ok(toml_edit::Value::Array(a));
    }
    if let Ok(d) = v.downcast::<PyDict>() {
        let mut t = toml_edit::InlineTable::new();
        for (k, x) in d.iter() {
            t.insert(&k.extract::<String>()?, toml_value(&x)?);
        }
        return Ok(toml_edit::Value::InlineTable(t));
    }
    Err(PyTypeError::new_err(format!(
        "a scenario value is a bool, int, float, str, list, tuple or dict (numpy scalars \
         included), not {}",
        v.get_type().name()?
    )))
}

/// A TOML value as a Python object.
fn py_value(py: Python<'_>, v: &toml_edit::Item) -> PyResult<PyObject> {
    use toml_edit::{Item, Value};
    Ok(match v {
        Item::Value(Value::String(s)) => s.value().into_pyobject(py)?.into_any().unbind(),
        Item::Value(Value::Integer(i)) => i.value().into_pyobject(py)?.into_any().unbind(),
        Item::Value(Value::Float(f)) => f.value().into_pyobject(py)?.into_any().unbind(),
        Item::Value(Value::Boolean(b)) => {
            b.value().into_pyobject(py)?.to_owned().into_any().unbind()
        }
        Item::Value(Value::Array(a)) => {
            let l = PyList::empty(py);
            for x in a.iter() {
                l.append(py_value(py, &Item::Value(x.clone()))?)?;
            }
            l.into_any().unbind()
        }
        Item::Value(Value::InlineTable(t)) => {
            let d = PyDict::new(py);
            for (k, x) in t.iter() {
                d.set_item(k, py_value(py, &Item::Value(x.clone()))?)?;
            }
            d.into_any().unbind()
        }
        Item::Table(t) => {
            let d = PyDict::new(py);
            for (k, x) in t.iter() {
                d.set_item(k, py_value(py, x)?)?;
            }
            d.into_any().unbind()
        }
        Item::ArrayOfTables(a) => {
            let l = PyList::empty(py);
            for t in a.iter() {
                l.append(py_value(py, &Item::Table(t.clone()))?)?;
            }
            l.into_any().unbind()
        }
        other => other.to_string().into_pyobject(py)?.into_any().unbind(),
    })
}

/// A dotted-key error as Python's KeyError.
fn key_error(e: conbal::study::keys::KeyError) -> PyErr {
    PyKeyError::new_err(e.0)
}

impl Scenario {
    fn parsed(&self) -> PyResult<conbal_scenario::Scenario> {
        parse_scenario(&self.doc.to_string(), &self.file, &self.base).map_err(to_py)
    }
}

#[pymethods]
impl Scenario {
    /// A scenario from a file; relative paths in it (a packing file) are relative to the file.
    #[staticmethod]
    fn from_file(path: PathBuf) -> PyResult<Scenario> {
        let text = std::fs::read_to_string(&path).map_err(|e| {
            ScenarioError::new_err(format!(
                "{}: cannot read the scenario ({e})",
                path.display()
            ))
        })?;
        let file = path.display().to_string();
        Ok(Scenario {
            doc: document(&text, &file)?,
            file,
            base: path.parent().map(Path::to_path_buf).unwrap_or_default(),
        })
    }

    /// A scenario from TOML text; `base` resolves relative paths (default: the working folder).
    #[staticmethod]
    #[pyo3(signature = (text, base = None))]
    fn from_toml(text: &str, base: Option<PathBuf>) -> PyResult<Scenario> {
        let file = "Scenario.from_toml()".to_string();
        Ok(Scenario {
            doc: document(text, &file)?,
            file,
            base: base.unwrap_or_else(|| PathBuf::from(".")),
        })
    }

    /// The built-in quick start (a 2D monolayer of 500 spheres sheared at constant p).
    #[staticmethod]
    fn quickstart() -> PyResult<Scenario> {
        Ok(Scenario {
            doc: document(conbal::run::QUICKSTART, "Scenario.quickstart()")?,
            file: "Scenario.quickstart()".into(),
            base: PathBuf::from("."),
        })
    }

    /// The scenario as TOML text (comments and layout of the original kept).
    fn to_toml(&self) -> String {
        self.doc.to_string()
    }

    /// Validates the scenario as `conbal check` does (and builds its packing); raises
    /// ScenarioError with the command line's message.
    fn check(&self, py: Python<'_>) -> PyResult<()> {
        let sc = self.parsed()?;
        py.allow_threads(|| sc.build().map(|_| ()))
            .map_err(|e| ScenarioError::new_err(e.to_string()))
    }

    /// Sets the value at a dotted path of TOML keys (`"packing.count"`, `"stage.2.strain"`);
    /// values as in files (`"0.5 %"`, `"100 kPa"`, numbers, booleans, lists, dicts).
    fn set(&mut self, path: &str, value: &Bound<'_, PyAny>) -> PyResult<()> {
        let v = toml_value(value)?;
        conbal::study::keys::set(&mut self.doc, path, v).map_err(key_error)
    }

    /// The value at a dotted path (KeyError when it is not set).
    fn get(&self, py: Python<'_>, path: &str) -> PyResult<PyObject> {
        match conbal::study::keys::get(&self.doc, path).map_err(key_error)? {
            Some(item) => py_value(py, &item),
            None => Err(PyKeyError::new_err(format!("{path:?} is not set"))),
        }
    }

    /// The run's name: the `name` key, else the file's stem (the default output folder).
    #[getter]
    fn name(&self) -> PyResult<String> {
        Ok(self.parsed()?.name)
    }

    fn __repr__(&self) -> String {
        format!("Scenario({:?})", self.file)
    }

    fn __copy__(&self) -> Scenario {
        self.clone()
    }

    fn copy(&self) -> Scenario {
        self.clone()
    }
}

/// Runs `scenario` as `conbal run` does into `out`; returns the output folder.
#[pyfunction]
#[pyo3(signature = (scenario, out = None, threads = None, progress = false, force = false))]
fn run_folder(
    py: Python<'_>,
    scenario: &Scenario,
    out: Option<PathBuf>,
    threads: Option<usize>,
    progress: bool,
    force: bool,
) -> PyResult<PathBuf> {
    let sc = scenario.parsed()?;
    let text = scenario.doc.to_string();
    let n = thread_count(threads).map_err(to_py)?;
    engine(py, threads, || {
        run_scenario(&sc, &text, out, n, !progress, force, None, progress)
    })?
    .map_err(|e| in_python_terms(to_py(e), py))
}

/// Continues a run from a checkpoint as `conbal resume` does, into `out` (default: the
/// checkpoint's folder); returns the output folder.
#[pyfunction]
#[pyo3(signature = (checkpoint, out = None, threads = None, progress = false))]
fn resume_folder(
    py: Python<'_>,
    checkpoint: PathBuf,
    out: Option<PathBuf>,
    threads: Option<usize>,
    progress: bool,
) -> PyResult<PathBuf> {
    let n = thread_count(threads).map_err(to_py)?;
    engine(py, threads, || {
        conbal::run::resume_into(&checkpoint, out, n, !progress, None, progress)
    })?
    .map_err(|e| in_python_terms(to_py(e), py))
}

/// An error of the command line's code said in Python's terms: the options of `conbal run` and
/// `conbal resume` as this module's arguments and functions.
fn in_python_terms(e: PyErr, py: Python<'_>) -> PyErr {
    let msg = e.value(py).to_string();
    let said = msg
        .replace("`--force`", "`force=True`")
        .replace("with `--out`", "with `out=`")
        .replace("`--out`", "`out=`")
        .replace("`conbal resume ", "`conbal.resume(\"")
        .replace(".ckpt` continues it", ".ckpt\")` continues it");
    if said == msg {
        return e;
    }
    if e.is_instance_of::<ScenarioError>(py) {
        ScenarioError::new_err(said)
    } else {
        RunError::new_err(said)
    }
}

/// The single-contact laboratory on the text of a laboratory file: `contact.csv` as text.
#[pyfunction]
fn contact_lab_csv(py: Python<'_>, text: &str, file: &str) -> PyResult<String> {
    py.allow_threads(|| conbal::cmd::contact::contact_csv(text, file))
        .map(|(csv, _)| csv)
        .map_err(to_py)
}

/// The critical-state figure of run folders `dirs` (as `conbal plot DIRS --out OUT`): writes
/// `OUT/critical_state.png` and `.svg`, returns their paths.
#[pyfunction]
fn critical_state_figure(py: Python<'_>, dirs: Vec<String>, out: &str) -> PyResult<Vec<String>> {
    let dirs: Vec<std::path::PathBuf> = dirs.into_iter().map(Into::into).collect();
    py.allow_threads(|| conbal::cmd::plot::critical_state(&dirs, std::path::Path::new(out)))
        .map(|v| v.into_iter().map(|p| p.display().to_string()).collect())
        .map_err(to_py)
}

/// Stops a stepping call after `left` steps, at the end of stage `stage`, or on an interrupt.
struct Until {
    left: u64,
    stage: Option<usize>,
    interrupted: bool,
    /// Results of experiment stages met on the way: (stage index, JSON).
    experiments: Vec<(usize, String)>,
}

impl Observer for Until {
    fn experiment(
        &mut self,
        _: &Run,
        index: usize,
        result: &conbal_core::program::Experiment,
    ) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
        self.experiments
            .push((index, serde_json::to_string(result)?));
        Ok(())
    }
    fn stop(&self) -> conbal_core::program::Stop {
        conbal::interrupt::STOP
    }
    fn step(&mut self, _: &Run) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        self.left = self.left.saturating_sub(1);
        if conbal::interrupt::received().is_some() {
            self.interrupted = true;
            return Ok(Flow::Stop);
        }
        Ok(if self.left == 0 {
            Flow::Stop
        } else {
            Flow::Continue
        })
    }
    fn stage_end(
        &mut self,
        _: &Run,
        index: usize,
    ) -> Result<Flow, Box<dyn std::error::Error + Send + Sync>> {
        Ok(if self.stage == Some(index) {
            Flow::Stop
        } else {
            Flow::Continue
        })
    }
}

/// A simulation in memory: the engine stepped from Python, its state read as numpy arrays.
#[pyclass(module = "conbal._conbal")]
struct Simulation {
    run: Run,
    pipe: Pipeline,
    threads: Option<usize>,
    name: String,
    output: conbal_scenario::OutputConfig,
    scenario: String,
    /// Results of the experiment stages run so far: (stage index, JSON).
    experiments: Vec<(usize, String)>,
}

impl Simulation {
    fn advance(&mut self, py: Python<'_>, mut until: Until) -> PyResult<()> {
        if self.run.finished() {
            return Ok(());
        }
        let (run, pipe) = (&mut self.run, &mut self.pipe);
        let res = engine(py, self.threads, || {
            let r = run.run(pipe, &mut until);
            // Inside an experiment stage, which stays current, to be redone.
            let stopped = conbal::interrupt::received().is_some();
            (r, until.interrupted || stopped)
        })?;
        conbal::interrupt::clear();
        let (r, interrupted) = res;
        self.experiments.append(&mut until.experiments);
        r.map_err(|e| RunError::new_err(e.to_string()))?;
        if interrupted {
            return Err(PyKeyboardInterrupt::new_err(
                "interrupted after a whole step (inside an experiment stage: at its start, where \
                 it is redone); the simulation can go on",
            ));
        }
        Ok(())
    }

    /// The index of each particle's label in label order (labels are the particles' ids).
    fn by_label(&self) -> Vec<usize> {
        let id = &self.run.world.particles.id;
        let mut order: Vec<usize> = (0..id.len()).collect();
        if id.iter().all(|&l| (l as usize) < id.len()) {
            for (k, &l) in id.iter().enumerate() {
                order[l as usize] = k;
            }
        } else {
            order.sort_by_key(|&k| id[k]);
        }
        order
    }

    fn vectors<'py>(
        &self,
        py: Python<'py>,
        of: &[conbal_core::glam::DVec3],
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let order = self.by_label();
        let mut flat = Vec::with_capacity(3 * of.len());
        for &k in &order {
            flat.extend_from_slice(&v3(of[k]));
        }
        let n = of.len();
        flat.into_pyarray(py).reshape([n, 3])
    }
}

fn matrix<'py>(
    py: Python<'py>,
    m: &conbal_core::glam::DMat3,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let r = m3(m);
    r.concat().into_pyarray(py).reshape([3, 3])
}

#[pymethods]
impl Simulation {
    /// A simulation of `scenario` (a Scenario or a path), built as `conbal run` builds it.
    #[new]
    #[pyo3(signature = (scenario, threads = None))]
    fn new(py: Python<'_>, scenario: &Bound<'_, PyAny>, threads: Option<usize>) -> PyResult<Self> {
        let sc: Scenario = match scenario.extract::<Scenario>() {
            Ok(s) => s,
            Err(_) => Scenario::from_file(scenario.extract::<PathBuf>()?)?,
        };
        thread_count(threads).map_err(to_py)?;
        let parsed = sc.parsed()?;
        let run = py
            .allow_threads(|| parsed.build())
            .map_err(|e| ScenarioError::new_err(e.to_string()))?;
        Ok(Simulation {
            run,
            pipe: Pipeline::new(),
            threads,
            name: parsed.name.clone(),
            output: parsed.output.clone(),
            scenario: sc.doc.to_string(),
            experiments: Vec::new(),
        })
    }

    /// The simulation saved in a checkpoint (`conbal run`'s or `save_checkpoint`'s).
    #[staticmethod]
    #[pyo3(signature = (path, threads = None))]
    fn from_checkpoint(path: PathBuf, threads: Option<usize>) -> PyResult<Simulation> {
        thread_count(threads).map_err(to_py)?;
        let ck = checkpoint::read_checkpoint(&path)
            .map_err(|e| ScenarioError::new_err(format!("{e:#}")))?;
        Ok(Simulation {
            run: ck.run,
            pipe: Pipeline::new(),
            threads,
            name: ck.name,
            output: ck.output,
            scenario: ck.scenario,
            experiments: Vec::new(),
        })
    }

    /// Advances `n` steps (fewer if the programme ends). A yield-locus stage runs whole, as one
    /// step of the programme.
    #[pyo3(signature = (n = 1))]
    fn step(&mut self, py: Python<'_>, n: u64) -> PyResult<()> {
        if n == 0 {
            return Ok(());
        }
        self.advance(
            py,
            Until {
                left: n,
                stage: None,
                interrupted: false,
                experiments: Vec::new(),
            },
        )
    }

    /// Runs the current stage to its end.
    fn run_stage(&mut self, py: Python<'_>) -> PyResult<()> {
        let stage = Some(self.run.progress.stage);
        self.advance(
            py,
            Until {
                left: u64::MAX,
                stage,
                interrupted: false,
                experiments: Vec::new(),
            },
        )
    }

    /// Runs the programme to its end.
    fn run(&mut self, py: Python<'_>) -> PyResult<()> {
        self.advance(
            py,
            Until {
                left: u64::MAX,
                stage: None,
                interrupted: false,
                experiments: Vec::new(),
            },
        )
    }

    /// The results of the experiment stages (dynamic-properties, stiffness) run so far in this
    /// object, as (stage number, as in the file, dict) pairs: {"Dynamic": {...}} with the points of every
    /// amplitude, or {"Stiffness": {...}} with the matrix and the isotropic moduli (SI units).
    fn experiments(&self, py: Python<'_>) -> PyResult<Vec<(usize, PyObject)>> {
        let json = PyModule::import(py, "json")?;
        self.experiments
            .iter()
            .map(|(k, text)| {
                Ok((
                    self.run.number(*k),
                    json.call_method1("loads", (text,))?.unbind(),
                ))
            })
            .collect()
    }

    /// Ends the current stage now, as if its end rule had been met (ended by "Requested"), and
    /// begins the next: a loading programme decided from the response. False when all ended.
    fn end_stage(&mut self) -> bool {
        self.run.end_stage()
    }

    /// The current stage's number as in the scenario file and every output (from 1; the
    /// preparation of a generated packing is stage 0); past the last stage when the programme
    /// has ended.
    #[getter]
    fn stage(&self) -> usize {
        self.run.number(self.run.progress.stage)
    }

    /// The current stage's name (None when the programme has ended).
    #[getter]
    fn stage_name(&self) -> Option<String> {
        self.run
            .stages
            .get(self.run.progress.stage)
            .map(|s| s.name.clone())
    }

    /// The names of every stage, in order.
    #[getter]
    fn stage_names(&self) -> Vec<String> {
        self.run.stages.iter().map(|s| s.name.clone()).collect()
    }

    /// Whether every stage has ended.
    #[getter]
    fn finished(&self) -> bool {
        self.run.finished()
    }

    /// Steps done.
    #[getter]
    fn steps(&self) -> u64 {
        self.run.world.step
    }

    /// Simulated time (s).
    #[getter]
    fn time(&self) -> f64 {
        self.run.world.time
    }

    /// Current time step (s).
    #[getter]
    fn dt(&self) -> f64 {
        self.run.world.dt
    }

    /// Dimension, 2 or 3.
    #[getter]
    fn dimension(&self) -> usize {
        self.run.world.dim().n()
    }

    /// Centres (m), (N, 3), in label order.
    #[getter]
    fn positions<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.vectors(py, &self.run.world.particles.pos)
    }

    /// Velocities (m/s), (N, 3), in label order: the fluctuations about the cell's affine field.
    #[getter]
    fn velocities<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.vectors(py, &self.run.world.particles.vel)
    }

    /// Angular velocities (rad/s), (N, 3), in label order.
    #[getter]
    fn spins<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.vectors(py, &self.run.world.particles.spin)
    }

    /// Radii (m), (N,), in label order.
    #[getter]
    fn radii<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let r = &self.run.world.particles.radius;
        let v: Vec<f64> = self.by_label().iter().map(|&k| r[k]).collect();
        v.into_pyarray(py)
    }

    /// Labels, (N,), sorted: row k of every particle array is the particle labelled labels[k].
    #[getter]
    fn labels<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u32>> {
        let id = &self.run.world.particles.id;
        let v: Vec<u32> = self.by_label().iter().map(|&k| id[k]).collect();
        v.into_pyarray(py)
    }

    /// The contacts: a dict of arrays `i`, `j` (labels), `normal` (M, 3, from i to j), `fn` (N,
    /// elastic normal force), `ft` (M, 3, tangential force on j, N), `branch` (M, 3, m), `sliding`.
    fn contacts<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let id = &self.run.world.particles.id;
        let (mut i, mut j, mut n, mut f, mut t, mut b, mut s) =
            (vec![], vec![], vec![], vec![], vec![], vec![], vec![]);
        self.run.world.for_each_contact(|c| {
            i.push(id[c.pair.i as usize]);
            j.push(id[c.pair.j as usize]);
            n.extend_from_slice(&v3(c.normal));
            f.push(c.fn_el);
            t.extend_from_slice(&v3(c.ft));
            b.extend_from_slice(&v3(c.branch));
            s.push(c.sliding);
        });
        let m = f.len();
        let d = PyDict::new(py);
        d.set_item("i", i.into_pyarray(py))?;
        d.set_item("j", j.into_pyarray(py))?;
        d.set_item("normal", n.into_pyarray(py).reshape([m, 3])?)?;
        d.set_item("fn", f.into_pyarray(py))?;
        d.set_item("ft", t.into_pyarray(py).reshape([m, 3])?)?;
        d.set_item("branch", b.into_pyarray(py).reshape([m, 3])?)?;
        d.set_item("sliding", s.into_pyarray(py))?;
        Ok(d)
    }

    /// Love–Weber stress (Pa), (3, 3), compression positive, at the last step.
    #[getter]
    fn stress<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        matrix(py, &self.run.world.measures.stress)
    }

    /// Accumulated strain, (3, 3), compression positive.
    #[getter]
    fn strain<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        matrix(py, &self.run.world.strain)
    }

    /// Cell matrix H (m), (3, 3): its columns are the cell vectors.
    #[getter]
    fn cell<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        matrix(py, &self.run.world.cell.h)
    }

    /// Writes the state as a checkpoint (readable by `conbal resume` and `from_checkpoint`).
    fn save_checkpoint(&self, path: PathBuf) -> PyResult<()> {
        let ck = checkpoint::CheckpointRef {
            name: &self.name,
            output: &self.output,
            scenario: &self.scenario,
            run: &self.run,
        };
        checkpoint::write_ref(&path, &ck).map_err(|e| RunError::new_err(format!("{e:#}")))
    }

    /// The micromechanical statistics of the state: the dict of `stats.json`.
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let st = conbal_stats::stats(&self.run.world, &conbal_stats::Options::default());
        let text = serde_json::to_string(&st).map_err(|e| RunError::new_err(e.to_string()))?;
        py.import("json")?.call_method1("loads", (text,))
    }

    /// The scenario text the simulation came from.
    #[getter]
    fn scenario(&self) -> String {
        self.scenario.clone()
    }

    fn __repr__(&self) -> String {
        format!(
            "Simulation({:?}, stage {} of {}, {} steps)",
            self.name,
            self.stage().min(self.run.number(self.run.stages.len() - 1)),
            self.run.number(self.run.stages.len() - 1),
            self.run.world.step
        )
    }
}

/// A study or calibration document from a file's items given as a dict (`version = 1` added).
fn spec_document(spec: &Bound<'_, PyDict>) -> PyResult<toml_edit::DocumentMut> {
    let mut doc = toml_edit::DocumentMut::new();
    doc["version"] = toml_edit::value(1);
    for (k, v) in spec.iter() {
        let k: String = k.extract()?;
        doc[k.as_str()] = toml_edit::Item::Value(toml_value(&v)?);
    }
    Ok(doc)
}

/// The base of a study or calibration given in Python: the Scenario's text and folder.
fn base_of(scenario: &Scenario) -> PyResult<conbal::study::Base> {
    conbal::study::Base::with_dir(
        scenario.doc.to_string(),
        PathBuf::from(&scenario.file),
        scenario.base.clone(),
    )
    .map_err(to_py)
}

/// The batch options of `jobs` (default: every core, at most `widest`).
fn batch_options(
    jobs: Option<usize>,
    widest: usize,
    progress: bool,
) -> PyResult<conbal::study::batch::Options> {
    conbal::study::batch::Options::new(jobs, widest, !progress).map_err(to_py)
}

/// Runs a study (the file `path`, or `scenario` with the items of a study file in `spec`)
/// into `out`; returns the folder and whether an interrupt stopped it.
#[pyfunction]
#[pyo3(signature = (path = None, scenario = None, spec = None, out = None, jobs = None, progress = false))]
fn study_run(
    py: Python<'_>,
    path: Option<PathBuf>,
    scenario: Option<&Scenario>,
    spec: Option<&Bound<'_, PyDict>>,
    out: Option<PathBuf>,
    jobs: Option<usize>,
    progress: bool,
) -> PyResult<(PathBuf, bool)> {
    use conbal::study::Study;
    let study = match (path, scenario, spec) {
        (Some(p), None, None) => Study::read(&p).map_err(to_py)?,
        (None, Some(sc), Some(spec)) => {
            let doc = spec_document(spec)?;
            Study::from_document(&doc, Path::new("conbal.study()"), base_of(sc)?).map_err(to_py)?
        }
        _ => {
            return Err(PyTypeError::new_err(
                "conbal.study(path) or conbal.study(scenario=..., vary={...})",
            ))
        }
    };
    let out = out.unwrap_or_else(|| PathBuf::from(&study.name));
    let opt = batch_options(jobs, study.combinations().len(), progress)?;
    let done = engine(py, None, || study.run(&out, &opt))?.map_err(to_py)?;
    Ok((done.out, done.interrupted))
}

/// Runs a calibration (the file `path`, or `scenario` with the items of a calibration file in
/// `spec`) into `out`; returns the folder, whether an interrupt stopped it, and the best
/// evaluation's number (none when no run finished).
#[pyfunction]
#[pyo3(signature = (path = None, scenario = None, spec = None, out = None, jobs = None, progress = false))]
fn calibrate_run(
    py: Python<'_>,
    path: Option<PathBuf>,
    scenario: Option<&Scenario>,
    spec: Option<&Bound<'_, PyDict>>,
    out: Option<PathBuf>,
    jobs: Option<usize>,
    progress: bool,
) -> PyResult<(PathBuf, bool, Option<usize>)> {
    use conbal::calibrate::Calibration;
    let cal = match (path, scenario, spec) {
        (Some(p), None, None) => Calibration::read(&p).map_err(to_py)?,
        (None, Some(sc), Some(spec)) => {
            let doc = spec_document(spec)?;
            Calibration::from_document(&doc, Path::new("conbal.calibrate()"), base_of(sc)?)
                .map_err(to_py)?
        }
        _ => {
            return Err(PyTypeError::new_err(
                "conbal.calibrate(path) or conbal.calibrate(scenario=..., parameters={...}, target={...})",
            ))
        }
    };
    let out = out.unwrap_or_else(|| PathBuf::from(&cal.name));
    let opt = batch_options(jobs, cal.widest(), progress)?;
    let done = engine(py, None, || cal.run(&out, &opt))?.map_err(to_py)?;
    let stopped = done.records.iter().any(|r| {
        matches!(
            r.outcome.status,
            conbal::study::batch::Status::Interrupted | conbal::study::batch::Status::NotRun
        )
    });
    Ok((done.out, stopped, done.best.map(|b| done.records[b].number)))
}

#[pymodule]
fn _conbal(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("ScenarioError", m.py().get_type::<ScenarioError>())?;
    m.add("RunError", m.py().get_type::<RunError>())?;
    m.add_class::<Scenario>()?;
    m.add_class::<Simulation>()?;
    m.add_function(wrap_pyfunction!(run_folder, m)?)?;
    m.add_function(wrap_pyfunction!(resume_folder, m)?)?;
    m.add_function(wrap_pyfunction!(contact_lab_csv, m)?)?;
    m.add_function(wrap_pyfunction!(critical_state_figure, m)?)?;
    m.add_function(wrap_pyfunction!(study_run, m)?)?;
    m.add_function(wrap_pyfunction!(calibrate_run, m)?)?;
    Ok(())
}
