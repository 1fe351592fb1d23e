//! `GpuBackend`: the `WorldModel` seam on a wgpu device. Weights are uploaded once; each call
//! writes its inputs, replays a cached program (one per shape class) in one submit and reads
//! back one buffer. Arenas and I/O buffers grow only, so repeated CEM iterations allocate
//! nothing.
use super::encoders::{self, EncoderArena};
use super::rollout::{self, Conditioner, Output, RolloutArena, RolloutIo};
use super::weights::{GEncoder, GModel};
use super::program::Program;
use super::kernels::Elem;
use super::vq;
use super::GpuContext;
use crate::backend::precision::Precision;
use crate::backend::{check_cands, check_chunks, check_costs, check_goal, BackendInfo, CallBytes, CandShape, Candidates, ChunkShape, Codebook, Frames, Latents, Level, MacroCodes, WorldModel};
use crate::model::config::ModelConfig;
use crate::model::load::LoadedWeights;
use crate::model::schedule::{Savings, Schedule};
use crate::{Error, Result};
pub use crate::backend::gpu_options::{GpuOptions, MEMORY_ENV};
use std::collections::HashMap;
use std::sync::Arc;

/// Environment variable capping candidates (or images / chunks) per chunk: for tests of
/// chunking and for memory-limited devices.
pub const CHUNK_ENV: &str = "HILEWM_GPU_CHUNK";
/// A grow-only buffer.
#[derive(Default)]
struct Grow {
    buf: Option<wgpu::Buffer>,
}

impl Grow {
    /// The buffer, reallocated when smaller than `bytes`; the flag says it was. Growth rounds
    /// up to a power of two but never past the binding limit, so a bound buffer stays bindable.
    fn get(&mut self, ctx: &GpuContext, label: &str, bytes: u64) -> (wgpu::Buffer, bool) {
        match &self.buf {
            Some(b) if b.size() >= bytes => (b.clone(), false),
            _ => {
                let lim = ctx.dev.limits.max_storage_buffer_binding_size;
                let size = if bytes <= lim { bytes.max(16).next_power_of_two().min(lim) } else { bytes };
                let b = ctx.buffer(label, size);
                self.buf = Some(b.clone());
                (b, true)
            }
        }
    }
}

/// A rollout program's shape class.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
struct Key {
    out: Output,
    envs: usize,
    per_env: usize,
    h: usize,
}

/// One kind of call's device state: its chunk arena, its grow-only input / output buffers
/// (slots), and the programs recorded against them, keyed by shape class. A program's bind
/// groups name these buffers, so replacing any of them drops every program.
struct CallCache<A, K> {
    arena: Option<A>,
    slots: Vec<Grow>,
    programs: HashMap<K, Program>,
}

impl<A, K> Default for CallCache<A, K> {
    fn default() -> Self {
        CallCache { arena: None, slots: Vec::new(), programs: HashMap::new() }
    }
}

impl<A, K: Eq + std::hash::Hash> CallCache<A, K> {
    /// Keeps the arena when it `fits`, else frees it (first: device memory may be tight) and
    /// builds a new one.
    fn arena(&mut self, fits: impl FnOnce(&A) -> bool, make: impl FnOnce() -> A) {
        if !self.arena.as_ref().is_some_and(fits) {
            self.programs.clear();
            self.arena = None;
            self.arena = Some(make());
        }
    }

    /// Buffer `slot` of at least `bytes`.
    fn buffer(&mut self, ctx: &GpuContext, slot: usize, label: &str, bytes: u64) -> wgpu::Buffer {
        if self.slots.len() <= slot {
            self.slots.resize_with(slot + 1, Grow::default);
        }
        let (b, grew) = self.slots[slot].get(ctx, label, bytes);
        if grew {
            self.programs.clear();
        }
        b
    }

    /// The program of `key`, recorded by `build` on first use.
    fn program(&mut self, key: K, what: &str, build: impl FnOnce(&A) -> Program) -> Result<&Program> {
        let arena = self.arena.as_ref().ok_or_else(|| Error::Gpu(format!("{what} arena missing")))?;
        Ok(self.programs.entry(key).or_insert_with(|| build(arena)))
    }
}

/// Slots of a rollout cache.
const CANDS: usize = 0;
const CONTEXT: usize = 1;
const GOALS: usize = 2;
/// Costs `[R]`, bound by the cost kernel.
const COSTS: usize = 3;
/// Finals / waypoints: only a copy destination, so it may exceed the binding limit.
const OUTPUTS: usize = 4;
/// Slots of an encoder cache.
const INPUT: usize = 0;
const KEYS: usize = 1;
const LATENTS: usize = 2;

