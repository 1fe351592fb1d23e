//! `hilewm._hilewm.Solver`: one of the library's batched low-level solvers (Gaussian CEM, iCEM,
//! MPPI) over a `Model`'s `low_costs`, for the stable-worldmodel adapters of `hilewm.swm`;
//! with `set_macro_high`, Hi-LeWM-C's empirical-macro high level in front of it (the low level
//! then plans toward the high level's first subgoal). The GIL is released for the whole solve
//! and taken back once per model call, to check for Ctrl-C.
use crate::arrays::{dims, out, slice};
use crate::errors::{compute, lib};
use crate::interrupt::Interruptible;
use crate::library::{cell, on_cell};
use crate::model::{latents, Model};
use hilewm::backend::{Latents, WorldModel};
use hilewm::eval::run::{action_stats, cell_bank};
use hilewm::plan::policy::HighLevel;
use std::path::PathBuf;
use hilewm::plan::cem::{gaussian, PlanShape, Solution};
use hilewm::plan::icem::Icem;
use hilewm::plan::mppi::Mppi;
use hilewm::plan::rng::{streams, Purpose};
use hilewm::plan::{Bounds, CemConfig, IcemConfig, MppiConfig};
use numpy::{PyArrayDyn, PyReadonlyArrayDyn};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use rand_chacha::ChaCha8Rng;
use std::sync::Mutex;

enum Kind {
    /// Gaussian CEM keeps its config: its warm start is the caller's `init` itself.
    Cem(CemConfig),
    /// iCEM and MPPI keep their own warm starts (and iCEM its elites), shifted on request.
    Other(Box<dyn hilewm::plan::Solver + Send>),
}

/// The empirical-macro high level and the envs its streams were started for.
struct High {
    level: HighLevel,
    envs: usize,
}

impl High {
    /// The p_hi rollout of the first macro of a plan from `ctx` toward `goal`: the subgoal.
    fn subgoal(&mut self, wm: &mut dyn WorldModel, ctx: &Latents, goal: &Latents) -> hilewm::Result<Latents> {
        if self.envs != ctx.rows {
            // Another batch size than the last solve: fresh streams for its envs.
            self.level.reset(&env_ids(ctx.rows))?;
            self.envs = ctx.rows;
        }
        let plan = self.level.plan(wm, ctx, goal)?;
        let mut w = self.level.waypoints(wm, ctx, &plan, 1)?;
        w.pop().ok_or_else(|| hilewm::Error::input("the high level rolled out no subgoal"))
    }
}

fn env_ids(envs: usize) -> Vec<u64> {
    (0..envs as u64).collect()
}

struct State {
    kind: Kind,
    high: Option<High>,
    shape: Option<PlanShape>,
    /// One stream per env, advancing over the solves of an episode batch.
    rngs: Vec<ChaCha8Rng>,
    seed: u64,
}

/// A solve's plan `[E, horizon, dim]`, lowest cost per env `[E]` and (with a high level) the
/// subgoal latents `[E, D]` the low level planned toward.
type PlanAndCosts<'py> = (Bound<'py, PyArrayDyn<f32>>, Bound<'py, PyArrayDyn<f32>>, Option<Bound<'py, PyArrayDyn<f32>>>);

#[pyclass(module = "hilewm._hilewm", name = "Solver")]
pub struct Solver {
    state: Mutex<State>,
    #[pyo3(get)]
    name: String,
}

fn parse<T: serde::de::DeserializeOwned>(what: &str, json: &str) -> PyResult<T> {
    serde_json::from_str(json).map_err(|e| PyValueError::new_err(format!("{what} config: {e}")))
}

#[pymethods]
impl Solver {
    /// `kind` "cem" | "icem" | "mppi"; `config` the JSON of its library config
    /// (`CemConfig`: samples, iterations, topk, var_scale, ...).
    #[new]
    #[pyo3(signature = (kind, config, seed=0))]
    fn new(kind: &str, config: &str, seed: u64) -> PyResult<Self> {
        let kind = match kind {
            "cem" => {
                let c: CemConfig = parse("CEM", config)?;
                lib("solver config", c.validate("CEM"))?;
                Kind::Cem(c)
            }
            "icem" => {
                let c: IcemConfig = parse("iCEM", config)?;
                lib("solver config", c.validate("iCEM"))?;
                Kind::Other(Box::new(Icem::new(c)))
            }
            "mppi" => {
                let c: MppiConfig = parse("MPPI", config)?;
                lib("solver config", c.validate("MPPI"))?;
                Kind::Other(Box::new(Mppi::new(c)))
            }
            other => return Err(PyValueError::new_err(format!("solver kind: expected 'cem', 'icem' or 'mppi', got {other:?}"))),
        };
        let name = match &kind {
            Kind::Cem(_) => "cem".to_string(),
            Kind::Other(s) => s.name().to_string(),
        };
        Ok(Solver { state: Mutex::new(State { kind, high: None, shape: None, rngs: vec![], seed }), name })
    }

    /// Puts Hi-LeWM-C's high level in front: the `[high]` config of `preset`'s hilewm-c cell
    /// with `sets`, its empirical macro bank built from `bank` (else `dataset`) as `eval`
    /// builds it, seeded by this solver's seed. Needs a Hi-LeWM `model`.
    #[pyo3(signature = (model, preset, sets, dataset, bank=None))]
    fn set_macro_high(&self, py: Python<'_>, model: PyRef<'_, Model>, preset: &str, sets: Vec<String>, dataset: PathBuf, bank: Option<PathBuf>) -> PyResult<()> {
        let seed = self.state.lock().unwrap_or_else(|p| p.into_inner()).seed;
        let cfg = cell("hilewm-c", preset, sets, None, Some(seed), model.lock().precision())?;
        let high_cfg = cfg.high.clone().ok_or_else(|| PyValueError::new_err("preset: the hilewm-c cell has no [high] config"))?;
        let level = on_cell(py, "set_macro_high", &model, &cfg, (dataset, bank), |wm, data| {
            let stats = action_stats(wm, &data.episodes)?;
            let bank = cell_bank(&cfg, wm, data, &stats)?;
            HighLevel::new(wm, high_cfg, bank, seed)
        })?;
        let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
        st.high = Some(High { level, envs: 0 });
        Ok(())
    }

