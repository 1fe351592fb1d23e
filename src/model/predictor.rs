//! `ARPredictor` (AdaLN-zero transformer) and its autoregressive rollout (spec/models.md 1.4,
//! 1.5, 2.2). The rollout works on a block of candidates at once, single-threaded; callers
//! parallelise over blocks.
use super::config::PredictorConfig;
use super::ops::{attention, gelu_in_place, silu, LayerNorm, Linear};
use super::params::Params;
use super::proj::ProjMlp;

/// The exact savings of spec/models.md 1.5. Each can be switched off to show it changes no
/// number (tests compare all-on with all-off).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Savings {
    /// While the window fills, reuse earlier tokens' keys/values instead of recomputing them.
    pub reuse_kv: bool,
    /// Only the last token goes through the last block's attention output, MLP and the head.
    pub last_token_tail: bool,
    /// adaLN modulations once per (candidate, action token), not once per window.
    pub cache_modulation: bool,
}

impl Savings {
    pub const ALL: Savings = Savings { reuse_kv: true, last_token_tail: true, cache_modulation: true };
    pub const NONE: Savings = Savings { reuse_kv: false, last_token_tail: false, cache_modulation: false };
}

impl Default for Savings {
    fn default() -> Self {
        Savings::ALL
    }
}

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
    /// The affine-free LayerNorm (eps 1e-6) under every modulation.
    pub ln0: LayerNorm,
}

impl Predictor {
    pub fn load(p: &Params, cfg: &PredictorConfig) -> Self {
        let blocks = (0..cfg.depth)
            .map(|j| {
                let b = p.sub(&format!("transformer.layers.{j}"));
                Block {
                    ada: b.linear("adaLN_modulation.1"),
                    attn_norm: b.layernorm("attn.norm", 1e-5),
                    qkv: b.linear("attn.to_qkv"),
                    out: b.linear("attn.to_out.0"),
                    mlp_norm: b.layernorm("mlp.net.0", 1e-5),
                    fc1: b.linear("mlp.net.1"),
                    fc2: b.linear("mlp.net.4"),
                }
            })
            .collect();
        Predictor {
            cfg: cfg.clone(),
            pos: p.t("pos_embedding").data.clone(),
            blocks,
            norm: p.layernorm("transformer.norm", 1e-5),
            ln0: LayerNorm::plain(cfg.dim, 1e-6),
        }
    }

    /// adaLN modulations `[rows, 6D]` of conditions `[rows, D]` for block `j`.
    fn modulation(&self, j: usize, conds: &[f32], rows: usize) -> Vec<f32> {
        let s: Vec<f32> = conds.iter().map(|v| silu(*v)).collect();
        self.blocks[j].ada.apply(&s, rows)
    }

