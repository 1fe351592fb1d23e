//! Predictor rollouts as programs: conditions and AdaLN modulations once per (candidate,
//! step), then H autoregressive steps with the exact savings of docs/models.md 1.5 (keys and
//! values reused while the window fills; last block's tail and the head on the last token
//! only). A batch larger than the arena is split into chunks, all recorded into one program.
use super::kernels::*;
use super::program::{Program, ProgramBuilder};
use super::weights::{GLinear, GPredictor, GProj};
use super::GpuContext;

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
    mods: Vec<wgpu::Buffer>,
    lat: wgpu::Buffer,
    x: wgpu::Buffer,
    hb: wgpu::Buffer,
    cache: Vec<wgpu::Buffer>,
    att: wgpu::Buffer,
    mh: wgpu::Buffer,
    hl: wgpu::Buffer,
    ph: wgpu::Buffer,
    outc: wgpu::Buffer,
}

/// Floats per candidate of each arena buffer (the binding limit applies to the largest).
pub struct RowSizes {
    pub per_buffer: Vec<usize>,
}

pub fn row_sizes(p: &GPredictor, head: &GProj, cond_hidden: (usize, usize), h: usize) -> RowSizes {
    let c = &p.cfg;
    let (d, f, inner) = (c.dim, c.num_frames, c.inner());
    let mut v = vec![
        h * cond_hidden.0,
        h * cond_hidden.1,
        h * d,
        h * d,
        (h + 1) * d,
        f * d,
        f * d,
        f * inner,
        f * c.mlp_dim,
        d,
        head.fc1.dout,
        h * d,
    ];
    v.extend(std::iter::repeat_n(h * 6 * d, c.depth));
    v.extend(std::iter::repeat_n(f * 3 * inner, c.depth));
    RowSizes { per_buffer: v }
}

impl RolloutArena {
    pub fn new(ctx: &GpuContext, p: &GPredictor, head: &GProj, cond_hidden: (usize, usize), cap_b: usize, cap_h: usize) -> Self {
        let c = &p.cfg;
        let (d, f, inner) = (c.dim, c.num_frames, c.inner());
        let (b, h) = (cap_b, cap_h);
        let buf = |label: &str, floats: usize| ctx.buffer(label, (floats * 4) as u64);
        RolloutArena {
            cap_b,
            cap_h,
            e1: buf("cond hidden 1", b * h * cond_hidden.0),
            e2: buf("cond hidden 2", b * h * cond_hidden.1),
            conds: buf("conditions", b * h * d),
            sc: buf("silu conditions", b * h * d),
            mods: (0..c.depth).map(|_| buf("modulations", b * h * 6 * d)).collect(),
            lat: buf("latents", b * (h + 1) * d),
            x: buf("residual", b * f * d),
            hb: buf("normed", b * f * d),
            cache: (0..c.depth).map(|_| buf("qkv cache", b * f * 3 * inner)).collect(),
            att: buf("attention", b * f * inner),
            mh: buf("mlp hidden", b * f * c.mlp_dim),
            hl: buf("final norm", b * d),
            ph: buf("head hidden", b * head.fc1.dout),
            outc: buf("chunk out", b * h * d),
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
/// rows (the arena is sized by the caller for this call's chunk).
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
    h: usize,
    width: usize,
    output: Output,
    stage: &str,
) -> Program {
    let c = &p.cfg;
    let (d, f, depth) = (c.dim, c.num_frames, c.depth);
    let total = envs * per_env;
    let mut pb = ProgramBuilder::new(ctx);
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

        for t in 0..h {
            pb.stage(format!("{stage}.step{t}"));
            let s = (t + 1).saturating_sub(f);
            // While the window fills only the newest token is new; its predecessors' keys and
            // values sit in the cache at their positions. Once it slides, all are recomputed.
            let (p0, nn) = if s == 0 { (t, 1) } else { (0, f) };
            let rows = b * nn;
            let a0 = s + p0; // latent/action index of the first computed token
            let mut wp = RowsParams::new(rows, d).add_b(RowMap::grouped(nn, 0, p0), d);
            wp.amap = RowMap::grouped(nn, h + 1, a0);
            pb.rows(wp, &a.lat, Some(&p.pos), &a.x);
            let all_mods = RowMap::grouped(nn, h, a0);
            let last_mod = RowMap::affine(h, a0 + nn - 1);
            let last_x = RowMap::affine(nn, nn - 1);
            for (j, blk) in p.blocks.iter().enumerate() {
                let tail = j + 1 == depth;
                // attention
                let np = NormParams::new(rows, d, 1e-6).modulate(6 * d, 0, d, all_mods).then_affine(blk.attn_norm.eps);
                pb.norm(np, &a.x, None, Some(&a.mods[j]), Some(&blk.attn_norm.gb), &a.hb);
                let mut qp = gp(&blk.qkv, rows);
                qp.omap = RowMap::grouped(nn, f, p0);
                gemm(&mut pb, &blk.qkv, qp, Act::None, Residual::None, &a.hb, None, &a.cache[j]);
                let nq = if tail { 1 } else { nn };
                let mut ap = AttnParams::packed(b, f, c.heads, c.dim_head).causal();
                ap.tq = nq as u32;
                ap.q_off = (p0 + nn - nq) as u32;
                ap.tk = (p0 + nn) as u32;
                pb.attention(ap, &a.cache[j], None, &a.att);
                let (qrows, xmap, mmap) = if tail { (b, last_x, last_mod) } else { (rows, RowMap::IDENTITY, all_mods) };
                let mut op = gp(&blk.out, qrows);
                op.omap = xmap;
                op.gmap = mmap;
                op.ldg = (6 * d) as u32;
                op.g_col = (2 * d) as u32;
                gemm(&mut pb, &blk.out, op, Act::None, Residual::Gated, &a.att, Some(&a.mods[j]), &a.x);
                // MLP (on the last token only in the last block)
                let mut np = NormParams::new(qrows, d, 1e-6).modulate(6 * d, 3 * d, 4 * d, mmap).then_affine(blk.mlp_norm.eps);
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
