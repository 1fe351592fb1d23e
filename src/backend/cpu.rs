//! CPU backend: the reference math of `model`, batched over envs x candidates and run on a
//! rayon pool. Work is split into blocks of candidates (each block a single-threaded rollout
//! with large GEMMs), so threads never synchronise inside a forward pass.
use super::{check_cands, BackendInfo, CandShape, ChunkShape, Frames, Latents, WorldModel};
use crate::model::config::ModelConfig;
use crate::model::predictor::Savings;
use crate::model::{terminal_cost, Model};
use crate::weights::LoadedWeights;
use crate::{Error, Result};
use rayon::prelude::*;

pub struct CpuBackend {
    model: Model,
    pool: rayon::ThreadPool,
    threads: usize,
    pub savings: Savings,
    /// Candidates per work block: bounds memory (modulations of a block are
    /// depth x block x h x 6D floats) while keeping GEMMs large.
    pub block: usize,
}

impl CpuBackend {
    /// `threads` 0 = all cores.
    pub fn new(weights: &LoadedWeights, threads: usize) -> Result<Self> {
        Self::from_model(Model::new(weights), threads)
    }

    pub fn from_model(model: Model, threads: usize) -> Result<Self> {
        let threads = if threads == 0 { std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1) } else { threads };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| Error::input(format!("cannot start {threads} CPU threads: {e}")))?;
        Ok(CpuBackend { model, pool, threads, savings: Savings::ALL, block: 384 })
    }

    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Rows per work block: at most `self.block`, blocks of equal size. Within a block the
    /// threads share the work of every GEMM (each packs only its share of the weights, which
    /// matters at a few hundred rows) and of the attention.
    fn block_size(&self, rows: usize) -> usize {
        rows.div_ceil(rows.div_ceil(self.block.max(1))).max(1)
    }

    /// Rollouts of every candidate: `[E*N, h, D]`, by blocks in parallel.
    fn rollout(&self, ctx: &Latents, cands: &[f32], shape: CandShape, high: bool) -> Vec<f32> {
        let d = ctx.dim;
        let (n, h, a) = (shape.cands, shape.horizon, shape.dim);
        let rows = shape.envs * n;
        let bs = self.block_size(rows);
        let model = &self.model;
        let sv = self.savings;
        let mut out = vec![0.0f32; rows * h * d];
        self.pool.install(|| {
            // Blocks run one after another; the threads share each block's GEMMs (column
            // split) and attention, which keeps a block's activations in cache.
            out.chunks_mut(bs * h * d).enumerate().for_each(|(bi, o)| {
                let r0 = bi * bs;
                let nb = o.len() / (h * d);
                let z0: Vec<f32> = (r0..r0 + nb).flat_map(|r| ctx.row(r / n).iter().copied()).collect();
                let c = &cands[r0 * h * a..(r0 + nb) * h * a];
                let z = if high { model.high_rollout(&z0, c, nb, h, sv) } else { model.low_rollout(&z0, c, nb, h, sv) };
                o.copy_from_slice(&z);
            })
        });
        out
    }

    fn costs(&self, all: &[f32], goal: &Latents, shape: CandShape, d: usize) -> Result<Vec<f32>> {
        if goal.rows != shape.envs || goal.dim != d {
            return Err(Error::Shape { what: "goal latents".into(), expected: vec![shape.envs, d], got: vec![goal.rows, goal.dim] });
        }
        let h = shape.horizon;
        Ok((0..shape.envs * shape.cands)
            .map(|r| terminal_cost(&all[(r * h + h - 1) * d..(r * h + h) * d], goal.row(r / shape.cands)))
            .collect())
    }

    fn finals(all: &[f32], rows: usize, h: usize, d: usize) -> Vec<f32> {
        (0..rows).flat_map(|r| all[(r * h + h - 1) * d..(r * h + h) * d].iter().copied()).collect()
    }
}

impl WorldModel for CpuBackend {
    fn describe(&self) -> BackendInfo {
        BackendInfo {
            backend: "cpu".into(),
            device: format!("cpu x {} threads", self.threads),
            details: vec![("savings".into(), format!("{:?}", self.savings)), ("block".into(), self.block.to_string())],
        }
    }

    fn config(&self) -> &ModelConfig {
        &self.model.config
    }

    fn encode(&mut self, frames: &Frames) -> Result<Latents> {
        super::check_frames(&self.model.config, frames)?;
        let s = self.model.config.encoder.image_size;
        let d = self.model.config.latent_dim();
        let img = s * s * 3;
        let bs = frames.count.div_ceil(self.threads).clamp(1, 8);
        let model = &self.model;
        let mut out = vec![0.0f32; frames.count * d];
        self.pool.install(|| {
            out.par_chunks_mut(bs * d).zip(frames.data.par_chunks(bs * img)).for_each(|(o, f)| {
                o.copy_from_slice(&model.encode(f, f.len() / img));
            })
        });
        Latents::new(frames.count, d, out)
    }

    fn low_costs(&mut self, ctx: &Latents, goal: &Latents, cands: &[f32], shape: CandShape) -> Result<Vec<f32>> {
        check_cands(&self.model.config, ctx, cands, shape, false)?;
        let all = self.rollout(ctx, cands, shape, false);
        self.costs(&all, goal, shape, ctx.dim)
    }

    fn low_rollout(&mut self, ctx: &Latents, actions: &[f32], shape: CandShape) -> Result<Latents> {
        check_cands(&self.model.config, ctx, actions, shape, false)?;
        let all = self.rollout(ctx, actions, shape, false);
        let rows = shape.envs * shape.cands;
        Latents::new(rows, ctx.dim, Self::finals(&all, rows, shape.horizon, ctx.dim))
    }

    fn high_costs(&mut self, ctx: &Latents, goal: &Latents, cands: &[f32], shape: CandShape) -> Result<Vec<f32>> {
        check_cands(&self.model.config, ctx, cands, shape, true)?;
        let all = self.rollout(ctx, cands, shape, true);
        self.costs(&all, goal, shape, ctx.dim)
    }

    fn high_rollout(&mut self, ctx: &Latents, macros: &[f32], shape: CandShape) -> Result<Latents> {
        check_cands(&self.model.config, ctx, macros, shape, true)?;
        let all = self.rollout(ctx, macros, shape, true);
        Latents::new(shape.envs * shape.cands * shape.horizon, ctx.dim, all)
    }

    fn encode_macros(&mut self, chunks: &[f32], lens: &[u32], shape: ChunkShape) -> Result<Vec<f32>> {
        super::check_chunks(&self.model.config, chunks, lens, shape)?;
        let dl = self.model.config.high.as_ref().map(|h| h.macro_encoder.latent_dim).unwrap_or(0);
        let bs = shape.batch.div_ceil(self.threads).clamp(1, 256);
        let model = &self.model;
        let row = shape.max_len * shape.dim;
        let mut out = vec![0.0f32; shape.batch * dl];
        self.pool.install(|| {
            out.par_chunks_mut(bs * dl).enumerate().for_each(|(bi, o)| {
                let b = o.len() / dl;
                let c = &chunks[bi * bs * row..(bi * bs + b) * row];
                o.copy_from_slice(&model.encode_macros(c, &lens[bi * bs..bi * bs + b], b, shape.max_len));
            })
        });
        Ok(out)
    }
}
