//! `ARPredictor` (AdaLN-zero transformer) and its autoregressive rollout (docs/models.md 1.4,
//! 1.5, 2.2). The rollout works on a block of candidates at once, single-threaded; callers
//! parallelise over blocks.
use super::config::PredictorConfig;
use super::constants::{MODULATION_LN_EPS, PREDICTOR_LN_EPS};
use super::ops::{attention, gelu_in_place, prefetch, silu, LayerNorm, Linear};
use super::params::Params;
use super::proj::ProjMlp;
use super::schedule::Schedule;
pub use super::schedule::Savings;

#[derive(Clone, Debug)]
pub struct Block {
    pub ada: Linear,
    pub attn_norm: LayerNorm,
    pub qkv: Linear,
    pub out: Linear,
    pub mlp_norm: LayerNorm,
    pub fc1: Linear,
    pub fc2: Linear,
}

#[derive(Clone, Debug)]
pub struct Predictor {
    pub cfg: PredictorConfig,
    /// `[num_frames, D]`.
    pub pos: Vec<f32>,
    pub blocks: Vec<Block>,
    pub norm: LayerNorm,
    /// The affine-free LayerNorm (`MODULATION_LN_EPS`) under every modulation.
    pub ln0: LayerNorm,
}

impl Predictor {
    pub fn load(p: &Params, cfg: &PredictorConfig) -> Self {
        let blocks = (0..cfg.depth)
            .map(|j| {
                let b = p.sub(&format!("transformer.layers.{j}"));
                Block {
                    ada: b.linear("adaLN_modulation.1"),
                    attn_norm: b.layernorm("attn.norm", PREDICTOR_LN_EPS),
                    qkv: b.linear("attn.to_qkv"),
                    out: b.linear("attn.to_out.0"),
                    mlp_norm: b.layernorm("mlp.net.0", PREDICTOR_LN_EPS),
                    fc1: b.linear("mlp.net.1"),
                    fc2: b.linear("mlp.net.4"),
                }
            })
            .collect();
        Predictor {
            cfg: cfg.clone(),
            pos: p.t("pos_embedding").data.clone(),
            blocks,
            norm: p.layernorm("transformer.norm", PREDICTOR_LN_EPS),
            ln0: LayerNorm::plain(cfg.dim, MODULATION_LN_EPS),
        }
    }

