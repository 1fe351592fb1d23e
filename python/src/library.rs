//! Item 4's wrappers: the PushT env, one evaluation cell, and the cell and data resolution
//! the `Planner` shares with it (the library's `CellSpec` and `DataSource`, as `eval` uses
//! them). Thin: argument conversion only.
use crate::arrays::{dims, out, slice};
use crate::errors::{compute, lib};
use crate::interrupt::Interruptible;
use crate::model::Model;
use hilewm::backend::Precision;
use hilewm::env::pusht::{is_success, step_many, PushT as Env, Renderer, State};
use hilewm::eval::jobs::evaluate::CellSpec;
use hilewm::eval::jobs::inputs::DataSource;
use hilewm::backend::WorldModel;
use hilewm::eval::run::{check_planner, run_cell, EvalData, Planner, RunSpec};
use hilewm::eval::{CellConfig, Variant};
use numpy::{PyArrayDyn, PyReadonlyArrayDyn};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use std::path::PathBuf;
use std::sync::Mutex;

/// The cell `hilewm eval --variant V --preset P --set ...` runs (the library's own
/// resolution), at the model's `precision`; `episodes` / `seed` when given.
pub fn cell(variant: &str, preset: &str, sets: Vec<String>, episodes: Option<usize>, seed: Option<u64>, precision: Precision) -> PyResult<CellConfig> {
    let variant = lib("variant", Variant::parse(variant))?;
    let spec = CellSpec { variant, preset: preset.into(), config_file: None, sets, episodes, staged: false, simulator: false, latent_cost: false, precision };
    let mut cfg = lib("cell", spec.resolve())?;
    if let Some(s) = seed {
        cfg.seed = s;
    }
    Ok(cfg)
}

/// The episodes' trajectories and (when another file) the macro bank's, read.
pub fn eval_data(dataset: PathBuf, bank: Option<PathBuf>) -> PyResult<EvalData> {
    lib("dataset", DataSource { dataset: Some(dataset), split: None, bank }.load())
}

/// `build(model, data)` for `cfg` without the GIL: its trajectories read (`dataset`, `bank`)
/// and checked with the model as `eval` checks a cell before its episodes; Ctrl-C stops it at
/// the next model call. `what` names the call in errors.
pub fn on_cell<T: Send>(
    py: Python<'_>,
    what: &str,
    model: &Model,
    cfg: &CellConfig,
    (dataset, bank): (PathBuf, Option<PathBuf>),
    build: impl FnOnce(&mut dyn WorldModel, &EvalData) -> hilewm::Result<T> + Send,
) -> PyResult<T> {
    compute(py, what, || {
        let data = eval_data(dataset, bank)?;
        let mut guard = model.lock();
        lib(what, check_planner(cfg, guard.as_ref(), &data))?;
        let mut wm = Interruptible::new(guard.as_mut());
        let r = lib(what, build(&mut wm, &data));
        wm.result(r)
    })
}

/// `hilewm.evaluate`'s native half: one cell (variant + preset + `--set`-style overrides) on
/// `model`, as `hilewm eval` runs it; returns the cell result as JSON (the results files'
/// record: config, per-episode records, summary). Ctrl-C stops it at the next model call.
#[pyfunction]
#[pyo3(signature = (model, variant, preset, sets, episodes, seed, dataset, bank=None))]
#[allow(clippy::too_many_arguments)]
pub fn evaluate(
    py: Python<'_>,
    model: PyRef<'_, Model>,
    variant: &str,
    preset: &str,
    sets: Vec<String>,
    episodes: Option<usize>,
    seed: Option<u64>,
    dataset: PathBuf,
    bank: Option<PathBuf>,
) -> PyResult<String> {
    let cfg = cell(variant, preset, sets, episodes, seed, model.lock().precision())?;
    let run = |wm: &mut dyn WorldModel, data: &EvalData| run_cell(&cfg, Planner::Model(wm), data, &RunSpec::default(), &mut |_, _, _| {});
    let (result, _) = on_cell(py, "evaluate", &model, &cfg, (dataset, bank), run)?;
    serde_json::to_string(&result).map_err(|e| PyValueError::new_err(format!("evaluate: result as JSON: {e}")))
}

/// `hilewm.PushT`: a batch of rapier2d PushT envs (states `[n, 7]` float64: agent x, y, block
/// x, y, angle, agent vx, vy), stepped in parallel, rendered at `image_size`.
#[pyclass(module = "hilewm._hilewm", name = "PushT")]
pub struct PushT {
    envs: Mutex<Vec<Env>>,
    renderer: Renderer,
}

