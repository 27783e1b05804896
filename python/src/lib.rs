//! The Python binding of s2sim (`import s2sim`): scenes loaded once, scored many times, from a training loop.
//!
//! The Rust side reads proposal arrays in place from numpy's buffer (no copy; see `proposal_values`) and returns
//! plain values (bytes of little-endian float64 for arrays); `s2sim/__init__.py` turns them into numpy arrays. Every call that scores releases the GIL and runs on rayon threads; errors are
//! `ValueError`s carrying the same messages as the CLI's invalid rows.

use std::path::PathBuf;
use std::sync::Arc;

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use sim::scenario::{Scenario, Trajectory};
use sim::Pose2;

/// The `ValueError` of a library error: the message of the CLI's invalid row.
fn value_error(e: s2sim::EvalError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// One scene, parsed and validated (the file's first scene; `load_scenes` returns every scene of MCAP logs).
#[pyclass(frozen, module = "s2sim")]
struct Scene {
    scenario: Arc<Scenario>,
    path: String,
    /// Prepared and its EP reference computed on the first `score_proposals`, reused by later calls.
    plan: std::sync::OnceLock<Result<Arc<s2sim::vocabulary::ScenePlan>, s2sim::EvalError>>,
}

impl Scene {
    fn new(scenario: Scenario, path: String) -> Scene {
        Scene { scenario: Arc::new(scenario), path, plan: std::sync::OnceLock::new() }
    }
}

#[pymethods]
impl Scene {
    /// The scene token (rows are keyed by it).
    #[getter]
    fn token(&self) -> String {
        self.scenario.token.clone()
    }

    /// The recording it comes from, if known.
    #[getter]
    fn log_id(&self) -> Option<String> {
        self.scenario.log_id.clone()
    }

    /// The file it was read from.
    #[getter]
    fn path(&self) -> String {
        self.path.clone()
    }

    /// The ego state: rear-axle pose (world) and body-frame velocity and acceleration.
    #[getter]
    fn ego<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let e = &self.scenario.ego;
        let d = PyDict::new(py);
        d.set_item("x", e.rear_axle.x)?;
        d.set_item("y", e.rear_axle.y)?;
        d.set_item("heading", e.rear_axle.heading)?;
        d.set_item("vx", e.vx_mps)?;
        d.set_item("vy", e.vy_mps)?;
        d.set_item("ax", e.ax_mps2)?;
        d.set_item("ay", e.ay_mps2)?;
        d.set_item("time_us", e.time_us)?;
        Ok(d)
    }

    /// The 2 Hz ego history `[x, y, heading]` (world frame), oldest first; empty when the scene has none.
    #[getter]
    fn ego_history(&self) -> Vec<[f64; 3]> {
        self.scenario.ego_history.iter().map(|p| [p.x, p.y, p.heading]).collect()
    }

    /// The driving command (`left`, `straight`, `right`, `unknown`) or None.
    #[getter]
    fn driving_command(&self) -> Option<String> {
        self.scenario.driving_command.map(|c| format!("{c:?}").to_lowercase())
    }

    /// The agents at the current frame: `(id, type, x, y, heading, length, width, vx, vy)`, world frame.
    #[getter]
    fn agents_now(&self) -> Vec<(String, String, f64, f64, f64, f64, f64, f64, f64)> {
        self.scenario
            .agents
            .frames
            .first()
            .map(|f| {
                f.iter()
                    .map(|b| {
                        (
                            b.id.to_string(),
                            b.kind.as_str().to_string(),
                            b.x,
                            b.y,
                            b.heading,
                            b.length,
                            b.width,
                            b.vx,
                            b.vy,
                        )
                    })
                    .collect()
            })
            .unwrap_or_default()
    }

    /// The names of the scene's candidate trajectories.
    #[getter]
    fn candidates(&self) -> Vec<String> {
        self.scenario.candidates.iter().map(|c| c.name.clone()).collect()
    }

    fn __repr__(&self) -> String {
        format!("Scene(token={:?}, path={:?})", self.scenario.token, self.path)
    }
}

fn load(path: &str) -> PyResult<Vec<Scenario>> {
    s2sim::inputs::load_all(&PathBuf::from(path)).map_err(value_error)
}

/// Reads one scene file (`.json` or a one-scene `.mcap`).
#[pyfunction]
fn load_scene(path: &str) -> PyResult<Scene> {
    let mut scenes = load(path)?;
    if scenes.len() != 1 {
        return Err(PyValueError::new_err(format!("{path}: holds {} scenes; use load_scenes", scenes.len())));
    }
    Ok(Scene::new(scenes.remove(0), path.to_string()))
}

