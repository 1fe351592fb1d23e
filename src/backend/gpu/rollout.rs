//! Predictor rollouts as programs: conditions and AdaLN modulations once per (candidate,
//! step), then the steps of the rollout schedule (`model::schedule`: which tokens each step
//! computes, which need queries, which take their own value row). A batch larger than the
//! arena is split into chunks, all recorded into one program.
use super::kernels::*;
use super::program::{Program, ProgramBuilder};
use super::weights::{GLinear, GPredictor, GProj};
use super::GpuContext;
use crate::model::constants::MODULATION_LN_EPS;
use crate::model::schedule::{BlockStep, Schedule, Step};

/// How conditions are made from candidate rows.
pub enum Conditioner<'a> {
    /// Low level: the action `Embedder` (Conv1d-as-Linear, Linear + SiLU, Linear).
    Embedder(&'a [GLinear; 3]),
    /// High level: `macro_to_condition`.
    Macro(&'a GLinear),
}

/// What a call brings back.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Output {
    /// Terminal cost per candidate `[R]`.
    Costs,
    /// Final latent per candidate `[R, D]`.
    Finals,
    /// Every predicted latent `[R, h, D]`.
    Waypoints,
}

/// Chunk-sized activations, reused by every chunk and every call.
pub struct RolloutArena {
    /// Candidate rows one chunk holds.
    pub cap_rows: usize,
    /// Steps (action blocks or macros) each row holds.
    pub cap_horizon: usize,
    /// The action embedder's two hidden layers (low level).
    cond_hidden1: wgpu::Buffer,
    cond_hidden2: wgpu::Buffer,
    /// One condition per (candidate, step), and its SiLU.
    conditions: wgpu::Buffer,
    silu_conditions: wgpu::Buffer,
    /// z_0 .. z_h per candidate: the context latent, then each step's prediction.
    latents: wgpu::Buffer,
    /// The transformer's residual stream over the window's frames.
    residual: wgpu::Buffer,
    /// The modulated layer norm of the residual (attention and MLP inputs).
    normed: wgpu::Buffer,
    attention: wgpu::Buffer,
    mlp_hidden: wgpu::Buffer,
    /// The final norm and the head's hidden layer, on the last token.
    final_norm: wgpu::Buffer,
    head_hidden: wgpu::Buffer,
    /// Finals or waypoints gathered for the copy out.
    chunk_out: wgpu::Buffer,
    /// Per block: the AdaLN modulations (6 D per condition) and the q/k/v cache of the window.
    modulations: Vec<wgpu::Buffer>,
    qkv_cache: Vec<wgpu::Buffer>,
}

/// Floats per candidate of each arena buffer (the binding limit applies to the largest).
pub struct RowSizes {
    pub per_buffer: Vec<usize>,
}

/// The arena's buffers as (label, floats per candidate), in the order of `RolloutArena`'s
/// fields: the one list that both sizes chunks and allocates them.
fn layout(p: &GPredictor, head: &GProj, cond_hidden: (usize, usize), h: usize) -> Vec<(&'static str, usize)> {
    let c = &p.cfg;
    let (d, f, inner) = (c.dim, c.num_frames, c.inner());
    let mut v = vec![
        ("cond hidden 1", h * cond_hidden.0),
        ("cond hidden 2", h * cond_hidden.1),
        ("conditions", h * d),
        ("silu conditions", h * d),
        ("latents", (h + 1) * d),
        ("residual", f * d),
        ("normed", f * d),
        ("attention", f * inner),
        ("mlp hidden", f * c.mlp_dim),
        ("final norm", d),
        ("head hidden", head.fc1.dout),
        ("chunk out", h * d),
    ];
    v.extend(std::iter::repeat_n(("modulations", h * 6 * d), c.depth));
    v.extend(std::iter::repeat_n(("qkv cache", f * 3 * inner), c.depth));
    v
}

pub fn row_sizes(p: &GPredictor, head: &GProj, cond_hidden: (usize, usize), h: usize) -> RowSizes {
    RowSizes { per_buffer: layout(p, head, cond_hidden, h).into_iter().map(|(_, floats)| floats).collect() }
}