fn states_out<'py>(py: Python<'py>, s: &[State]) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    out(py, vec![s.len(), 7], s.iter().flat_map(|s| s.0).collect())
}

impl PushT {
    fn envs(&self) -> std::sync::MutexGuard<'_, Vec<Env>> {
        self.envs.lock().unwrap_or_else(|p| p.into_inner())
    }
    fn check_rows(&self, name: &str, rows: usize) -> PyResult<()> {
        let n = self.envs().len();
        if rows != n {
            return Err(PyValueError::new_err(format!("{name}: expected {n} rows (one per env), got {rows}")));
        }
        Ok(())
    }
}

#[pymethods]
impl PushT {
    #[new]
    #[pyo3(signature = (n, image_size=224))]
    fn new(n: usize, image_size: usize) -> PyResult<Self> {
        if n == 0 {
            return Err(PyValueError::new_err("n: expected at least 1 env, got 0"));
        }
        let renderer = lib("image_size", Renderer::new(image_size))?;
        Ok(PushT { envs: Mutex::new((0..n).map(|_| Env::new()).collect()), renderer })
    }

    fn __len__(&self) -> usize {
        self.envs().len()
    }

    /// Random starts, one seed per env -> states [n, 7].
    fn reset<'py>(&self, py: Python<'py>, seeds: Vec<u64>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        self.check_rows("seeds", seeds.len())?;
        let s = compute(py, "reset", || Ok(self.envs().iter_mut().zip(&seeds).map(|(e, &s)| e.reset(s)).collect::<Vec<_>>()))?;
        states_out(py, &s)
    }

    /// Sets every env to a state [n, 7].
    fn set_state(&self, states: PyReadonlyArrayDyn<'_, f64>) -> PyResult<()> {
        let (v, shape) = slice("states", &states)?;
        dims("states", &shape, 2, "[n, 7]")?;
        self.check_rows("states", shape[0])?;
        for (e, row) in self.envs().iter_mut().zip(v.chunks(7)) {
            let s = State(row.try_into().map_err(|_| PyValueError::new_err(format!("states: expected shape [n, 7], got {shape:?}")))?);
            if !s.is_finite() {
                return Err(PyValueError::new_err(format!("states: expected finite values, got {:?}", s.0)));
            }
            e.set_state(&s);
        }
        Ok(())
    }

    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        states_out(py, &self.envs().iter().map(|e| e.state()).collect::<Vec<_>>())
    }

    /// One env step per env, actions [n, 2] float32 in env units (agent targets) -> states.
    fn step<'py>(&self, py: Python<'py>, actions: PyReadonlyArrayDyn<'py, f32>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let (a, shape) = slice("actions", &actions)?;
        dims("actions", &shape, 2, "[n, 2]")?;
        self.check_rows("actions", shape[0])?;
        if shape[1] != 2 {
            return Err(PyValueError::new_err(format!("actions: expected shape [n, 2], got {shape:?}")));
        }
        let a: Vec<[f32; 2]> = a.chunks(2).map(|c| [c[0], c[1]]).collect();
        let s = compute(py, "step", || lib("step", step_many(&mut self.envs(), &a)))?;
        states_out(py, &s)
    }

    /// Frames uint8 [n, image_size, image_size, 3] of the current states.
    fn render<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<u8>>> {
        let states: Vec<State> = self.envs().iter().map(|e| e.state()).collect();
        let size = self.renderer.size();
        let f = compute(py, "render", || Ok(self.renderer.render_batch(&states)))?;
        out(py, vec![states.len(), size, size, 3], f)
    }

    /// The success test of each env against goal states [n, 7] -> bools.
    fn is_success(&self, goals: PyReadonlyArrayDyn<'_, f64>) -> PyResult<Vec<bool>> {
        let (g, shape) = slice("goals", &goals)?;
        dims("goals", &shape, 2, "[n, 7]")?;
        self.check_rows("goals", shape[0])?;
        if shape[1] != 7 {
            return Err(PyValueError::new_err(format!("goals: expected shape [n, 7], got {shape:?}")));
        }
        Ok(self.envs().iter().zip(g.chunks(7)).map(|(e, g)| is_success(&State(g.try_into().expect("7 values")), &e.state())).collect())
    }
}
