//! CPU backend: the reference math of `model`, batched over envs x candidates and run on a
//! rayon pool. Rollouts are split into blocks of candidates, each a single-threaded rollout
//! with large GEMMs on one core, so threads never synchronise inside a forward pass.
use super::{check_cands, check_costs, check_goal, BackendInfo, CallBytes, CandShape, Candidates, ChunkShape, Codebook, Frames, Latents, Level, WorldModel};
use crate::model::config::ModelConfig;
use crate::model::predictor::{Savings, Scratch};
use crate::model::{terminal_cost, Model};
use crate::model::load::LoadedWeights;
use super::cpu_precision::{self, Bf16Support};
use super::Precision;
use crate::{Error, Result};
use rayon::prelude::*;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

pub struct CpuBackend {
    model: Model,
    pool: rayon::ThreadPool,
    threads: usize,
    pub savings: Savings,
    /// Candidates per work block: bounds memory (modulations of a block are
    /// depth x block x h x 6D floats) while keeping GEMMs large.
    pub block: usize,
    /// Per thread of `pool`: a one-thread pool that runs a block's rollout (inside it the
    /// layers see one thread and do not split their work) and its buffers, kept between calls.
    workers: Vec<(rayon::ThreadPool, Mutex<Scratch>)>,
    /// The GEMMs' operand type (the model's Linears were packed for it).
    precision: Precision,
}

/// The cores this process may use (its affinity and cgroup quota included).
pub fn available_cores() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

/// A requested thread count made usable: 0 means every core, and more threads than cores
/// (which only adds switching and shrinks each thread's work blocks) is capped to the cores,
/// with a note saying so.
pub fn usable_threads(requested: usize) -> (usize, Option<String>) {
    let cores = available_cores();
    match requested {
        0 => (cores, None),
        t if t > cores => (cores, Some(format!("--threads {t}: this machine gives the process {cores} cores; using {cores} threads"))),
        t => (t, None),
    }
}

impl CpuBackend {
    /// `threads` 0 = all cores.
    pub fn new(weights: &LoadedWeights, threads: usize) -> Result<Self> {
        crate::model::cpu_path::check()?;
        Self::from_model(Model::new(weights), threads)
    }

    /// At `precision`: f32, or bf16 GEMM operands where this CPU runs the bf16 kernel (else
    /// the refusal of `cpu_precision::check`).
    pub fn with_precision(weights: &LoadedWeights, threads: usize, precision: Precision) -> Result<Self> {
        cpu_precision::check(precision, Bf16Support::detect())?;
        crate::model::cpu_path::check()?;
        let mut backend = Self::from_model(Model::new_with(weights, cpu_precision::operands(precision)), threads)?;
        backend.precision = precision;
        Ok(backend)
    }

    pub fn from_model(model: Model, threads: usize) -> Result<Self> {
        let threads = if threads == 0 { available_cores() } else { threads };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| Error::input(format!("cannot start {threads} CPU threads: {e}")))?;
        let workers = (0..threads)
            .map(|_| {
                let p = rayon::ThreadPoolBuilder::new().num_threads(1).build().map_err(|e| Error::input(format!("cannot start a CPU worker thread: {e}")))?;
                Ok((p, Mutex::new(Scratch::default())))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(CpuBackend { model, pool, threads, savings: Savings::ALL, block: 384, workers, precision: Precision::F32 })
    }

    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Rows per work block: at most `self.block` and at most an equal share per thread, blocks
    /// of equal size.
    fn block_size(&self, rows: usize) -> usize {
        let cap = self.block.max(1).min(rows.div_ceil(self.threads));
        rows.div_ceil(rows.div_ceil(cap.max(1))).max(1)
    }

    /// Rollouts of every candidate: `[E*N, h, D]`, by blocks in parallel.
    fn trajectories(&mut self, level: Level, ctx: &Latents, cands: Candidates) -> Vec<f32> {
        let Candidates { data: cands, shape } = cands;
        let d = ctx.dim;
        let (n, h, a) = (shape.cands, shape.horizon, shape.dim);
        let rows = shape.envs * n;
        let block_rows = self.block_size(rows);
        let model = &self.model;
        let sv = self.savings;
        let mut out = vec![0.0f32; rows * h * d];
        let blocks: Vec<Mutex<&mut [f32]>> = out.chunks_mut(block_rows * h * d).map(Mutex::new).collect();
        let next = AtomicUsize::new(0);
        // One OS thread per worker takes blocks until none are left. Each installs into its
        // own one-thread pool from outside rayon, which blocks plainly (a rayon worker would
        // steal other blocks while it waits and re-enter its own buffers).
        std::thread::scope(|s| {
            for (one, scratch) in &self.workers {
                let (blocks, next) = (&blocks, &next);
                s.spawn(move || {
                    let mut guard = scratch.lock().unwrap_or_else(|e| e.into_inner());
                    let scratch: &mut Scratch = &mut guard;
                    one.install(|| {
                        loop {
                            let block = next.fetch_add(1, Ordering::Relaxed);
                            let Some(blk) = blocks.get(block) else { break };
                            let mut o = blk.lock().unwrap_or_else(|e| e.into_inner());
                            let r0 = block * block_rows;
                            let nb = o.len() / (h * d);
                            let z0: Vec<f32> = (r0..r0 + nb).flat_map(|r| ctx.row(r / n).iter().copied()).collect();
                            let c = &cands[r0 * h * a..(r0 + nb) * h * a];
                            let z = match level {
                                Level::High => model.high_rollout(&z0, c, nb, h, sv, scratch),
                                Level::Low => model.low_rollout(&z0, c, nb, h, sv, scratch),
                            };
                            o.copy_from_slice(&z);
                        }
                    })
                });
            }
        });
        drop(blocks);
        out
    }

    fn terminal_costs(&self, all: &[f32], goal: &Latents, shape: CandShape, d: usize) -> Vec<f32> {
        let h = shape.horizon;
        (0..shape.envs * shape.cands).map(|r| terminal_cost(&all[(r * h + h - 1) * d..(r * h + h) * d], goal.row(r / shape.cands))).collect()
    }

    /// Host bytes of a rollout call: the whole trajectory `[rows, h, D]` and its final rows,
    /// plus each worker's buffers for one block (see `model::predictor::Scratch`: latents,
    /// conditions, per-layer modulations `h x 6D` and key/value caches, the step workspace).
    fn rollout_bytes(&self, shape: CandShape, level: Level) -> u128 {
        let cfg = &self.model.config;
        let p = match (&cfg.high, level) {
            (Some(h), Level::High) => &h.predictor,
            _ => &cfg.predictor,
        };
        let (h, d, f, depth) = (shape.horizon as u128, p.dim as u128, p.num_frames as u128, p.depth as u128);
        let (inner, mlp) = (p.inner() as u128, p.mlp_dim as u128);
        let per_row = h * d * (5 + 6 * depth) + 2 * d + depth * f * 3 * inner + f * (3 * d + inner + mlp);
        let rows = shape.envs as u128 * shape.cands as u128;
        let block = (self.block.max(1) as u128).min(rows.div_ceil(self.threads as u128)).max(1);
        let out = super::rollout_output_floats(cfg, shape);
        4 * (out + rows * d + self.threads as u128 * block * per_row)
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
            details: vec![
                ("savings".into(), format!("{:?}", self.savings)),
                ("block".into(), self.block.to_string()),
                ("gemm".into(), if self.precision == Precision::Bf16 { "bf16 AVX512-BF16 (hilewm)".into() } else { crate::model::gemm::library().into() }),
            ],
        }
    }