    /// Autoregressive rollout of `b` candidates: from `z0 [b, D]` with per-step conditions
    /// `conds [b, h, D]`, step t runs the window of the last <= num_frames latents of
    /// [z0, z1^, ..., zt^] (positions restarting at 0, condition of latent a = conds[a]),
    /// applies `head` to the last output token and appends it. Returns `[b, h, D]`.
    /// `scratch` holds the buffers between calls (fresh ones of ~100 MB per call cost
    /// page faults and clearing comparable to the attention); its contents do not matter.
    #[allow(clippy::too_many_arguments)]
    pub fn rollout(&self, z0: &[f32], conds: &[f32], b: usize, h: usize, head: &ProjMlp, sv: Savings, scratch: &mut Scratch) -> Vec<f32> {
        let d = self.cfg.dim;
        let f = self.cfg.num_frames;
        let depth = self.blocks.len();
        let inner = self.cfg.inner();
        let q3 = 3 * inner;
        let d6 = 6 * d;
        let (heads, dh) = (self.cfg.heads, self.cfg.dim_head);
        let Scratch { lat, mods, cache, ws, cbuf, mtmp, silu: sbuf } = scratch;
        // Latents z0..zh per candidate.
        grow(lat, b * (h + 1) * d);
        for i in 0..b {
            lat[i * (h + 1) * d..i * (h + 1) * d + d].copy_from_slice(&z0[i * d..(i + 1) * d]);
        }
        mods.resize_with(depth, Vec::new);
        if sv.cache_modulation {
            grow(sbuf, b * h * d);
            for (o, c) in sbuf.iter_mut().zip(&conds[..b * h * d]) {
                *o = silu(*c);
            }
            for (j, m) in mods.iter_mut().enumerate() {
                grow(m, b * h * d6);
                self.blocks[j].ada.forward(&sbuf[..b * h * d], b * h, &mut m[..b * h * d6]);
            }
        }
        // Per-block qkv rows of the tokens in the current window: [b, f, 3*inner]. Every key,
        // value and needed query is written before it is read (a skipped query is never read),
        // so stale contents from an earlier call are harmless.
        cache.resize_with(depth, Vec::new);
        for c in cache.iter_mut() {
            grow(c, b * f * q3);
        }
        ws.ensure(b * f, d, inner, self.cfg.mlp_dim);
        // Per-window modulations when they are not cached per action token.
        if !sv.cache_modulation {
            grow(cbuf, b * f * d);
            grow(mtmp, b * f * d6);
        }
        let mut out = vec![0.0f32; b * h * d];
        let sched = Schedule::of(&self.cfg, h, sv);
        for step in sched.steps() {
            let (t, p0, nn) = (step.t, step.first, step.count);
            let rows = b * nn;
            // Computed row r = i*nn + k is latent step.latent(k) of candidate i.
            let latent = move |r: usize| (r / nn) * h + step.latent(r % nn);
            for r in 0..rows {
                let a = latent(r);
                let src = &lat[(a + r / nn) * d..(a + r / nn + 1) * d];
                let pos = &self.pos[(p0 + r % nn) * d..(p0 + r % nn + 1) * d];
                let dst = &mut ws.x[r * d..(r + 1) * d];
                for c in 0..d {
                    dst[c] = src[c] + pos[c];
                }
            }
            let mut held = nn; // rows per candidate currently in ws.x
            for (j, blk) in self.blocks.iter().enumerate() {
                // Modulation rows of the computed tokens, as (buffer, row index of computed row).
                let (mbuf, mrow): (&[f32], &(dyn Fn(usize) -> usize + Sync)) = if sv.cache_modulation {
                    (&mods[j][..], &latent)
                } else {
                    for r in 0..rows {
                        let a = latent(r);
                        for (o, c) in cbuf[r * d..(r + 1) * d].iter_mut().zip(&conds[a * d..(a + 1) * d]) {
                            *o = silu(*c);
                        }
                    }
                    blk.ada.forward(&cbuf[..rows * d], rows, &mut mtmp[..rows * d6]);
                    (&mtmp[..], &|r| r)
                };
                let block_step = sched.block(&step, j);
                let tail = block_step.tail;
                // --- attention ---
                modulate(&self.ln0, &ws.x[..rows * d], mbuf, mrow, 0, 1, d, &mut ws.h[..rows * d]);
                blk.attn_norm.in_place(&mut ws.h[..rows * d]);
                // qkv of computed token k: rows i*nn + k of ws.h into cache row i*f + p0 + k,
                // one strided GEMM per k (the rows that need no query skip its columns).
                let c = &mut cache[j];
                for k in 0..nn {
                    let col0 = if block_step.needs_query(p0 + k) { 0 } else { inner };
                    blk.qkv.forward_cols(&ws.h[k * d..rows * d], b, nn * d, &mut c[(p0 + k) * q3..], f * q3, col0);
                }
                let (nq, qpos) = (block_step.queries, block_step.query_first);
                // The first query's output is its own value row when the schedule says so.
                let own = usize::from(block_step.own_value);
                let c = &*c;
                ws.att[..b * nq * inner].chunks_mut(nq * inner).enumerate().for_each(|(i, att)| {
                    // The qkv rows of a block's candidates outgrow L2 and are read in short
                    // runs the hardware prefetcher does not pick up: fetch the next
                    // candidate's while this one is computed (attention was latency-bound).
                    if i + 1 < b {
                        prefetch(&c[(i + 1) * f * q3..((i + 1) * f + p0 + nn) * q3]);
                    }
                    let cb = &c[i * f * q3..(i * f + p0 + nn) * q3];
                    if own == 1 {
                        att[..inner].copy_from_slice(&cb[2 * inner..3 * inner]);
                    }
                    if nq > own {
                        let qp = qpos + own;
                        attention(&cb[qp * q3..], q3, &cb[inner..], &cb[2 * inner..], q3, nq - own, p0 + nn, heads, dh, Some(qp), None, &mut att[own * inner..]);
                    }
                });
                let qrows = b * nq;
                blk.out.forward(&ws.att[..qrows * inner], qrows, &mut ws.ao[..qrows * d]);
                if tail {
                    // Keep only the last token of every candidate from here on.
                    for i in 0..b {
                        ws.x.copy_within(((i + 1) * nn - 1) * d..(i + 1) * nn * d, i * d);
                    }
                    held = 1;
                    let last = |i: usize| mrow(i * nn + nn - 1);
                    gated_add(&mut ws.x[..qrows * d], &ws.ao[..qrows * d], mbuf, &last, 2, d);
                    mlp(blk, &self.ln0, ws, qrows, mbuf, &last, d);
                } else {
                    gated_add(&mut ws.x[..rows * d], &ws.ao[..rows * d], mbuf, mrow, 2, d);
                    mlp(blk, &self.ln0, ws, rows, mbuf, mrow, d);
                }
            }
            for i in 0..b {
                let r = (i + 1) * held - 1;
                self.norm.row(&ws.x[r * d..(r + 1) * d], &mut ws.h[i * d..(i + 1) * d]);
            }
            let z = head.forward(&ws.h[..b * d], b);
            for i in 0..b {
                let zi = &z[i * d..(i + 1) * d];
                lat[(i * (h + 1) + t + 1) * d..(i * (h + 1) + t + 2) * d].copy_from_slice(zi);
                out[(i * h + t) * d..(i * h + t + 1) * d].copy_from_slice(zi);
            }
        }
        out
    }
}

