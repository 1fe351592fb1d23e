//! The `Solver` trait: one protocol for every planner of a decision variable `[E, horizon, dim]`.
//!
//! `configure` once per batch of episodes (shape and bounds), then `solve` per replan. Every
//! solver draws its candidates on the host from the caller's per-episode streams (one per env,
//! see [`super::rng`]), so a plan does not depend on its batch and every backend scores the same
//! candidates; costs come only through the cost function (in practice the `WorldModel` seam).
//! A solve starts cold unless the caller said, with `shift(executed)`, how many steps of the
//! last plan were executed: the next solve then warm-starts from that plan shifted by as many
//! steps (and, for iCEM, from its kept elites shifted the same way). `forget` drops it.
//! `select::build` makes the solver a config names.
use super::cem::{shift_plan, PlanShape, Solution};
use crate::backend::CandShape;
use crate::{Error, Result};
use rand_chacha::ChaCha8Rng;

/// Candidates `[E, N, horizon, dim]` to costs `[E, N]`.
pub type CostFn<'a> = dyn FnMut(&[f32], CandShape) -> Result<Vec<f32>> + 'a;

/// A box per coordinate of one step (`dim` values each), the same for every step.
#[derive(Clone, Debug, PartialEq)]
pub struct Bounds {
    pub lo: Vec<f32>,
    pub hi: Vec<f32>,
}

impl Bounds {
    pub fn new(lo: Vec<f32>, hi: Vec<f32>) -> Result<Self> {
        if lo.is_empty() || lo.len() != hi.len() {
            return Err(Error::input(format!("bounds have {} lower and {} upper values", lo.len(), hi.len())));
        }
        if let Some(j) = (0..lo.len()).find(|&j| !(lo[j].is_finite() && hi[j].is_finite() && lo[j] < hi[j])) {
            return Err(Error::input(format!("bound {j} is [{}, {}]: need finite lo < hi", lo[j], hi[j])));
        }
        Ok(Bounds { lo, hi })
    }

    /// Clips a plan-shaped row (`[horizon, dim]`) in place.
    pub fn clip(&self, row: &mut [f32]) {
        let d = self.lo.len();
        for (i, v) in row.iter_mut().enumerate() {
            *v = v.clamp(self.lo[i % d], self.hi[i % d]);
        }
    }
}

/// One batched optimiser of plans `[E, horizon, dim]`, E episodes at once.
///
/// Why this grain: a solve is what a world model's batch is built from. Every iteration of every
/// solver turns into one cost call over all envs' candidates `[E, N, horizon, dim]`, so the GPU
/// (or the CPU pool) sees one large rollout per iteration instead of E small ones, and the
/// solver itself never touches a backend: it sees costs `[E, N]` only (`CostFn`). The low level
/// plans action blocks (`dim` = action block x action dim, normalized units), the high level
/// macro latents (`dim` = d_l) or codebook rows (the discrete solver); the solver does not know
/// which. Randomness comes from the caller's streams, one per env, so a plan is the same in any
/// batch and on any backend. State kept between solves is the warm start only (`shift`,
/// `forget`); `configure` starts over. `Send`, so a policy holding solvers can run off its
/// caller's thread (the Python bindings release the GIL around it).
pub trait Solver: Send {
    /// "cem", "empirical", "icem", "mppi" or "discrete".
    fn name(&self) -> &'static str;
    /// Starts a new batch of episodes: the problem shape and, where the solver clips, the
    /// bounds of one step. Drops every warm start.
    fn configure(&mut self, shape: PlanShape, bounds: Option<Bounds>) -> Result<()>;
    /// One batched solve; `rngs` holds one stream per env.
    fn solve(&mut self, rngs: &mut [ChaCha8Rng], cost: &mut CostFn<'_>) -> Result<Solution>;
    /// The first `executed` steps of the last plan ran: the next solve warm-starts from the
    /// rest. Without this call the next solve starts cold.
    fn shift(&mut self, executed: usize);
    /// Drops the warm start (a stage change).
    fn forget(&mut self);
}

/// The bounds a clipping solver keeps: checked against the step width, dropped when `clip`
/// is off.
pub(crate) fn clip_bounds(shape: PlanShape, bounds: Option<Bounds>, clip: bool, what: &str) -> Result<Option<Bounds>> {
    if let Some(b) = &bounds {
        if b.lo.len() != shape.dim {
            return Err(Error::input(format!("{what} bounds cover {} coordinates, the plan's steps have {}", b.lo.len(), shape.dim)));
        }
    }
    Ok(if clip { bounds } else { None })
}

pub(crate) fn configured(shape: Option<PlanShape>, what: &str) -> Result<PlanShape> {
    shape.ok_or_else(|| Error::input(format!("{what} solver used before configure")))
}

/// The plain warm start of the solvers that keep one mean plan (Gaussian CEM, MPPI): the last
/// plan, and after `shift` that plan shifted by the executed steps for the next solve.
#[derive(Clone, Debug, Default)]
pub struct WarmStart {
    last: Option<Vec<f32>>,
    warm: Option<Vec<f32>>,
}

impl WarmStart {
    /// The plan the next `shift` starts from.
    pub fn record(&mut self, plan: Vec<f32>) {
        self.last = Some(plan);
    }
    /// The shifted plan for this solve, if a shift came since the last solve.
    pub fn take(&mut self) -> Option<Vec<f32>> {
        self.warm.take()
    }
    pub fn shift(&mut self, shape: Option<PlanShape>, executed: usize) {
        if let (Some(last), Some(shape)) = (&self.last, shape) {
            self.warm = Some(shift_plan(last, shape, executed));
        }
    }
    pub fn forget(&mut self) {
        *self = Self::default();
    }
}