pub struct GpuBackend {
    ctx: Arc<GpuContext>,
    model: GModel,
    opts: GpuOptions,
    low: CallCache<RolloutArena, Key>,
    high: CallCache<RolloutArena, Key>,
    /// Keyed by image count.
    vit: CallCache<EncoderArena, usize>,
    /// Keyed by (count, max_len).
    mac: CallCache<EncoderArena, (usize, usize)>,
}

impl GpuBackend {
    pub fn new(weights: &LoadedWeights, opts: GpuOptions) -> Result<Self> {
        let ctx = GpuContext::open(opts.adapter.as_deref())?;
        Self::with_context(ctx, weights, opts)
    }

    /// On an already open device (tests share one).
    pub fn with_context(ctx: Arc<GpuContext>, weights: &LoadedWeights, opts: GpuOptions) -> Result<Self> {
        weights.config.validate()?;
        let elem = ctx.dev.operands(opts.precision)?;
        let model = GModel::upload(&ctx, &weights.config, &weights.params, elem);
        ctx.dev.take_errors()?;
        Ok(GpuBackend { ctx, model, opts, low: CallCache::default(), high: CallCache::default(), vit: CallCache::default(), mac: CallCache::default() })
    }

    pub fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }

    /// Per-kernel timestamp profiling of every following call.
    pub fn set_profiling(&self, on: bool) -> Result<()> {
        self.ctx.set_profiling(on)
    }

    fn max_chunk(&self) -> usize {
        self.opts
            .max_chunk
            .or_else(|| std::env::var(CHUNK_ENV).ok().and_then(|v| v.parse().ok()))
            .unwrap_or(usize::MAX)
            .max(1)
    }

    /// Rows per chunk given the floats each row needs in each arena buffer.
    fn chunk_rows(&self, per_buffer: &[usize], rows: usize, what: &str) -> Result<usize> {
        let bind = self.ctx.dev.limits.max_storage_buffer_binding_size.min(self.ctx.dev.limits.max_buffer_size);
        let largest = (*per_buffer.iter().max().unwrap_or(&1)).max(1) as u64 * 4;
        let total: u64 = per_buffer.iter().map(|&f| f as u64 * 4).sum::<u64>().max(1);
        let by_bind = bind / largest;
        if by_bind == 0 {
            return Err(Error::Gpu(format!("one {what} needs a {largest}-byte buffer; the adapter binds at most {bind} bytes")));
        }
        let by_budget = (self.opts.memory_budget / total).max(1);
        Ok(rows.min(by_bind as usize).min(by_budget as usize).min(self.max_chunk()).max(1))
    }

    fn check_binding(&self, what: &str, bytes: u64) -> Result<()> {
        let lim = self.ctx.dev.limits.max_storage_buffer_binding_size;
        if bytes > lim {
            return Err(Error::input(format!("{what} take {bytes} bytes, more than the adapter binds at once ({lim}); split the call")));
        }
        Ok(())
    }

    fn run_rollout(&mut self, level: Level, ctx_l: &Latents, goal: Option<&Latents>, candidates: Candidates, out: Output) -> Result<Vec<f32>> {
        let cfg = &self.model.config;
        check_cands(cfg, ctx_l, candidates, level)?;
        let Candidates { data: cands, shape } = candidates;
        let d = cfg.latent_dim();
        if let Some(g) = goal {
            check_goal(cfg, g, shape)?;
        }
        let (pred, head, cond, cond_hidden, stage) = match (&self.model.high, level) {
            (Some(hl), Level::High) => (&hl.predictor, &hl.pred_proj, Conditioner::Macro(&hl.macro_to_condition), (1, 1), "high"),
            (_, Level::Low) => {
                let e = &self.model.embedder;
                (&self.model.predictor, &self.model.pred_proj, Conditioner::Embedder(e), (e[0].dout, e[1].dout), "low")
            }
            (None, Level::High) => return Err(Error::input("this model has no high level (load a Hi-LeWM file)")),
        };
        let rows = shape.envs * shape.cands;
        let h = shape.horizon;
        let cand_bytes = (cands.len() * 4) as u64;
        self.check_binding("candidates", cand_bytes)?;
        let out_floats = match out {
            Output::Costs => rows,
            Output::Finals => rows * d,
            Output::Waypoints => rows * h * d,
        };
        let out_bytes = (out_floats * 4) as u64;
        if out == Output::Costs {
            self.check_binding("costs", out_bytes)?;
        }
        if out_bytes > self.ctx.dev.limits.max_buffer_size {
            return Err(Error::input(format!("{out_floats} output floats exceed the adapter's largest buffer; split the call")));
        }
        let sizes = rollout::row_sizes(pred, head, cond_hidden, h);
        let want_b = self.chunk_rows(&sizes.per_buffer, rows, "candidate")?;
        let lv = match level {
            Level::High => &mut self.high,
            Level::Low => &mut self.low,
        };
        let c = &self.ctx;
        // Reuse the arena when it holds this call's chunk; else grow it.
        let cap_horizon = lv.arena.as_ref().map_or(h, |a| a.cap_horizon.max(h));
        lv.arena(|a| a.cap_horizon >= h && a.cap_rows >= want_b, || RolloutArena::new(c, pred, head, cond_hidden, want_b, cap_horizon));
        let cb = lv.buffer(c, CANDS, "candidates", cand_bytes);
        let xb = lv.buffer(c, CONTEXT, "context", (ctx_l.data.len() * 4) as u64);
        let gb = lv.buffer(c, GOALS, "goals", (shape.envs * d * 4) as u64);
        let ob = if out == Output::Costs { lv.buffer(c, COSTS, "costs", out_bytes) } else { lv.buffer(c, OUTPUTS, "outputs", out_bytes) };
        c.write(&cb, 0, bytemuck::cast_slice(cands));
        c.write(&xb, 0, bytemuck::cast_slice(&ctx_l.data));
        if let Some(g) = goal {
            c.write(&gb, 0, bytemuck::cast_slice(&g.data));
        }
        let key = Key { out, envs: shape.envs, per_env: shape.cands, h };
        let sched = Schedule::of(&pred.cfg, h, Savings::ALL);
        let prog = lv.program(key, "rollout", |arena| {
            let io = RolloutIo { cands: &cb, ctx: &xb, goal: &gb, out: &ob };
            rollout::build(c, pred, head, &cond, arena, &io, shape.envs, shape.cands, &sched, shape.dim, out, stage)
        })?;
        c.run(&[prog], Some((&ob, out_bytes)))
    }

    fn precision_note(&self) -> String {
        match self.model.elem {
            Elem::F32 => "f32".into(),
            Elem::F16 => "f16 GEMM and attention operands, f32 accumulation, norms, softmax, residuals, activations and costs".into(),
        }
    }

    /// Programs cached so far (for tests of reuse).
    pub fn cached_programs(&self) -> usize {
        self.low.programs.len() + self.high.programs.len() + self.vit.programs.len() + self.mac.programs.len()
    }
}

