//! Retiring solved episodes: once an episode has passed the success test its outcome is
//! decided (success counts at any step), so the rest of the batch need not pay for planning
//! it. `Retiring` wraps the batch's world model and scores only the candidates of the envs
//! still running; a retired env's candidates get cost 0 without reaching the model. The
//! solvers still draw and refit every env's candidates from its own random stream, so an
//! active env sees exactly the candidates and costs it would see with no env retired: the
//! successes and first-success steps do not change (tests check it).
use crate::backend::{BackendInfo, CallBytes, CandShape, Candidates, ChunkShape, Frames, Latents, Level, WorldModel};
use crate::model::config::ModelConfig;
use crate::Result;

pub struct Retiring<'a> {
    inner: &'a mut dyn WorldModel,
    active: Vec<bool>,
    /// Candidate steps (candidates x horizon) scored for the active envs, summed over envs:
    /// the work actually done, per level.
    pub low_scored: u64,
    pub high_scored: u64,
}

impl<'a> Retiring<'a> {
    pub fn new(inner: &'a mut dyn WorldModel, envs: usize) -> Self {
        Retiring { inner, active: vec![true; envs], low_scored: 0, high_scored: 0 }
    }

    /// No more model calls for env `e`'s candidates.
    pub fn retire(&mut self, e: usize) {
        self.active[e] = false;
    }

    /// Scores the active envs' rows of `cands` `[E, N, h, dim]` on the gathered sub-batch;
    /// retired envs' costs are 0.
    fn active_costs(&mut self, level: Level, ctx: &Latents, goal: &Latents, cands: Candidates) -> Result<Vec<f32>> {
        let Candidates { data, shape } = cands;
        let keep: Vec<usize> = (0..shape.envs).filter(|&e| self.active.get(e).copied().unwrap_or(true)).collect();
        let work = (keep.len() * shape.cands * shape.horizon) as u64;
        match level {
            Level::High => self.high_scored += work,
            Level::Low => self.low_scored += work,
        }
        if keep.len() == shape.envs || ctx.rows != shape.envs || goal.rows != shape.envs {
            // Nothing retired, or a malformed call the model itself should reject.
            return self.inner.costs(level, ctx, goal, cands);
        }
        let mut out = vec![0.0f32; shape.envs * shape.cands];
        if keep.is_empty() {
            return Ok(out);
        }
        let per = shape.cands * shape.horizon * shape.dim;
        let rows = |l: &Latents| Latents { rows: keep.len(), dim: l.dim, data: keep.iter().flat_map(|&e| l.data[e * l.dim..(e + 1) * l.dim].iter().copied()).collect() };
        let sub_cands: Vec<f32> = keep.iter().flat_map(|&e| data[e * per..(e + 1) * per].iter().copied()).collect();
        let sub = Candidates { data: &sub_cands, shape: CandShape { envs: keep.len(), ..shape } };
        let costs = self.inner.costs(level, &rows(ctx), &rows(goal), sub)?;
        for (k, &e) in keep.iter().enumerate() {
            out[e * shape.cands..(e + 1) * shape.cands].copy_from_slice(&costs[k * shape.cands..(k + 1) * shape.cands]);
        }
        Ok(out)
    }
}

impl WorldModel for Retiring<'_> {
    fn describe(&self) -> BackendInfo {
        self.inner.describe()
    }
    fn config(&self) -> &ModelConfig {
        self.inner.config()
    }
    fn precision(&self) -> crate::backend::Precision {
        self.inner.precision()
    }
    fn encode(&mut self, frames: &Frames) -> Result<Latents> {
        self.inner.encode(frames)
    }
    fn costs(&mut self, level: Level, ctx: &Latents, goal: &Latents, cands: Candidates) -> Result<Vec<f32>> {
        self.active_costs(level, ctx, goal, cands)
    }
    fn rollout(&mut self, level: Level, ctx: &Latents, cands: Candidates) -> Result<Latents> {
        self.inner.rollout(level, ctx, cands)
    }
    fn encode_macros(&mut self, chunks: &[f32], lens: &[u32], shape: ChunkShape) -> Result<Vec<f32>> {
        self.inner.encode_macros(chunks, lens, shape)
    }
    fn macro_codebook(&self) -> Option<crate::backend::Codebook> {
        self.inner.macro_codebook()
    }
    fn call_bytes(&self, shape: CandShape, level: Level) -> CallBytes {
        self.inner.call_bytes(shape, level)
    }
}