    /// Autoregressive rollout of `b` candidates: from `z0 [b, D]` with per-step conditions
    /// `conds [b, h, D]`, step t runs the window of the last <= num_frames latents of
    /// [z0, z1^, ..., zt^] (positions restarting at 0, condition of latent a = conds[a]),
    /// applies `head` to the last output token and appends it. Returns `[b, h, D]`.
    pub fn rollout(&self, z0: &[f32], conds: &[f32], b: usize, h: usize, head: &ProjMlp, sv: Savings) -> Vec<f32> {
        let d = self.cfg.dim;
        let f = self.cfg.num_frames;
        let depth = self.blocks.len();
        let inner = self.cfg.inner();
        let q3 = 3 * inner;
        // Latents z0..zh per candidate.
        let mut lat = vec![0.0f32; b * (h + 1) * d];
        for i in 0..b {
            lat[i * (h + 1) * d..i * (h + 1) * d + d].copy_from_slice(&z0[i * d..(i + 1) * d]);
        }
        let mods: Vec<Vec<f32>> = if sv.cache_modulation {
            (0..depth).map(|j| self.modulation(j, conds, b * h)).collect()
        } else {
            Vec::new()
        };
        // Per-block qkv rows of the tokens in the current window: [b, f, 3*inner].
        let mut cache: Vec<Vec<f32>> = vec![vec![0.0; b * f * q3]; depth];
        let mut out = vec![0.0f32; b * h * d];
        for t in 0..h {
            let s = (t + 1).saturating_sub(f);
            let wlen = t + 1 - s;
            // Positions of the tokens computed at this step: only the newest while the window
            // fills (its predecessors are cached and unchanged), else the whole window.
            let p0 = if sv.reuse_kv && s == 0 { t } else { 0 };
            let nn = wlen - p0;
            let mut x = vec![0.0f32; b * nn * d];
            for i in 0..b {
                for k in 0..nn {
                    let a = s + p0 + k;
                    let src = &lat[(i * (h + 1) + a) * d..(i * (h + 1) + a + 1) * d];
                    let pos = &self.pos[(p0 + k) * d..(p0 + k + 1) * d];
                    let dst = &mut x[(i * nn + k) * d..(i * nn + k + 1) * d];
                    for c in 0..d {
                        dst[c] = src[c] + pos[c];
                    }
                }
            }
            // Modulation rows of the computed tokens: [b*nn, 6D] per block.
            let gather = |m: &[f32]| -> Vec<f32> {
                let mut g = vec![0.0f32; b * nn * 6 * d];
                for i in 0..b {
                    for k in 0..nn {
                        let a = s + p0 + k;
                        g[(i * nn + k) * 6 * d..(i * nn + k + 1) * 6 * d].copy_from_slice(&m[(i * h + a) * 6 * d..(i * h + a + 1) * 6 * d]);
                    }
                }
                g
            };
            let mut rows_q = nn; // rows per candidate currently held in x
            for (j, blk) in self.blocks.iter().enumerate() {
                let m = if sv.cache_modulation {
                    gather(&mods[j])
                } else {
                    let mut c = vec![0.0f32; b * nn * d];
                    for i in 0..b {
                        for k in 0..nn {
                            let a = s + p0 + k;
                            c[(i * nn + k) * d..(i * nn + k + 1) * d].copy_from_slice(&conds[(i * h + a) * d..(i * h + a + 1) * d]);
                        }
                    }
                    self.modulation(j, &c, b * nn)
                };
                let tail = sv.last_token_tail && j + 1 == depth;
                // --- attention ---
                let mut hbuf = vec![0.0f32; b * nn * d];
                modulate(&self.ln0, &x, &m, 0, 1, d, &mut hbuf);
                blk.attn_norm.in_place(&mut hbuf);
                let qkv = blk.qkv.apply(&hbuf, b * nn);
                let c = &mut cache[j];
                for i in 0..b {
                    for k in 0..nn {
                        c[(i * f + p0 + k) * q3..(i * f + p0 + k + 1) * q3].copy_from_slice(&qkv[(i * nn + k) * q3..(i * nn + k + 1) * q3]);
                    }
                }
                let nq = if tail { 1 } else { nn };
                let q_first = nn - nq; // index (within computed tokens) of the first query
                let mut att = vec![0.0f32; b * nq * inner];
                for i in 0..b {
                    let cb = &c[i * f * q3..(i * f + p0 + nn) * q3];
                    attention(
                        &qkv[(i * nn + q_first) * q3..],
                        q3,
                        &cb[inner..],
                        &cb[2 * inner..],
                        q3,
                        nq,
                        p0 + nn,
                        self.cfg.heads,
                        self.cfg.dim_head,
                        Some(p0 + q_first),
                        None,
                        &mut att[i * nq * inner..(i + 1) * nq * inner],
                    );
                }
                let ao = blk.out.apply(&att, b * nq);
                if tail {
                    // Keep only the last token of x and of the modulations from here on.
                    x = select_last(&x, b, nn, d);
                    let m_last = select_last(&m, b, nn, 6 * d);
                    rows_q = 1;
                    gated_add(&mut x, &ao, &m_last, 2, d);
                    mlp(blk, &self.ln0, &mut x, &m_last, b, d);
                } else {
                    gated_add(&mut x, &ao, &m, 2, d);
                    mlp(blk, &self.ln0, &mut x, &m, b * nn, d);
                }
            }
            let last = select_last(&x, b, rows_q, d);
            let normed = self.norm.apply(&last);
            let z = head.forward(&normed, b);
            for i in 0..b {
                let zi = &z[i * d..(i + 1) * d];
                lat[(i * (h + 1) + t + 1) * d..(i * (h + 1) + t + 2) * d].copy_from_slice(zi);
                out[(i * h + t) * d..(i * h + t + 1) * d].copy_from_slice(zi);
            }
        }
        out
    }

    /// Multiply-adds of one token through all blocks (qkv, out, MLP, adaLN), for FLOP counts.
    pub fn macs_per_token(&self) -> f64 {
        let d = self.cfg.dim as f64;
        let inner = self.cfg.inner() as f64;
        let m = self.cfg.mlp_dim as f64;
        self.blocks.len() as f64 * (d * 3.0 * inner + inner * d + 2.0 * d * m + d * 6.0 * d)
    }
}

/// `out = LN0(x) * (1 + scale) + shift` with shift/scale chunks `ci` and `ci+1` of `m`.
fn modulate(ln0: &LayerNorm, x: &[f32], m: &[f32], shift_chunk: usize, scale_chunk: usize, d: usize, out: &mut [f32]) {
    for (r, (xr, or)) in x.chunks_exact(d).zip(out.chunks_exact_mut(d)).enumerate() {
        ln0.row(xr, or);
        let mr = &m[r * 6 * d..(r + 1) * 6 * d];
        let (sh, sc) = (&mr[shift_chunk * d..(shift_chunk + 1) * d], &mr[scale_chunk * d..(scale_chunk + 1) * d]);
        for c in 0..d {
            or[c] = or[c] * (1.0 + sc[c]) + sh[c];
        }
    }
}

/// `x += gate * y` with the gate in chunk `gi` of the modulation rows.
fn gated_add(x: &mut [f32], y: &[f32], m: &[f32], gi: usize, d: usize) {
    for (r, (xr, yr)) in x.chunks_exact_mut(d).zip(y.chunks_exact(d)).enumerate() {
        let g = &m[r * 6 * d + gi * d..r * 6 * d + (gi + 1) * d];
        for c in 0..d {
            xr[c] += g[c] * yr[c];
        }
    }
}

fn mlp(blk: &Block, ln0: &LayerNorm, x: &mut [f32], m: &[f32], rows: usize, d: usize) {
    let mut hb = vec![0.0f32; rows * d];
    modulate(ln0, x, m, 3, 4, d, &mut hb);
    blk.mlp_norm.in_place(&mut hb);
    let mut h1 = blk.fc1.apply(&hb, rows);
    gelu_in_place(&mut h1);
    let h2 = blk.fc2.apply(&h1, rows);
    gated_add(x, &h2, m, 5, d);
}

/// The last of every `n` rows of width `w`.
fn select_last(x: &[f32], b: usize, n: usize, w: usize) -> Vec<f32> {
    let mut o = vec![0.0f32; b * w];
    for i in 0..b {
        o[i * w..(i + 1) * w].copy_from_slice(&x[((i + 1) * n - 1) * w..(i + 1) * n * w]);
    }
    o
}
