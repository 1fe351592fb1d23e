//! `hilewm._hilewm.Solver`: one of the library's batched low-level solvers (Gaussian CEM, iCEM,
//! MPPI) over a `Model`'s `low_costs`, for the stable-worldmodel adapters of `hilewm.swm`.
//! The GIL is released for the whole solve and taken back once per iteration, between cost
//! calls, to check for Ctrl-C.
use crate::arrays::{dims, out, slice};
use crate::errors::{compute, lib};
use crate::interrupt::Interruptible;
use crate::model::{latents, Model};
use hilewm::plan::cem::{gaussian, PlanShape, Solution};
use hilewm::plan::icem::Icem;
use hilewm::plan::mppi::Mppi;
use hilewm::plan::rng::{streams, Purpose};
use hilewm::backend::WorldModel as _;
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

struct State {
    kind: Kind,
    shape: Option<PlanShape>,
    /// One stream per env, advancing over the solves of an episode batch.
    rngs: Vec<ChaCha8Rng>,
    seed: u64,
}

/// A solve's plan `[E, horizon, dim]` and lowest cost per env `[E]`.
type PlanAndCosts<'py> = (Bound<'py, PyArrayDyn<f32>>, Bound<'py, PyArrayDyn<f32>>);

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
        Ok(Solver { state: Mutex::new(State { kind, shape: None, rngs: vec![], seed }), name })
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
        st.rngs = streams(st.seed, Purpose::Low, &(0..envs as u64).collect::<Vec<_>>());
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
        let sol: PyResult<Solution> = compute(py, "solve", || {
            let mut guard = model.lock();
            let mut wm = Interruptible::new(guard.as_mut());
            let mut cost = |c: &[f32], s| wm.low_costs(&ctx, &goal, c, s);
            let rngs = &mut st.rngs[..envs];
            let r = match &mut st.kind {
                Kind::Cem(cfg) => gaussian(cfg, shape, init.map(|(i, _)| i), rngs, &mut cost),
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
            };
            wm.result(lib("solve", r))
        });
        let sol = sol?;
        let plan = out(py, vec![envs, shape.horizon, shape.dim], sol.plan)?;
        Ok((plan, out(py, vec![envs], sol.best_cost)?))
    }
}

