//! Predictor rollouts as programs: conditions and AdaLN modulations once per (candidate,
//! step), then the steps of the rollout schedule (`model::schedule`: which tokens each step
//! computes, which need queries, which take their own value row). A batch larger than the
//! arena is split into chunks, all recorded into one program.
use super::kernels::*;
use super::program::{Program, ProgramBuilder};
use super::weights::{GLinear, GPredictor, GProj};
use super::GpuContext;
use crate::model::constants::MODULATION_LN_EPS;
use crate::model::schedule::Schedule;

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
    pub cap_b: usize,
    pub cap_h: usize,
    e1: wgpu::Buffer,
    e2: wgpu::Buffer,
    conds: wgpu::Buffer,
    sc: wgpu::Buffer,
    lat: wgpu::Buffer,
    x: wgpu::Buffer,
    hb: wgpu::Buffer,
    att: wgpu::Buffer,
    mh: wgpu::Buffer,
    hl: wgpu::Buffer,
    ph: wgpu::Buffer,
    outc: wgpu::Buffer,
    mods: Vec<wgpu::Buffer>,
    cache: Vec<wgpu::Buffer>,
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
    pub fn new(ctx: &GpuContext, p: &GPredictor, head: &GProj, cond_hidden: (usize, usize), cap_b: usize, cap_h: usize) -> Self {
        let depth = p.cfg.depth;
        let mut bufs = layout(p, head, cond_hidden, cap_h).into_iter().map(|(label, floats)| ctx.buffer(label, (floats * cap_b * 4) as u64));
        let mut next = || bufs.next().expect("the layout lists every arena buffer");
        // Fields are initialised in the order written, which is the layout's order.
        RolloutArena {
            cap_b,
            cap_h,
            e1: next(),
            e2: next(),
            conds: next(),
            sc: next(),
            lat: next(),
            x: next(),
            hb: next(),
            att: next(),
            mh: next(),
            hl: next(),
            ph: next(),
            outc: next(),
            mods: (0..depth).map(|_| next()).collect(),
            cache: (0..depth).map(|_| next()).collect(),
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

/// GEMM params for `rows` rows through `l`, contiguous.
fn gp(l: &GLinear, rows: usize) -> GemmParams {
    GemmParams::new(rows, l.dout, l.din)
}

/// Records the rollout of candidates `[envs * per_env, h, width]` in chunks of `arena.cap_b`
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
    let c = &p.cfg;
    let (d, f, inner, h) = (c.dim, c.num_frames, c.inner(), sched.horizon);
    debug_assert_eq!((sched.frames, sched.depth), (f, c.depth), "a schedule of this predictor");
    // Modulations are always made once per (candidate, condition) here: the same numbers as
    // once per window, without keeping a per-window copy.
    debug_assert!(sched.savings.cache_modulation);
    let total = envs * per_env;
    let mut pb = ProgramBuilder::with_operands(ctx, p.elem);
    let a = arena;
    let mut c0 = 0;
    while c0 < total {
        let b = a.cap_b.min(total - c0);
        // --- conditions and modulations, once per (candidate, step) ---
        pb.stage(format!("{stage}.conditions"));
        let rows = b * h;
        let mut first = GemmParams::new(rows, 0, width);
        first.xmap = RowMap::affine(1, c0 * h);
        match cond {
            Conditioner::Embedder(e) => {
                let p0 = GemmParams { n: e[0].dout as u32, ldo: e[0].dout as u32, ..first };
                gemm(&mut pb, &e[0], p0, Act::None, Residual::None, io.cands, None, &a.e1);
                gemm(&mut pb, &e[1], gp(&e[1], rows), Act::Silu, Residual::None, &a.e1, None, &a.e2);
                gemm(&mut pb, &e[2], gp(&e[2], rows), Act::None, Residual::None, &a.e2, None, &a.conds);
            }
            Conditioner::Macro(m) => {
                let p0 = GemmParams { n: m.dout as u32, ldo: m.dout as u32, ..first };
                gemm(&mut pb, m, p0, Act::None, Residual::None, io.cands, None, &a.conds);
            }
        }
        pb.rows(RowsParams::new(rows, d).act(Act::Silu), &a.conds, None, &a.sc);
        for (j, blk) in p.blocks.iter().enumerate() {
            gemm(&mut pb, &blk.ada, gp(&blk.ada, rows), Act::None, Residual::None, &a.sc, None, &a.mods[j]);
        }
        // z0 of every candidate: the context latent of its env.
        let mut zp = RowsParams::new(b, d);
        zp.amap = RowMap::broadcast(per_env, c0);
        zp.omap = RowMap::affine(h + 1, 0);
        pb.rows(zp, io.ctx, None, &a.lat);

        for step in sched.steps() {
            let t = step.t;
            pb.stage(format!("{stage}.step{t}"));
            // Computed tokens of this step (the cache holds the other positions' keys and
            // values, written by earlier steps at their window positions).
            let (p0, nn) = (step.first, step.count);
            let rows = b * nn;
            let a0 = step.latent(0); // latent/condition index of the first computed token
            let mut wp = RowsParams::new(rows, d).add_b(RowMap::grouped(nn, 0, p0), d);
            wp.amap = RowMap::grouped(nn, h + 1, a0);
            pb.rows(wp, &a.lat, Some(&p.pos), &a.x);
            let all_mods = RowMap::grouped(nn, h, a0);
            let last_mod = RowMap::affine(h, a0 + nn - 1);
            let last_x = RowMap::affine(nn, nn - 1);
            for (j, blk) in p.blocks.iter().enumerate() {
                let step_block = sched.block(&step, j);
                // attention
                let np = NormParams::new(rows, d, MODULATION_LN_EPS).modulate(6 * d, 0, d, all_mods).then_affine(blk.attn_norm.eps);
                pb.norm(np, &a.x, None, Some(&a.mods[j]), Some(&blk.attn_norm.gb), &a.hb);
                let mut qp = gp(&blk.qkv, rows);
                qp.omap = RowMap::grouped(nn, f, p0);
                pb.gemm_qkv(GemmParams { flags: 0, ..qp }.with_flags(blk.qkv.b.is_some(), Act::None, Residual::None), &a.hb, &blk.qkv.w, blk.qkv.b.as_ref(), &a.cache[j]);
                let nq = step_block.queries;
                if step_block.own_value {
                    // Its own value row: cache columns [2 inner, 3 inner) of position 0.
                    let mut vp = RowsParams::new(b, inner);
                    vp.lda = (3 * inner) as u32;
                    vp.a_col = (2 * inner) as u32;
                    vp.amap = RowMap::affine(f, 0);
                    vp.omap = RowMap::affine(nq, 0);
                    pb.rows_qkv(vp, &a.cache[j], &a.att);
                }
                if step_block.attended() > 0 {
                    let own = usize::from(step_block.own_value);
                    let mut ap = AttnParams::packed(b, f, c.heads, c.dim_head).causal();
                    ap.tq = step_block.attended() as u32;
                    ap.q_off = (step_block.query_first + own) as u32;
                    ap.o_skip = own as u32;
                    ap.tk = step.window() as u32;
                    pb.attention(ap, &a.cache[j], None, &a.att);
                }
                let (qrows, xmap, mmap) = if step_block.tail { (b, last_x, last_mod) } else { (rows, RowMap::IDENTITY, all_mods) };
                let mut op = gp(&blk.out, qrows);
                op.omap = xmap;
                op.gmap = mmap;
                op.ldg = (6 * d) as u32;
                op.g_col = (2 * d) as u32;
                gemm(&mut pb, &blk.out, op, Act::None, Residual::Gated, &a.att, Some(&a.mods[j]), &a.x);
                // MLP (on the last token only in the last block)
                let mut np = NormParams::new(qrows, d, MODULATION_LN_EPS).modulate(6 * d, 3 * d, 4 * d, mmap).then_affine(blk.mlp_norm.eps);
                np.xmap = xmap;
                pb.norm(np, &a.x, None, Some(&a.mods[j]), Some(&blk.mlp_norm.gb), &a.hb);
                gemm(&mut pb, &blk.fc1, gp(&blk.fc1, qrows), Act::Gelu, Residual::None, &a.hb, None, &a.mh);
                let mut f2 = gp(&blk.fc2, qrows);
                f2.omap = xmap;
                f2.gmap = mmap;
                f2.ldg = (6 * d) as u32;
                f2.g_col = (5 * d) as u32;
                gemm(&mut pb, &blk.fc2, f2, Act::None, Residual::Gated, &a.mh, Some(&a.mods[j]), &a.x);
            }
            // final norm and head on the last token, appended as z_{t+1}
            let mut np = NormParams::new(b, d, p.norm.eps).affine();
            np.xmap = last_x;
            pb.norm(np, &a.x, Some(&p.norm.gb), None, None, &a.hl);
            gemm(&mut pb, &head.fc1, gp(&head.fc1, b), Act::Gelu, Residual::None, &a.hl, None, &a.ph);
            let mut hp = gp(&head.fc2, b);
            hp.omap = RowMap::affine(h + 1, t + 1);
            gemm(&mut pb, &head.fc2, hp, Act::None, Residual::None, &a.ph, None, &a.lat);
        }
        pb.stage(format!("{stage}.output"));
        match output {
            Output::Costs => {
                let mut cp = CostParams::new(b, d, RowMap::affine(h + 1, h), RowMap::broadcast(per_env, c0));
                cp.o_off = c0 as u32;
                pb.cost(cp, &a.lat, io.goal, io.out);
            }
            Output::Finals => {
                let mut rp = RowsParams::new(b, d);
                rp.amap = RowMap::affine(h + 1, h);
                pb.rows(rp, &a.lat, None, &a.outc);
                pb.copy(&a.outc, 0, io.out, (c0 * d * 4) as u64, (b * d * 4) as u64);
            }
            Output::Waypoints => {
                let mut rp = RowsParams::new(b * h, d);
                rp.amap = RowMap::grouped(h, h + 1, 1);
                pb.rows(rp, &a.lat, None, &a.outc);
                pb.copy(&a.outc, 0, io.out, (c0 * h * d * 4) as u64, (b * h * d * 4) as u64);
            }
        }
        c0 += b;
    }
    pb.finish()
}
