//! `hilewm._hilewm.Planner`: one evaluation cell's policy (flat, online hierarchical, staged or
//! oracle), built as `eval` builds it, stepped by the caller's own env loop. The policy keeps
//! each env's receding-horizon state (buffered actions, warm starts, current subgoal); the
//! caller hands it observation latents when it asks for them and steps its envs with what it
//! returns. Every call runs without the GIL and looks at Ctrl-C before each model call.
use crate::arrays::out;
use crate::errors::{compute, lib};
use crate::interrupt::Interruptible;
use crate::library::{cell, on_cell};
use crate::model::Model;
use hilewm::backend::Latents;
use hilewm::eval::run::cell_policy;
use hilewm::eval::{CellConfig, Variant};
use hilewm::plan::policy::{Episodes, Policy};
use numpy::{PyArrayDyn, PyReadonlyArrayDyn};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use std::path::PathBuf;
use std::sync::Mutex;

struct Run {
    policy: Box<dyn Policy>,
    /// Envs of the current batch and the step `act` plans next; None before the first reset.
    batch: Option<(usize, usize)>,
}

#[pyclass(module = "hilewm._hilewm", name = "Planner")]
pub struct Planner {
    model: Py<Model>,
    cfg: CellConfig,
    run: Mutex<Run>,
}

impl Planner {
    fn run(&self) -> std::sync::MutexGuard<'_, Run> {
        self.run.lock().unwrap_or_else(|p| p.into_inner())
    }
}

fn before_reset() -> PyErr {
    PyValueError::new_err("the planner has no episodes yet: call reset(goals) first")
}

fn latents(name: &str, a: &PyReadonlyArrayDyn<'_, f32>) -> PyResult<Latents> {
    crate::model::latents(name, a)
}

#[pymethods]
impl Planner {
    /// The cell of `hilewm eval --variant V --preset P --set ...` (`seed` its seed), its policy
    /// on `model`; `dataset` gives the action statistics when the model file has none, `bank`
    /// (else `dataset`) the hilewm-c macro bank, built here as `eval` builds it.
    #[new]
    #[pyo3(signature = (model, variant, preset, sets, seed, dataset, bank=None))]
    #[allow(clippy::too_many_arguments)] // the Python constructor's, as evaluate's
    fn new(py: Python<'_>, model: Bound<'_, Model>, variant: &str, preset: &str, sets: Vec<String>, seed: Option<u64>, dataset: PathBuf, bank: Option<PathBuf>) -> PyResult<Self> {
        let precision = model.borrow().lock().precision();
        let cfg = cell(variant, preset, sets, None, seed, precision)?;
        let policy = on_cell(py, "Planner", &model.borrow(), &cfg, (dataset, bank), |wm, data| cell_policy(&cfg, wm, data))?;
        Ok(Planner { model: model.unbind(), cfg, run: Mutex::new(Run { policy, batch: None }) })
    }

    /// The resolved cell config as JSON (the results files' `config`).
    #[getter]
    fn config(&self) -> PyResult<String> {
        serde_json::to_string(&self.cfg).map_err(|e| PyValueError::new_err(format!("config as JSON: {e}")))
    }

    /// Starts a batch of episodes toward `goals` latents [E, D]; `ids` key each env's random
    /// streams (`eval` uses the episode's position in the cell); `waypoints` the oracle's
    /// stage latents, one [E, D] per stage. Drops every buffer and warm start.
    #[pyo3(signature = (goals, ids, waypoints=None))]
    fn reset(&self, py: Python<'_>, goals: PyReadonlyArrayDyn<'_, f32>, ids: Vec<u64>, waypoints: Option<Vec<PyReadonlyArrayDyn<'_, f32>>>) -> PyResult<()> {
        let goals = latents("goals", &goals)?;
        let mut episodes = lib("reset", Episodes::new(goals, ids))?;
        let oracle = self.cfg.variant == Variant::Oracle;
        episodes.waypoints = match (waypoints, oracle) {
            (Some(w), true) => Some(w.iter().enumerate().map(|(k, a)| latents(&format!("waypoints[{k}]"), a)).collect::<PyResult<_>>()?),
            (None, true) => return Err(PyValueError::new_err("waypoints: the oracle variant needs its stage targets (one [E, D] latents per stage)")),
            (Some(_), false) => return Err(PyValueError::new_err(format!("waypoints: only the oracle variant takes stage targets, this planner runs {}", self.cfg.variant.name()))),
            (None, false) => None,
        };
        let envs = episodes.envs();
        let cfg = CellConfig { episodes: envs, ..self.cfg.clone() };
        let model = self.model.borrow(py);
        let m: &Model = &model;
        let mut run = self.run();
        let run = &mut *run;
        run.batch = None;
        compute(py, "reset", || {
            let mut guard = m.lock();
            lib("reset", hilewm::eval::memory::check_cell(&cfg, guard.as_ref()))?;
            let mut wm = Interruptible::new(guard.as_mut());
            let r = lib("reset", run.policy.reset(&mut wm, &episodes));
            wm.result(r)
        })?;
        run.batch = Some((envs, 0));
        Ok(())
    }

    /// Whether the next `act` plans and so needs the current observation's latents.
    fn needs_observation(&self) -> PyResult<bool> {
        let run = self.run();
        let (_, step) = run.batch.ok_or_else(before_reset)?;
        Ok(run.policy.needs_observation(step))
    }

    /// The env actions [E, 2] (env units, not clipped) of the next env step; `observation`
    /// latents [E, D] of the envs' current frames when `needs_observation()`, else ignored.
    #[pyo3(signature = (observation=None))]
    fn act<'py>(&self, py: Python<'py>, observation: Option<PyReadonlyArrayDyn<'py, f32>>) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let obs = observation.as_ref().map(|a| latents("observation", a)).transpose()?;
        let model = self.model.borrow(py);
        let m: &Model = &model;
        let mut run = self.run();
        let run = &mut *run;
        let (envs, step) = run.batch.ok_or_else(before_reset)?;
        let obs = match (obs, run.policy.needs_observation(step)) {
            (None, true) => return Err(PyValueError::new_err(format!("observation: step {step} plans and needs the envs' current frames (or their latents [E, D])"))),
            (obs, true) => obs,
            (_, false) => None,
        };
        // A failed step leaves the policy part-way through it: the batch must start again.
        run.batch = None;
        let actions = compute(py, "act", || {
            let mut guard = m.lock();
            let mut wm = Interruptible::new(guard.as_mut());
            let r = lib("act", run.policy.act(&mut wm, step, obs.as_ref()));
            wm.result(r)
        })?;
        run.batch = Some((envs, step + 1));
        let width = actions.len() / envs;
        out(py, vec![envs, width], actions)
    }

    /// (envs, next step) of the current batch; None before the first reset.
    fn batch(&self) -> Option<(usize, usize)> {
        self.run().batch
    }

    /// (low solves, high solves, low rollout steps, high rollout steps) since the reset.
    fn counts(&self) -> (usize, usize, u64, u64) {
        let c = self.run().policy.counts();
        (c.low_solves, c.high_solves, c.low_rollout_steps, c.high_rollout_steps)
    }
}