impl WorldModel for GpuBackend {
    fn describe(&self) -> BackendInfo {
        let s = &self.ctx.dev.summary;
        let mut details = s.details();
        details.push(("weights".into(), format!("{:.1} MiB resident", self.model.bytes as f64 / (1 << 20) as f64)));
        details.push(("activation budget".into(), format!("{} MiB per chunk", self.opts.memory_budget >> 20)));
        details.push(("pipelines".into(), self.ctx.pipelines.len().to_string()));
        details.push(("precision".into(), self.precision_note()));
        BackendInfo { backend: "gpu".into(), device: s.label(), details }
    }

    fn config(&self) -> &ModelConfig {
        &self.model.config
    }

    fn precision(&self) -> Precision {
        self.opts.precision
    }

    fn encode(&mut self, frames: &Frames) -> Result<Latents> {
        crate::backend::check_frames(&self.model.config, frames)?;
        let enc = &self.model.encoder;
        let proj = &self.model.projector;
        let d = proj.fc2.dout;
        let rows = match enc {
            GEncoder::Vit(v) => encoders::vit_rows(v, proj),
            GEncoder::Cnn(v) => encoders::cnn_rows(v, proj),
        };
        let b = self.chunk_rows(&rows, frames.count, "image")?;
        let px_bytes = frames.data.len() as u64;
        self.check_binding("frames", px_bytes)?;
        let lv = &mut self.vit;
        let c = &self.ctx;
        lv.arena(|a| a.cap_items >= b, || EncoderArena::new(c, &rows, b));
        let pb = lv.buffer(c, INPUT, "pixels", px_bytes);
        let ob = lv.buffer(c, LATENTS, "latents", (frames.count * d * 4) as u64);
        c.write(&pb, 0, &frames.data);
        let prog = lv.program(frames.count, "encoder", |arena| match enc {
            GEncoder::Vit(v) => encoders::build_vit(c, v, proj, arena, &pb, &ob, frames.count),
            GEncoder::Cnn(v) => encoders::build_cnn(c, v, proj, arena, &pb, &ob, frames.count),
        })?;
        let data = c.run(&[prog], Some((&ob, (frames.count * d * 4) as u64)))?;
        Latents::new(frames.count, d, data)
    }

    fn costs(&mut self, level: Level, ctx: &Latents, goal: &Latents, cands: Candidates) -> Result<Vec<f32>> {
        check_costs(self.run_rollout(level, ctx, Some(goal), cands, Output::Costs)?, cands.shape, level.name())
    }