    /// Starts a batch of `envs` episodes planning `horizon` steps of `dim` (normalized action
    /// blocks); `bounds` (lo, hi) per coordinate for the solvers that clip. Drops warm starts
    /// and restarts the random streams.
    #[pyo3(signature = (envs, horizon, dim, bounds=None))]
    fn configure(&self, envs: usize, horizon: usize, dim: usize, bounds: Option<(Vec<f32>, Vec<f32>)>) -> PyResult<()> {
        if envs == 0 || horizon == 0 || dim == 0 {
            return Err(PyValueError::new_err(format!("configure: envs, horizon and dim must be >= 1, got {envs}, {horizon}, {dim}")));
        }
        let shape = PlanShape { envs, horizon, dim };
        let bounds = bounds.map(|(lo, hi)| lib("bounds", Bounds::new(lo, hi))).transpose()?;
        let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
        if let Kind::Other(s) = &mut st.kind {
            lib("configure", s.configure(shape, bounds))?;
        }
        st.rngs = streams(st.seed, Purpose::Low, &env_ids(envs));
        if let Some(h) = &mut st.high {
            lib("configure", h.level.reset(&env_ids(envs)))?;
            h.envs = envs;
        }
        st.shape = Some(shape);
        Ok(())
    }

    /// One batched solve from `context` / `goal` latents [E,D] (E <= the configured envs: the
    /// first E streams). `init` [E,horizon,dim] is CEM's starting mean; `executed` tells iCEM /
    /// MPPI that many steps of their last plan ran (warm start), None starts them cold.
    /// Returns (plan [E,horizon,dim], best cost [E]).
    #[pyo3(signature = (model, context, goal, init=None, executed=None))]
    fn solve<'py>(
        &self,
        py: Python<'py>,
        model: PyRef<'py, Model>,
        context: PyReadonlyArrayDyn<'py, f32>,
        goal: PyReadonlyArrayDyn<'py, f32>,
        init: Option<PyReadonlyArrayDyn<'py, f32>>,
        executed: Option<usize>,
    ) -> PyResult<PlanAndCosts<'py>> {
        let (ctx, goal) = (latents("context", &context)?, latents("goal", &goal)?);
        let init = init.as_ref().map(|a| slice("init", a)).transpose()?;
        let model: &Model = &model;
        let mut guard = self.state.lock().unwrap_or_else(|p| p.into_inner());
        let st = &mut *guard;
        let full = st.shape.ok_or_else(|| PyValueError::new_err("solve: the solver is not configured (call configure first)"))?;
        let envs = ctx.rows;
        if envs == 0 || envs > full.envs {
            return Err(PyValueError::new_err(format!("context: expected 1 to {} rows (the configured envs), got {envs}", full.envs)));
        }
        let shape = PlanShape { envs, ..full };
        if let Some((_, s)) = &init {
            dims("init", s, 3, "[E, horizon, dim]")?;
            if s[..] != [envs, shape.horizon, shape.dim] {
                return Err(PyValueError::new_err(format!("init: expected shape {:?}, got {s:?}", [envs, shape.horizon, shape.dim])));
            }
        }
        let sol: PyResult<(Solution, Option<Latents>)> = compute(py, "solve", || {
            let mut guard = model.lock();
            let mut wm = Interruptible::new(guard.as_mut());
            let r = solve_toward(st, &mut wm, &ctx, &goal, shape, full, init.map(|(i, _)| i), executed);
            wm.result(lib("solve", r))
        });
        let (sol, subgoal) = sol?;
        let plan = out(py, vec![envs, shape.horizon, shape.dim], sol.plan)?;
        let subgoal = subgoal.map(|z| out(py, vec![z.rows, z.dim], z.data)).transpose()?;
        Ok((plan, out(py, vec![envs], sol.best_cost)?, subgoal))
    }
}

/// One solve of `st` on `wm`: the high level's subgoal first when there is one, then the low
/// level toward it (else toward `goal`).
#[allow(clippy::too_many_arguments)]
fn solve_toward(
    st: &mut State,
    wm: &mut dyn WorldModel,
    ctx: &Latents,
    goal: &Latents,
    shape: PlanShape,
    full: PlanShape,
    init: Option<&[f32]>,
    executed: Option<usize>,
) -> hilewm::Result<(Solution, Option<Latents>)> {
    let subgoal = st.high.as_mut().map(|h| h.subgoal(wm, ctx, goal)).transpose()?;
    let target = subgoal.as_ref().unwrap_or(goal);
    let mut cost = |c: &[f32], s| wm.low_costs(ctx, target, c, s);
    let rngs = &mut st.rngs[..shape.envs];
    let sol = match &mut st.kind {
        Kind::Cem(cfg) => gaussian(cfg, shape, init, rngs, &mut cost),
        Kind::Other(s) => {
            // A batch of another size than the last solve cannot reuse its warm start.
            if shape != full {
                s.configure(shape, None).and_then(|_| s.solve(rngs, &mut cost))
            } else {
                match executed {
                    Some(n) => s.shift(n),
                    None => s.forget(),
                }
                s.solve(rngs, &mut cost)
            }
        }
    }?;
    Ok((sol, subgoal))
}