impl RolloutArena {
    pub fn new(ctx: &GpuContext, p: &GPredictor, head: &GProj, cond_hidden: (usize, usize), cap_rows: usize, cap_horizon: usize) -> Self {
        let depth = p.cfg.depth;
        let mut bufs = layout(p, head, cond_hidden, cap_horizon).into_iter().map(|(label, floats)| ctx.buffer(label, (floats * cap_rows * 4) as u64));
        let mut next = || bufs.next().expect("the layout lists every arena buffer");
        // Fields are initialised in the order written, which is the layout's order.
        RolloutArena {
            cap_rows,
            cap_horizon,
            cond_hidden1: next(),
            cond_hidden2: next(),
            conditions: next(),
            silu_conditions: next(),
            latents: next(),
            residual: next(),
            normed: next(),
            attention: next(),
            mlp_hidden: next(),
            final_norm: next(),
            head_hidden: next(),
            chunk_out: next(),
            modulations: (0..depth).map(|_| next()).collect(),
            qkv_cache: (0..depth).map(|_| next()).collect(),
        }
    }
}

/// Per-call inputs and outputs, sized for the whole batch (not chunked).
pub struct RolloutIo<'a> {
    pub cands: &'a wgpu::Buffer,
    pub ctx: &'a wgpu::Buffer,
    pub goal: &'a wgpu::Buffer,
    /// Costs `[R]` (bound) or the copy destination of finals / waypoints.
    pub out: &'a wgpu::Buffer,
}

/// `out = epilogue(x W^T)` through `l`, with `p`'s shapes and row maps; the bias flag
/// follows whether the Linear has one.
#[allow(clippy::too_many_arguments)]
fn gemm(pb: &mut ProgramBuilder, l: &GLinear, p: GemmParams, act: Act, res: Residual, x: &wgpu::Buffer, gate: Option<&wgpu::Buffer>, out: &wgpu::Buffer) {
    let p = GemmParams { flags: 0, ..p }.with_flags(l.b.is_some(), act, res);
    pb.gemm(p, x, &l.w, l.b.as_ref(), gate, out);
}

/// GEMM params of a gated residual update through `l`: `xmap` places the rows in the residual
/// stream, and the gate is modulation `gate` (of the six, D wide each) of the row's condition.
fn gated(l: &GLinear, rows: usize, xmap: RowMap, mmap: RowMap, d: usize, gate: usize) -> GemmParams {
    let mut p = gp(l, rows);
    p.omap = xmap;
    p.gmap = mmap;
    p.ldg = (6 * d) as u32;
    p.g_col = (gate * d) as u32;
    p
}

/// GEMM params for `rows` rows through `l`, contiguous.
fn gp(l: &GLinear, rows: usize) -> GemmParams {
    GemmParams::new(rows, l.dout, l.din)
}

/// Records the rollout of candidates `[envs * per_env, h, width]` in chunks of `arena.cap_rows`
/// rows (the arena is sized by the caller for this call's chunk), walking `sched` step by
/// step and block by block as the CPU reference does.
#[allow(clippy::too_many_arguments)]
pub fn build(
    ctx: &GpuContext,
    p: &GPredictor,
    head: &GProj,
    cond: &Conditioner,
    arena: &RolloutArena,
    io: &RolloutIo,
    envs: usize,
    per_env: usize,
    sched: &Schedule,
    width: usize,
    output: Output,
    stage: &str,
) -> Program {
    debug_assert_eq!((sched.frames, sched.depth), (p.cfg.num_frames, p.cfg.depth), "a schedule of this predictor");
    // Modulations are always made once per (candidate, condition) here: the same numbers as
    // once per window, without keeping a per-window copy.
    debug_assert!(sched.savings.cache_modulation);
    let total = envs * per_env;
    let mut pb = ProgramBuilder::with_operands(ctx, p.elem);
    let rec = Recorder { p, head, arena, io, per_env, horizon: sched.horizon, stage };
    let mut first = 0;
    while first < total {
        let chunk = Chunk { first, rows: arena.cap_rows.min(total - first) };
        rec.conditions(&mut pb, cond, width, chunk);
        for step in sched.steps() {
            pb.stage(format!("{stage}.step{}", step.t));
            rec.tokens(&mut pb, &step, chunk);
            for j in 0..p.blocks.len() {
                rec.block(&mut pb, &step, &sched.block(&step, j), j, chunk);
            }
            rec.head(&mut pb, &step, chunk);
        }
        rec.output(&mut pb, output, chunk);
        first += chunk.rows;
    }
    pb.finish()
}

/// A chunk of the batch: candidate rows `first .. first + rows`.
#[derive(Clone, Copy)]
struct Chunk {
    first: usize,
    rows: usize,
}