/// Reads scene files and folders (recursively, sorted), every scene of each; the first bad file raises.
#[pyfunction]
fn load_scenes(paths: Vec<String>) -> PyResult<Vec<Scene>> {
    let inputs = s2sim::inputs::collect(&paths.iter().map(PathBuf::from).collect::<Vec<_>>());
    let mut out = Vec::new();
    for input in inputs {
        match input {
            s2sim::inputs::Input::File(p) => {
                let shown = p.display().to_string();
                for s in s2sim::inputs::load_all(&p).map_err(value_error)? {
                    out.push(Scene::new(s, shown.clone()));
                }
            }
            s2sim::inputs::Input::Problem { path, error } => {
                return Err(PyValueError::new_err(format!("{}: {error}", path.display())));
            }
        }
    }
    Ok(out)
}

/// The thread pool for `threads` (0 = one per core), built once per size and kept: building and joining a pool
/// per call would cost more than scoring a few proposals.
fn pool(threads: usize) -> PyResult<Arc<rayon::ThreadPool>> {
    use std::collections::HashMap;
    use std::sync::Mutex;
    static POOLS: std::sync::OnceLock<Mutex<HashMap<usize, Arc<rayon::ThreadPool>>>> = std::sync::OnceLock::new();
    if threads > 1024 {
        return Err(PyValueError::new_err(format!("threads = {threads}: at most 1024")));
    }
    let mut pools = POOLS
        .get_or_init(|| Mutex::new(HashMap::new()))
        .lock()
        .map_err(|_| PyValueError::new_err("thread pools poisoned"))?;
    if let Some(p) = pools.get(&threads) {
        return Ok(p.clone());
    }
    let p = Arc::new(
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| PyValueError::new_err(e.to_string()))?,
    );
    pools.insert(threads, p.clone());
    Ok(p)
}

type RowTuple = (String, String, bool, Vec<f64>, String);

fn rows_out(rows: Vec<s2sim::evaluate::Row>) -> Vec<RowTuple> {
    rows.into_iter()
        .map(|r| match r.result {
            Ok(s) => {
                (r.token, r.candidate, true, vec![s.nc, s.dac, s.ddc, s.ep, s.ttc, s.comfort, s.pdms], String::new())
            }
            Err(e) => (r.token, r.candidate, false, vec![f64::NAN; 7], e.to_string()),
        })
        .collect()
}

/// Scores files and folders as `s2sim score` does (same rows, same numbers): `(token, candidate, valid, metrics,
/// error)` per row, metrics NC, DAC, DDC, EP, TTC, C, PDMS.
#[pyfunction]
#[pyo3(signature = (paths, threads=0, submission=None, planner=None))]
fn _score_paths(
    py: Python<'_>,
    paths: Vec<String>,
    threads: usize,
    submission: Option<String>,
    planner: Option<String>,
) -> PyResult<Vec<RowTuple>> {
    let paths: Vec<PathBuf> = paths.iter().map(PathBuf::from).collect();
    if let Some(p) = paths.iter().find(|p| !p.exists()) {
        return Err(PyValueError::new_err(format!("{}: no such file or folder", p.display())));
    }
    let args =
        s2sim::plan::SourceArgs { planner, checkpoint: None, device: None, submission: submission.map(PathBuf::from) };
    let source = args.open().map_err(|e| PyValueError::new_err(format!("{e:#}")))?;
    let pool = pool(threads)?;
    let rows = py.detach(|| {
        let inputs = s2sim::inputs::collect(&paths);
        pool.install(|| match source.is_files() {
            true => s2sim::run::score_inputs(&inputs, None, &|| {}),
            false => s2sim::plan::score_inputs_from(&inputs, source.as_source(), None, &|| {}, None),
        })
    });
    Ok(rows_out(rows))
}

/// The inputs `s2sim score PATHS` reads, in its order (`s2sim::inputs::collect`): `(path, None)` per scene file,
/// `(path, reason)` per path that yields an invalid row (a folder without scenario files, a link not followed, ...).
/// `follow_symlinks` is the CLI's `--follow-symlinks`.
#[pyfunction]
#[pyo3(signature = (paths, follow_symlinks=false))]
fn _list_inputs(paths: Vec<PathBuf>, follow_symlinks: bool) -> Vec<(PathBuf, Option<String>)> {
    s2sim::inputs::collect_with(&paths, s2sim::inputs::WalkOptions { follow_symlinks })
        .into_iter()
        .map(|i| match i {
            s2sim::inputs::Input::File(p) => (p, None),
            s2sim::inputs::Input::Problem { path, error } => (path, Some(error)),
        })
        .collect()
}