    fn rollout(&mut self, level: Level, ctx: &Latents, cands: Candidates) -> Result<Latents> {
        let CandShape { envs, cands: n, horizon: h, .. } = cands.shape;
        let (output, rows) = match level {
            Level::Low => (Output::Finals, envs * n),
            Level::High => (Output::Waypoints, envs * n * h),
        };
        let data = self.run_rollout(level, ctx, None, cands, output)?;
        Latents::new(rows, ctx.dim, data)
    }

    /// Host: the output and its staging copy (rounded up to a power of two). Device: one
    /// chunk's arena (bounded by the activation budget) plus the whole call's inputs and output.
    fn call_bytes(&self, shape: CandShape, level: Level) -> CallBytes {
        let out = 4 * crate::backend::rollout_output_floats(&self.model.config, shape);
        let rows = shape.envs * shape.cands;
        let (pred, head, cond_hidden) = match (&self.model.high, level) {
            (Some(hl), Level::High) => (&hl.predictor, &hl.pred_proj, (1, 1)),
            _ => (&self.model.predictor, &self.model.pred_proj, (self.model.embedder[0].dout, self.model.embedder[1].dout)),
        };
        let sizes = rollout::row_sizes(pred, head, cond_hidden, shape.horizon.min(1 << 20));
        let per_row: u128 = sizes.per_buffer.iter().map(|&f| 4 * f as u128).sum();
        let chunk = self.chunk_rows(&sizes.per_buffer, rows, "candidate").unwrap_or(rows) as u128;
        let inputs = 4 * (rows as u128 * shape.horizon as u128 * shape.dim as u128 + 2 * (shape.envs * self.model.config.latent_dim()) as u128);
        CallBytes { host: 3 * out, device: chunk * per_row + inputs + 2 * out }
    }

    fn encode_macros(&mut self, chunks: &[f32], lens: &[u32], shape: ChunkShape) -> Result<Vec<f32>> {
        let (latents, _) = self.run_macro_encoder(chunks, lens, shape)?;
        Ok(latents)
    }

    fn macro_codebook(&self) -> Option<Codebook> {
        self.model.high.as_ref().and_then(|h| h.macro_encoder.codebook.as_ref()).map(|(_, cb)| cb.clone())
    }

    /// The indices come from the device's nearest-code kernel, not from a host lookup.
    fn encode_macro_codes(&mut self, chunks: &[f32], lens: &[u32], shape: ChunkShape) -> Result<MacroCodes> {
        match self.run_macro_encoder(chunks, lens, shape)? {
            (latents, Some(codes)) => Ok(MacroCodes { latents, codes }),
            (_, None) => Err(Error::input("this model's macro encoder has no VQ codebook")),
        }
    }
}

impl GpuBackend {
    /// g on the device: latents `[B, d_l]` and, for a VQ encoder, the chosen codes.
    fn run_macro_encoder(&mut self, chunks: &[f32], lens: &[u32], shape: ChunkShape) -> Result<(Vec<f32>, Option<Vec<u32>>)> {
        check_chunks(&self.model.config, chunks, lens, shape)?;
        let g = &self.model.high.as_ref().ok_or_else(|| Error::input("this model has no macro encoder (load a Hi-LeWM file)"))?.macro_encoder;
        let dl = g.cfg.latent_dim;
        // Sized for the longest chunks the encoder takes, so any max_len fits the arena.
        let rows = encoders::macro_rows(g, g.cfg.max_seq_len);
        let b = self.chunk_rows(&rows, shape.batch, "action chunk")?;
        self.check_binding("action chunks", (chunks.len() * 4) as u64)?;
        let lv = &mut self.mac;
        let c = &self.ctx;
        lv.arena(|a| a.cap_items >= b, || EncoderArena::new(c, &rows, b));
        let keys: Vec<u32> = lens.iter().map(|l| l + 1).collect();
        let ib = lv.buffer(c, INPUT, "chunks", (chunks.len() * 4) as u64);
        let kb = lv.buffer(c, KEYS, "chunk keys", (keys.len() * 4) as u64);
        // A VQ encoder writes each chunk's code index after the latents.
        let width = if g.codebook.is_some() { dl + 1 } else { dl };
        let ob = lv.buffer(c, LATENTS, "macro latents", (shape.batch * width * 4) as u64);
        c.write(&ib, 0, bytemuck::cast_slice(chunks));
        c.write(&kb, 0, bytemuck::cast_slice(&keys));
        let prog = lv.program((shape.batch, shape.max_len), "macro encoder", |arena| encoders::build_macro(c, g, arena, &ib, &kb, &ob, shape.batch, shape.max_len))?;
        let out = c.run(&[prog], Some((&ob, (shape.batch * width * 4) as u64)))?;
        Ok(if g.codebook.is_some() {
            let (latents, codes) = vq::split(out, shape.batch, dl);
            (latents, Some(codes))
        } else {
            (out, None)
        })
    }
}