/// What every part of a rollout's recording shares.
struct Recorder<'a> {
    p: &'a GPredictor,
    head: &'a GProj,
    arena: &'a RolloutArena,
    io: &'a RolloutIo<'a>,
    per_env: usize,
    /// Steps h of the rollout.
    horizon: usize,
    stage: &'a str,
}

impl Recorder<'_> {
    /// Conditions and modulations once per (candidate, step), and z_0 of every candidate: the
    /// context latent of its env.
    fn conditions(&self, pb: &mut ProgramBuilder, cond: &Conditioner, width: usize, chunk: Chunk) {
        let (a, io, h, d) = (self.arena, self.io, self.horizon, self.p.cfg.dim);
        pb.stage(format!("{}.conditions", self.stage));
        let rows = chunk.rows * h;
        let mut first = GemmParams::new(rows, 0, width);
        first.xmap = RowMap::affine(1, chunk.first * h);
        match cond {
            Conditioner::Embedder(e) => {
                let p0 = GemmParams { n: e[0].dout as u32, ldo: e[0].dout as u32, ..first };
                gemm(pb, &e[0], p0, Act::None, Residual::None, io.cands, None, &a.cond_hidden1);
                gemm(pb, &e[1], gp(&e[1], rows), Act::Silu, Residual::None, &a.cond_hidden1, None, &a.cond_hidden2);
                gemm(pb, &e[2], gp(&e[2], rows), Act::None, Residual::None, &a.cond_hidden2, None, &a.conditions);
            }
            Conditioner::Macro(m) => {
                let p0 = GemmParams { n: m.dout as u32, ldo: m.dout as u32, ..first };
                gemm(pb, m, p0, Act::None, Residual::None, io.cands, None, &a.conditions);
            }
        }
        pb.rows(RowsParams::new(rows, d).act(Act::Silu), &a.conditions, None, &a.silu_conditions);
        for (j, blk) in self.p.blocks.iter().enumerate() {
            gemm(pb, &blk.ada, gp(&blk.ada, rows), Act::None, Residual::None, &a.silu_conditions, None, &a.modulations[j]);
        }
        let mut zp = RowsParams::new(chunk.rows, d);
        zp.amap = RowMap::broadcast(self.per_env, chunk.first);
        zp.omap = RowMap::affine(h + 1, 0);
        pb.rows(zp, io.ctx, None, &a.latents);
    }

    /// The step's computed tokens into the residual stream: their latents plus positions.
    fn tokens(&self, pb: &mut ProgramBuilder, step: &Step, chunk: Chunk) {
        let (a, h, d) = (self.arena, self.horizon, self.p.cfg.dim);
        let (first_pos, computed) = (step.first, step.count);
        let mut wp = RowsParams::new(chunk.rows * computed, d).add_b(RowMap::grouped(computed, 0, first_pos), d);
        wp.amap = RowMap::grouped(computed, h + 1, step.latent(0));
        pb.rows(wp, &a.latents, Some(&self.p.pos), &a.residual);
    }

    /// Block `j` of `step`: modulated attention over the window (the cache holds the other
    /// positions' keys and values, written by earlier steps at their window positions), then
    /// the modulated MLP; only the last token's in the tail blocks.
    fn block(&self, pb: &mut ProgramBuilder, step: &Step, block: &BlockStep, j: usize, chunk: Chunk) {
        let (a, c, h, b) = (self.arena, &self.p.cfg, self.horizon, chunk.rows);
        let (d, frames, inner) = (c.dim, c.num_frames, c.inner());
        let (first_pos, computed) = (step.first, step.count);
        let rows = b * computed;
        // Latent / condition index of the first computed token.
        let first_latent = step.latent(0);
        let blk = &self.p.blocks[j];
        let all_mods = RowMap::grouped(computed, h, first_latent);
        // attention
        let np = NormParams::new(rows, d, MODULATION_LN_EPS).modulate(6 * d, 0, d, all_mods).then_affine(blk.attn_norm.eps);
        pb.norm(np, &a.residual, None, Some(&a.modulations[j]), Some(&blk.attn_norm.gb), &a.normed);
        let mut qp = gp(&blk.qkv, rows);
        qp.omap = RowMap::grouped(computed, frames, first_pos);
        pb.gemm_qkv(GemmParams { flags: 0, ..qp }.with_flags(blk.qkv.b.is_some(), Act::None, Residual::None), &a.normed, &blk.qkv.w, blk.qkv.b.as_ref(), &a.qkv_cache[j]);
        if block.own_value {
            // Its own value row: cache columns [2 inner, 3 inner) of position 0.
            let mut vp = RowsParams::new(b, inner);
            vp.lda = (3 * inner) as u32;
            vp.a_col = (2 * inner) as u32;
            vp.amap = RowMap::affine(frames, 0);
            vp.omap = RowMap::affine(block.queries, 0);
            pb.rows_qkv(vp, &a.qkv_cache[j], &a.attention);
        }
        if block.attended() > 0 {
            let own = usize::from(block.own_value);
            let mut ap = AttnParams::packed(b, frames, c.heads, c.dim_head).causal();
            ap.tq = block.attended() as u32;
            ap.q_off = (block.query_first + own) as u32;
            ap.o_skip = own as u32;
            ap.tk = step.window() as u32;
            pb.attention(ap, &a.qkv_cache[j], None, &a.attention);
        }
        let (query_rows, xmap, mmap) = if block.tail { (b, RowMap::affine(computed, computed - 1), RowMap::affine(h, first_latent + computed - 1)) } else { (rows, RowMap::IDENTITY, all_mods) };
        let op = gated(&blk.out, query_rows, xmap, mmap, d, 2);
        gemm(pb, &blk.out, op, Act::None, Residual::Gated, &a.attention, Some(&a.modulations[j]), &a.residual);
        // MLP (on the last token only in the last block)
        let mut np = NormParams::new(query_rows, d, MODULATION_LN_EPS).modulate(6 * d, 3 * d, 4 * d, mmap).then_affine(blk.mlp_norm.eps);
        np.xmap = xmap;
        pb.norm(np, &a.residual, None, Some(&a.modulations[j]), Some(&blk.mlp_norm.gb), &a.normed);
        gemm(pb, &blk.fc1, gp(&blk.fc1, query_rows), Act::Gelu, Residual::None, &a.normed, None, &a.mlp_hidden);
        let f2 = gated(&blk.fc2, query_rows, xmap, mmap, d, 5);
        gemm(pb, &blk.fc2, f2, Act::None, Residual::Gated, &a.mlp_hidden, Some(&a.modulations[j]), &a.residual);
    }

    /// The final norm and the head on the step's last token, appended as z_{t+1}.
    fn head(&self, pb: &mut ProgramBuilder, step: &Step, chunk: Chunk) {
        let (a, p, head, h, b) = (self.arena, self.p, self.head, self.horizon, chunk.rows);
        let mut np = NormParams::new(b, p.cfg.dim, p.norm.eps).affine();
        np.xmap = RowMap::affine(step.count, step.count - 1);
        pb.norm(np, &a.residual, Some(&p.norm.gb), None, None, &a.final_norm);
        gemm(pb, &head.fc1, gp(&head.fc1, b), Act::Gelu, Residual::None, &a.final_norm, None, &a.head_hidden);
        let mut hp = gp(&head.fc2, b);
        hp.omap = RowMap::affine(h + 1, step.t + 1);
        gemm(pb, &head.fc2, hp, Act::None, Residual::None, &a.head_hidden, None, &a.latents);
    }

    /// The chunk's costs, final latents or waypoints into the call's output.
    fn output(&self, pb: &mut ProgramBuilder, output: Output, chunk: Chunk) {
        let (a, io, h, d, b, first) = (self.arena, self.io, self.horizon, self.p.cfg.dim, chunk.rows, chunk.first);
        pb.stage(format!("{}.output", self.stage));
        match output {
            Output::Costs => {
                let mut cp = CostParams::new(b, d, RowMap::affine(h + 1, h), RowMap::broadcast(self.per_env, first));
                cp.o_off = first as u32;
                pb.cost(cp, &a.latents, io.goal, io.out);
            }
            Output::Finals | Output::Waypoints => {
                // The last latent of each row, or its h predicted ones, gathered then copied out.
                let (steps, amap) = if output == Output::Finals { (1, RowMap::affine(h + 1, h)) } else { (h, RowMap::grouped(h, h + 1, 1)) };
                let mut rp = RowsParams::new(b * steps, d);
                rp.amap = amap;
                pb.rows(rp, &a.latents, None, &a.chunk_out);
                pb.copy(&a.chunk_out, 0, io.out, (first * steps * d * 4) as u64, (b * steps * d * 4) as u64);
            }
        }
    }
}