/// Scores inputs as listed by `_list_inputs` (a slice of them: one shard), exactly as `s2sim score` scores them
/// (rows as `_score_paths`, in input order).
#[pyfunction]
#[pyo3(signature = (inputs, threads=0, submission=None, planner=None))]
fn _score_inputs(
    py: Python<'_>,
    inputs: Vec<(PathBuf, Option<String>)>,
    threads: usize,
    submission: Option<String>,
    planner: Option<String>,
) -> PyResult<Vec<RowTuple>> {
    let inputs: Vec<s2sim::inputs::Input> = inputs
        .into_iter()
        .map(|(path, problem)| match problem {
            None => s2sim::inputs::Input::File(path),
            Some(error) => s2sim::inputs::Input::Problem { path, error },
        })
        .collect();
    let args =
        s2sim::plan::SourceArgs { planner, checkpoint: None, device: None, submission: submission.map(PathBuf::from) };
    let source = args.open().map_err(|e| PyValueError::new_err(format!("{e:#}")))?;
    let pool = pool(threads)?;
    let rows = py.detach(|| {
        pool.install(|| match source.is_files() {
            true => s2sim::run::score_inputs(&inputs, None, &|| {}),
            false => s2sim::plan::score_inputs_from(&inputs, source.as_source(), None, &|| {}, None),
        })
    });
    Ok(rows_out(rows))
}

/// Renders rows (as `_score_paths` returns them) the way `s2sim score --format FORMAT` writes them
/// (`s2sim::report::render`): `csv` (with the `average` row), `json` (with the summary) or `navsim-csv`.
#[pyfunction]
#[pyo3(signature = (rows, format="csv"))]
fn _render(rows: Vec<RowTuple>, format: &str) -> PyResult<String> {
    use s2sim::report::Format;
    let format = match format {
        "csv" => Format::Csv,
        "json" => Format::Json,
        "navsim-csv" => Format::NavsimCsv,
        other => return Err(PyValueError::new_err(format!("format {other:?}: expected csv, json or navsim-csv"))),
    };
    let rows: Vec<s2sim::evaluate::Row> = rows
        .into_iter()
        .enumerate()
        .map(|(i, (token, candidate, valid, m, error))| {
            let result = match valid {
                true if m.len() == 7 => Ok(scorer::PdmScore {
                    nc: m[0],
                    dac: m[1],
                    ddc: m[2],
                    ep: m[3],
                    ttc: m[4],
                    comfort: m[5],
                    pdms: m[6],
                }),
                true => return Err(PyValueError::new_err(format!("rows[{i}]: {} metrics, expected 7", m.len()))),
                false => Err(s2sim::EvalError::Reported(error)),
            };
            Ok(s2sim::evaluate::Row { token, candidate, result })
        })
        .collect::<PyResult<_>>()?;
    Ok(s2sim::report::render(&rows, format))
}

/// Scores loaded scenes' own candidates (rows as `_score_paths`).
#[pyfunction]
#[pyo3(signature = (scenes, threads=0))]
fn _score_scenes(py: Python<'_>, scenes: Vec<Py<Scene>>, threads: usize) -> PyResult<Vec<RowTuple>> {
    let scenarios: Vec<Arc<Scenario>> = scenes.iter().map(|s| s.get().scenario.clone()).collect();
    let pool = pool(threads)?;
    let rows = py.detach(|| {
        use rayon::prelude::*;
        pool.install(|| {
            scenarios.par_iter().flat_map_iter(|s| s2sim::evaluate::scene_rows(s, None)).collect::<Vec<_>>()
        })
    });
    Ok(rows_out(rows))
}

/// The (N, 8, 3) values of a C-contiguous numpy array of little-endian float64 (`float32` false) or float32,
/// read in place (no copy of the buffer) while the GIL is held, widened to f64.
///
/// The buffer is found through `__array_interface__` of an object whose type is exactly `numpy.ndarray`, so its
/// data pointer, shape, strides and type string are numpy's own: C-contiguous (`strides` None), `typestr` `<f8` or
/// `<f4`, shape (N, 8, 3). Reads are unaligned, so a misaligned view is read correctly.
fn proposal_values(py: Python<'_>, array: &Bound<'_, PyAny>, float32: bool) -> PyResult<(usize, Vec<f64>)> {
    let ndarray = py.import("numpy")?.getattr("ndarray")?;
    if !array.get_type().is(&ndarray) {
        return Err(PyValueError::new_err("proposals: expected a numpy.ndarray"));
    }
    let interface = array.getattr("__array_interface__")?;
    let typestr: String = interface.get_item("typestr")?.extract()?;
    let want = if float32 { "<f4" } else { "<f8" };
    if typestr != want {
        return Err(PyValueError::new_err(format!("proposals: dtype {typestr}, expected {want}")));
    }
    let shape: Vec<usize> = interface.get_item("shape")?.extract()?;
    if shape.len() != 3 || shape[1] != 8 || shape[2] != 3 {
        return Err(PyValueError::new_err(format!("proposals: shape {shape:?}, expected (N, 8, 3)")));
    }
    if !interface.get_item("strides")?.is_none() {
        return Err(PyValueError::new_err("proposals: not C-contiguous"));
    }
    let (ptr, _read_only): (usize, bool) = interface.get_item("data")?.extract()?;
    let n = shape[0];
    let count = n * 24;
    let mut values = Vec::with_capacity(count);
    if count > 0 {
        // SAFETY: `array` is a numpy.ndarray (exact type checked above), alive for this call, and the GIL is held
        // throughout, so no Python code can resize or free it. numpy's `__array_interface__` of a C-contiguous
        // array (strides None) of shape (n, 8, 3) and item type `want` describes `count` consecutive items of
        // `size` bytes starting at `ptr`; every read below stays inside them and tolerates misalignment.
        unsafe {
            if float32 {
                let base = ptr as *const f32;
                values.extend(
                    (0..count).map(|k| f32::from_bits(u32::from_le(base.add(k).read_unaligned().to_bits())) as f64),
                );
            } else {
                let base = ptr as *const f64;
                values.extend((0..count).map(|k| f64::from_bits(u64::from_le(base.add(k).read_unaligned().to_bits()))));
            }
        }
    }
    Ok((n, values))
}