/// Buffers of rollouts, kept between calls by the caller (one per concurrent rollout).
#[derive(Default)]
pub struct Scratch {
    lat: Vec<f32>,
    mods: Vec<Vec<f32>>,
    cache: Vec<Vec<f32>>,
    ws: Workspace,
    cbuf: Vec<f32>,
    mtmp: Vec<f32>,
    silu: Vec<f32>,
}

/// Grows `v` to at least `n` floats (never shrinks: the next call is likely the same size).
fn grow(v: &mut Vec<f32>, n: usize) {
    if v.len() < n {
        v.resize(n, 0.0);
    }
}

/// Buffers of one rollout step, sized for its largest step and reused by every step and block.
#[derive(Default)]
struct Workspace {
    x: Vec<f32>,
    h: Vec<f32>,
    att: Vec<f32>,
    ao: Vec<f32>,
    h1: Vec<f32>,
}

impl Workspace {
    fn ensure(&mut self, rows: usize, d: usize, inner: usize, mlp: usize) {
        grow(&mut self.x, rows * d);
        grow(&mut self.h, rows * d);
        grow(&mut self.att, rows * inner);
        grow(&mut self.ao, rows * d);
        grow(&mut self.h1, rows.min(mlp_chunk_rows(mlp)) * mlp);
    }
}

multiversion! {
    /// `out = LN0(x) * (1 + scale) + shift`, shift/scale in chunks of modulation row `mrow(r)`.
    #[allow(clippy::too_many_arguments)]
    fn modulate(ln0: &LayerNorm, x: &[f32], m: &[f32], mrow: &(dyn Fn(usize) -> usize + Sync), shift: usize, scale: usize, d: usize, out: &mut [f32]) {
        x.chunks_exact(d).zip(out.chunks_exact_mut(d)).enumerate().for_each(|(r, (xr, or))| {
            ln0.row(xr, or);
            let mr = &m[mrow(r) * 6 * d..(mrow(r) + 1) * 6 * d];
            let (sh, sc) = (&mr[shift * d..(shift + 1) * d], &mr[scale * d..(scale + 1) * d]);
            for c in 0..d {
                or[c] = or[c] * (1.0 + sc[c]) + sh[c];
            }
        });
    }
}

multiversion! {
    /// `x += gate * y` with the gate in chunk `gi` of modulation row `mrow(r)`.
    fn gated_add(x: &mut [f32], y: &[f32], m: &[f32], mrow: &(dyn Fn(usize) -> usize + Sync), gi: usize, d: usize) {
        x.chunks_exact_mut(d).zip(y.chunks_exact(d)).enumerate().for_each(|(r, (xr, yr))| {
            let g = &m[mrow(r) * 6 * d + gi * d..mrow(r) * 6 * d + (gi + 1) * d];
            for c in 0..d {
                xr[c] += g[c] * yr[c];
            }
        });
    }
}

/// Rows of an MLP chunk: about 1 MB of hidden activations (half a core's L2, leaving room
/// for fc2's 256 KB weight panel), a multiple of the GEMM microkernel's rows.
fn mlp_chunk_rows(hid: usize) -> usize {
    let mr = crate::model::gemm::MR;
    ((1 << 20) / (4 * hid.max(1)) / mr * mr).max(mr)
}

fn mlp(blk: &Block, ln0: &LayerNorm, ws: &mut Workspace, rows: usize, m: &[f32], mrow: &(dyn Fn(usize) -> usize + Sync), d: usize) {
    modulate(ln0, &ws.x[..rows * d], m, mrow, 3, 4, d, &mut ws.h[..rows * d]);
    blk.mlp_norm.in_place(&mut ws.h[..rows * d]);
    // Row chunks whose hidden activations (chunk x MLP width) stay in L2 from fc1 through
    // GELU into fc2, instead of streaming the whole block's hidden layer through L3 three times.
    let hid = blk.fc1.dout;
    let chunk = mlp_chunk_rows(hid);
    for c0 in (0..rows).step_by(chunk) {
        let n = chunk.min(rows - c0);
        blk.fc1.forward(&ws.h[c0 * d..(c0 + n) * d], n, &mut ws.h1[..n * hid]);
        gelu_in_place(&mut ws.h1[..n * hid]);
        blk.fc2.forward(&ws.h1[..n * hid], n, &mut ws.ao[c0 * d..(c0 + n) * d]);
    }
    gated_add(&mut ws.x[..rows * d], &ws.ao[..rows * d], m, mrow, 5, d);
}