    fn precision(&self) -> Precision {
        self.precision
    }

    fn config(&self) -> &ModelConfig {
        &self.model.config
    }

    fn encode(&mut self, frames: &Frames) -> Result<Latents> {
        super::check_frames(&self.model.config, frames)?;
        let s = self.model.config.encoder.image_size();
        let d = self.model.config.latent_dim();
        let img = s * s * 3;
        let images_per_task = frames.count.div_ceil(self.threads).clamp(1, 8);
        let model = &self.model;
        let mut out = vec![0.0f32; frames.count * d];
        self.pool.install(|| {
            out.par_chunks_mut(images_per_task * d).zip(frames.data.par_chunks(images_per_task * img)).for_each(|(o, f)| {
                o.copy_from_slice(&model.encode(f, f.len() / img));
            })
        });
        Latents::new(frames.count, d, out)
    }

    fn costs(&mut self, level: Level, ctx: &Latents, goal: &Latents, cands: Candidates) -> Result<Vec<f32>> {
        check_cands(&self.model.config, ctx, cands, level)?;
        check_goal(&self.model.config, goal, cands.shape)?;
        let all = self.trajectories(level, ctx, cands);
        check_costs(self.terminal_costs(&all, goal, cands.shape, ctx.dim), cands.shape, level.name())
    }

    fn rollout(&mut self, level: Level, ctx: &Latents, cands: Candidates) -> Result<Latents> {
        check_cands(&self.model.config, ctx, cands, level)?;
        let all = self.trajectories(level, ctx, cands);
        let CandShape { envs, cands: n, horizon: h, .. } = cands.shape;
        match level {
            Level::Low => Latents::new(envs * n, ctx.dim, Self::finals(&all, envs * n, h, ctx.dim)),
            Level::High => Latents::new(envs * n * h, ctx.dim, all),
        }
    }

    fn call_bytes(&self, shape: CandShape, level: Level) -> CallBytes {
        CallBytes { host: self.rollout_bytes(shape, level), device: 0 }
    }

    fn macro_codebook(&self) -> Option<Codebook> {
        self.model.high.as_ref().and_then(|h| h.macro_encoder.codebook.clone())
    }

    fn encode_macros(&mut self, chunks: &[f32], lens: &[u32], shape: ChunkShape) -> Result<Vec<f32>> {
        super::check_chunks(&self.model.config, chunks, lens, shape)?;
        let dl = self.model.config.high.as_ref().map(|h| h.macro_encoder.latent_dim).unwrap_or(0);
        let chunks_per_task = shape.batch.div_ceil(self.threads).clamp(1, 256);
        let model = &self.model;
        let row = shape.max_len * shape.dim;
        let mut out = vec![0.0f32; shape.batch * dl];
        self.pool.install(|| {
            out.par_chunks_mut(chunks_per_task * dl).enumerate().for_each(|(bi, o)| {
                let b = o.len() / dl;
                let c = &chunks[bi * chunks_per_task * row..(bi * chunks_per_task + b) * row];
                o.copy_from_slice(&model.encode_macros(c, &lens[bi * chunks_per_task..bi * chunks_per_task + b], b, shape.max_len));
            })
        });
        Ok(out)
    }
}