/// Scores N proposals against one scene. `proposals` is a C-contiguous numpy array of shape (N, 8, 3),
/// little-endian float64 or float32 (`float32`), read in place (x, y, heading in the ego rear-axle frame at
/// 0.5 … 4.0 s). The scene is prepared and its EP reference computed on the first call and kept with the `Scene`;
/// returns per metric (nc, dac, ddc, ep, ttc, comfort, pdms, raw_progress_m) the N values as little-endian float64
/// bytes, and the nanoseconds the Rust scoring took.
#[pyfunction]
#[pyo3(signature = (scene, proposals, float32, interval_length=0.5, threads=0))]
fn _score_proposals(
    py: Python<'_>,
    scene: &Scene,
    proposals: &Bound<'_, PyAny>,
    float32: bool,
    interval_length: f64,
    threads: usize,
) -> PyResult<(Vec<Vec<u8>>, u64)> {
    let (n, values) = proposal_values(py, proposals, float32)?;
    let value = |k: usize| values[k];
    let proposals: Vec<Trajectory> = (0..n)
        .map(|i| Trajectory {
            interval_length_s: interval_length,
            poses: (0..8)
                .map(|p| Pose2::new(value((i * 8 + p) * 3), value((i * 8 + p) * 3 + 1), value((i * 8 + p) * 3 + 2)))
                .collect(),
        })
        .collect();
    for (i, t) in proposals.iter().enumerate() {
        s2sim::submission::SubmittedTrajectory::from_trajectory(t)
            .to_trajectory()
            .map_err(|e| PyValueError::new_err(format!("proposals[{i}]: {e}")))?;
    }
    let scenario = scene.scenario.clone();
    let path = scene.path.clone();
    let pool = pool(threads)?;
    let (scores, rust_ns) = py.detach(|| {
        let t = std::time::Instant::now();
        let plan = scene.plan.get_or_init(|| s2sim::vocabulary::plan_scene(&scenario, None).map(Arc::new)).clone();
        let r = plan.and_then(|plan| pool.install(|| s2sim::vocabulary::score_planned(&scenario, &plan, &proposals)));
        (r, t.elapsed().as_nanos() as u64)
    });
    let scores = scores.map_err(|e| PyValueError::new_err(format!("{path}: {e}")))?;
    // The arrays, and the nanoseconds spent scoring in Rust (for the overhead benchmark, BENCHMARKS.md).
    Ok(((0..8).map(|k| scores.iter().flat_map(|s| s.values()[k].to_le_bytes()).collect()).collect(), rust_ns))
}

#[pymodule]
fn _s2sim(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Scene>()?;
    m.add_function(wrap_pyfunction!(load_scene, m)?)?;
    m.add_function(wrap_pyfunction!(load_scenes, m)?)?;
    m.add_function(wrap_pyfunction!(_score_paths, m)?)?;
    m.add_function(wrap_pyfunction!(_score_scenes, m)?)?;
    m.add_function(wrap_pyfunction!(_list_inputs, m)?)?;
    m.add_function(wrap_pyfunction!(_score_inputs, m)?)?;
    m.add_function(wrap_pyfunction!(_render, m)?)?;
    m.add_function(wrap_pyfunction!(_score_proposals, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    // The metric columns of `score` (the CLI's CSV columns between `valid` and `error`) and of `score_proposals`.
    let columns = &s2sim::report::CSV_COLUMNS;
    m.add("METRICS", pyo3::types::PyTuple::new(m.py(), &columns[3..columns.len() - 1])?)?;
    m.add("PROPOSAL_METRICS", pyo3::types::PyTuple::new(m.py(), s2sim::vocabulary::ProposalScore::NAMES)?)?;
    Ok(())
}
