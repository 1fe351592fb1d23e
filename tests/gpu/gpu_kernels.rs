//! Each WGSL kernel against a plain f64 CPU loop on seeded random inputs, with sizes that are
//! not multiples of the tiles (GEMM 64x64x16, norm 64 threads, 256-wide element grids).
//! Tolerance: relative error <= 1e-4 everywhere (floor: 1% of the output's max magnitude).
use crate::gpu_support;
use gpu_support::*;
use hilewm::backend::gpu::kernels::*;
use hilewm::backend::gpu::program::ProgramBuilder;
use hilewm::model::constants::{IMAGENET_MEAN, IMAGENET_STD};

const TOL: f64 = 1e-4;

/// Reference y = epilogue(x W^T) with the same row maps.
#[allow(clippy::too_many_arguments)]
pub(crate) fn gemm_ref(p: &GemmParams, x: &[f32], w: &[f32], b: &[f32], g: &[f32], out0: &[f32], act: Act) -> Vec<f64> {
    let mut out: Vec<f64> = out0.iter().map(|v| *v as f64).collect();
    for r in 0..p.m as usize {
        let xb = p.xmap.apply(r) * p.ldx as usize + p.x_col as usize;
        let ob = p.omap.apply(r) * p.ldo as usize + p.o_col as usize;
        let gb = p.gmap.apply(r) * p.ldg as usize + p.g_col as usize;
        for c in 0..p.n as usize {
            let mut s = 0.0f64;
            for k in 0..p.k as usize {
                s += x[xb + k] as f64 * w[c * p.ldw as usize + k] as f64;
            }
            if p.has_bias() {
                s += b[c] as f64;
            }
            s = match act {
                Act::None => s,
                Act::Gelu => gelu64(s),
                Act::Silu => silu64(s),
            };
            let o = ob + c;
            out[o] = match p.residual() {
                1 => out[o] + s,
                2 => out[o] + g[gb + c] as f64 * s,
                _ => s,
            };
        }
    }
    out
}

fn run_gemm(name: &str, seed: u64, p: GemmParams, act: Act, xlen: usize, olen: usize, glen: usize) {
    for tile in [GemmTile::Small, GemmTile::Large] {
        run_gemm_tile(&format!("{name} ({tile:?} tile)"), seed, tile, p, act, xlen, olen, glen);
    }
}

#[allow(clippy::too_many_arguments)]
fn run_gemm_tile(name: &str, seed: u64, tile: GemmTile, p: GemmParams, act: Act, xlen: usize, olen: usize, glen: usize) {
    let Some(ctx) = gpu(name) else { return };
    let mut r = rng(seed);
    let x = rand_vec(&mut r, xlen, 1.0);
    let w = rand_vec(&mut r, (p.n * p.ldw) as usize, 0.5);
    let b = rand_vec(&mut r, p.n as usize, 0.5);
    let g = rand_vec(&mut r, glen.max(1), 1.0);
    let o0 = rand_vec(&mut r, olen, 1.0);
    let want = gemm_ref(&p, &x, &w, &b, &g, &o0, act);
    let (xb, wb, bb, gb, ob) = (ctx.upload("x", &x), ctx.upload("w", &w), ctx.upload("b", &b), ctx.upload("g", &g), ctx.upload("o", &o0));
    let mut pb = ProgramBuilder::new(&ctx);
    pb.gemm_tiled(tile, p, &xb, &wb, p.has_bias().then_some(&bb), (p.residual() == 2).then_some(&gb), &ob);
    let prog = pb.finish();
    let got = ctx.run(&[&prog], Some((&ob, (olen * 4) as u64))).unwrap();
    assert_close(name, &got, &want, TOL);
}

#[test]
fn gemm_plain_odd_sizes() {
    let (m, n, k) = (67, 45, 37);
    run_gemm("gemm_plain_odd_sizes", 1, GemmParams::new(m, n, k), Act::None, m * k, m * n, 0);
}

#[test]
fn gemm_bias_gelu_multi_tile() {
    // 3x3 small / 2x2 large tiles in (M,N), K spans several 16-slices with a remainder.
    let (m, n, k) = (150, 140, 83);
    let p = GemmParams::new(m, n, k).with_flags(true, Act::Gelu, Residual::None);
    run_gemm("gemm_bias_gelu_multi_tile", 2, p, Act::Gelu, m * k, m * n, 0);
}

#[test]
fn gemm_bias_silu_residual_add() {
    let (m, n, k) = (33, 70, 19);
    let p = GemmParams::new(m, n, k).with_flags(true, Act::Silu, Residual::Add);
    run_gemm("gemm_bias_silu_residual_add", 3, p, Act::Silu, m * k, m * n, 0);
}

/// The predictor's gated-residual shape class: input rows are the last token of 3-token
/// windows, output goes to a wider buffer at a column offset, the gate is a column range of a
/// modulation row shared by groups of rows. Returns the params and the x / out / gate lengths.
pub(crate) fn gated_rows_case() -> (GemmParams, usize, usize, usize) {
    let (m, n, k) = (21, 40, 26);
    let mut p = GemmParams::new(m, n, k).with_flags(true, Act::None, Residual::Gated);
    p.xmap = RowMap::affine(3, 2);
    p.ldx = 30;
    p.x_col = 4;
    p.omap = RowMap::affine(2, 1);
    p.ldo = 50;
    p.o_col = 7;
    p.gmap = RowMap::broadcast(3, 1);
    p.ldg = 6 * n as u32;
    p.g_col = 2 * n as u32;
    (p, (3 * m) * 30, (2 * m + 1) * 50, (m / 3 + 2) * 6 * n)
}

#[test]
fn gemm_gated_residual_with_row_maps() {
    let (p, xlen, olen, glen) = gated_rows_case();
    run_gemm("gemm_gated_residual_with_row_maps", 4, p, Act::None, xlen, olen, glen);
}

fn ln64(v: &[f64], eps: f64) -> Vec<f64> {
    let d = v.len() as f64;
    let mean = v.iter().sum::<f64>() / d;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / d;
    v.iter().map(|x| (x - mean) / (var + eps).sqrt()).collect()
}

#[allow(clippy::too_many_arguments)]
fn norm_case(name: &str, seed: u64, rows: usize, d: usize, affine1: bool, modulate: bool, second: bool, mapped: bool, offset: f32) {
    let Some(ctx) = gpu(name) else { return };
    let mut r = rng(seed);
    let ldx = d + 3;
    let xrows = if mapped { rows * 2 + 1 } else { rows };
    // Offset rows by a constant so the centred variance matters.
    let x: Vec<f32> = rand_vec(&mut r, xrows * ldx, 2.0).iter().map(|v| v + offset).collect();
    let gb1 = rand_vec(&mut r, 2 * d, 1.0);
    let gb2 = rand_vec(&mut r, 2 * d, 1.0);
    let ldm = 6 * d;
    let mrows = rows / 2 + 1;
    let modu = rand_vec(&mut r, mrows * ldm, 0.5);
    let mut p = NormParams::new(rows, d, 1e-6);
    p.ldx = ldx as u32;
    p.x_col = 2;
    if mapped {
        p.xmap = RowMap::affine(2, 1);
    }
    if affine1 {
        p = p.affine();
    }
    let mmap = RowMap::broadcast(2, 0);
    if modulate {
        p = p.modulate(ldm, 3 * d, 4 * d, mmap);
    }
    if second {
        p = p.then_affine(1e-5);
    }
    let mut want = Vec::with_capacity(rows * d);
    for row in 0..rows {
        let xb = p.xmap.apply(row) * ldx + 2;
        let v: Vec<f64> = x[xb..xb + d].iter().map(|v| *v as f64).collect();
        let mut y = ln64(&v, 1e-6);
        if affine1 {
            for c in 0..d {
                y[c] = y[c] * gb1[c] as f64 + gb1[d + c] as f64;
            }
        }
        if modulate {
            let mb = mmap.apply(row) * ldm;
            for c in 0..d {
                y[c] = y[c] * (1.0 + modu[mb + 4 * d + c] as f64) + modu[mb + 3 * d + c] as f64;
            }
        }
        if second {
            y = ln64(&y, 1e-5);
            for c in 0..d {
                y[c] = y[c] * gb2[c] as f64 + gb2[d + c] as f64;
            }
        }
        want.extend(y);
    }
    let (xb, g1, mb, g2) = (ctx.upload("x", &x), ctx.upload("gb1", &gb1), ctx.upload("mod", &modu), ctx.upload("gb2", &gb2));
    let out = ctx.buffer("out", (rows * d * 4) as u64);
    let mut pb = ProgramBuilder::new(&ctx);
    pb.norm(p, &xb, Some(&g1), Some(&mb), Some(&g2), &out);
    let prog = pb.finish();
    let got = ctx.run(&[&prog], Some((&out, (rows * d * 4) as u64))).unwrap();
    assert_close(name, &got, &want, TOL);
}

#[test]
fn layernorm_plain_no_affine() {
    norm_case("layernorm_plain_no_affine", 10, 13, 45, false, false, false, false, 3.0);
}

#[test]
fn layernorm_affine_wide_rows_mapped() {
    norm_case("layernorm_affine_wide_rows_mapped", 11, 9, 150, true, false, false, true, 3.0);
}

#[test]
fn layernorm_adaln_modulation_then_affine_norm() {
    // The AdaLN-zero block path: LN0 (no affine) -> *(1+scale)+shift -> affine LN.
    norm_case("layernorm_adaln_modulation_then_affine_norm", 12, 11, 70, false, true, true, false, 3.0);
}

#[test]
fn layernorm_more_rows_than_one_grid_dimension() {
    // 70,000 rows > 65,535 workgroups: exercises the 2-D grid linearisation. Rows of 7
    // centred values (a few of 70,000 rows of 3 offset values are too ill-conditioned for f32).
    norm_case("layernorm_more_rows_than_one_grid_dimension", 13, 70_000, 7, true, false, false, false, 0.0);
}

/// Reference attention with the kernel's addressing (causal / key lengths).
#[allow(clippy::needless_range_loop)]
pub(crate) fn attn_ref(p: &AttnParams, qkv: &[f32], lens: &[u32]) -> Vec<f64> {
    let (dh, ld) = (p.dh as usize, p.ld as usize);
    let mut out = vec![0.0; p.seqs as usize * p.tq as usize * p.ldo as usize];
    for s in 0..p.seqs as usize {
        for h in 0..p.heads as usize {
            for i in 0..p.tq as usize {
                let mut nk = p.tk as usize;
                if p.flags & 2 != 0 {
                    nk = nk.min(lens[s] as usize);
                }
                if p.flags & 1 != 0 {
                    nk = nk.min(p.q_off as usize + i + 1);
                }
                let qb = (s * p.q_rows as usize + p.q_off as usize + i) * ld + p.q_col as usize + h * dh;
                let scores: Vec<f64> = (0..nk)
                    .map(|j| {
                        let kb = (s * p.kv_rows as usize + p.kv_off as usize + j) * ld + p.k_col as usize + h * dh;
                        (0..dh).map(|d| qkv[qb + d] as f64 * qkv[kb + d] as f64).sum::<f64>() * p.scale as f64
                    })
                    .collect();
                let mx = scores.iter().cloned().fold(f64::MIN, f64::max);
                let e: Vec<f64> = scores.iter().map(|v| (v - mx).exp()).collect();
                let z: f64 = e.iter().sum();
                let ob = (s * p.tq as usize + i) * p.ldo as usize + h * dh;
                for d in 0..dh {
                    let mut acc = 0.0;
                    for (j, ej) in e.iter().enumerate() {
                        let vb = (s * p.kv_rows as usize + p.kv_off as usize + j) * ld + p.v_col as usize + h * dh;
                        acc += ej * qkv[vb + d] as f64;
                    }
                    out[ob + d] = acc / z;
                }
            }
        }
    }
    out
}

fn attn_case(name: &str, seed: u64, p: AttnParams, rows: usize, lens: Option<Vec<u32>>) {
    let Some(ctx) = gpu(name) else { return };
    let mut r = rng(seed);
    let qkv = rand_vec(&mut r, rows * p.ld as usize, 1.5);
    let lens_v = lens.clone().unwrap_or_else(|| vec![0; p.seqs as usize]);
    let want = attn_ref(&p, &qkv, &lens_v);
    let qb = ctx.upload("qkv", &qkv);
    let lb = ctx.upload("lens", &lens_v);
    let ob = ctx.buffer("out", (want.len() * 4) as u64);
    let mut pb = ProgramBuilder::new(&ctx);
    pb.attention(p, &qb, lens.is_some().then_some(&lb), &ob);
    let prog = pb.finish();
    let got = ctx.run(&[&prog], Some((&ob, (want.len() * 4) as u64))).unwrap();
    assert_close(name, &got, &want, TOL);
}

#[test]
fn attention_causal_predictor_window() {
    // 3-token windows, 5 heads of 20 (not a multiple of 16), every query.
    let p = AttnParams::packed(7, 3, 5, 20).causal();
    attn_case("attention_causal_predictor_window", 20, p, 7 * 3, None);
}

#[test]
fn attention_causal_last_query_and_cache_rows() {
    // Last token only (q_off = 2 of 3), and the window-filling form: query at row t of a
    // 4-row per-candidate cache, keys 0..=t.
    let mut p = AttnParams::packed(6, 3, 4, 16).causal();
    p.tq = 1;
    p.q_off = 2;
    attn_case("attention_causal_last_query", 21, p, 6 * 3, None);
    let mut p = AttnParams::packed(6, 4, 4, 16).causal();
    p.tq = 1;
    p.q_off = 2;
    p.tk = 4;
    attn_case("attention_causal_cache_rows", 22, p, 6 * 4, None);
}

#[test]
fn attention_full_with_key_padding() {
    // g: CLS + up to 10 tokens, 3 heads x 24, some sequences padded.
    let p = AttnParams::packed(5, 11, 3, 24).key_lengths();
    attn_case("attention_full_with_key_padding", 23, p, 5 * 11, Some(vec![11, 1, 4, 7, 10]));
}

#[test]
fn attention_full_vit_like() {
    // ViT-like: 37 tokens (6x6 patches + CLS), 2 heads x 64.
    let p = AttnParams::packed(2, 37, 2, 64);
    attn_case("attention_full_vit_like", 24, p, 2 * 37, None);
}

#[test]
fn rows_window_gather_plus_positions_and_silu() {
    let Some(ctx) = gpu("rows_window_gather_plus_positions_and_silu") else { return };
    let mut r = rng(30);
    // 9 candidates, latent sequences of H+1 = 6 rows, window of 3 starting at row 2.
    let (n, hp1, t, d) = (9, 6, 3, 37);
    let z = rand_vec(&mut r, n * hp1 * d, 1.0);
    let pos = rand_vec(&mut r, 4 * d, 1.0);
    let mut p = RowsParams::new(n * t, d).add_b(RowMap::grouped(t, 0, 0), d);
    p.amap = RowMap::grouped(t, hp1, 2);
    let want: Vec<f64> = (0..n * t)
        .flat_map(|row| {
            let (c, q) = (row / t, row % t);
            (0..d).map(move |k| (c, q, k)).collect::<Vec<_>>()
        })
        .map(|(c, q, k)| z[(c * hp1 + 2 + q) * d + k] as f64 + pos[q * d + k] as f64)
        .collect();
    let (zb, pb_) = (ctx.upload("z", &z), ctx.upload("pos", &pos));
    let out = ctx.buffer("out", (n * t * d * 4) as u64);
    let out2 = ctx.buffer("out2", (n * t * d * 4) as u64);
    let mut pb = ProgramBuilder::new(&ctx);
    pb.rows(p, &zb, Some(&pb_), &out);
    pb.rows(RowsParams::new(n * t, d).act(Act::Silu), &out, None, &out2);
    let prog = pb.finish();
    let got = ctx.run(&[&prog], Some((&out, (n * t * d * 4) as u64))).unwrap();
    assert_close("rows gather + pos", &got, &want, TOL);
    let got2 = ctx.read_f32(&out2, n * t * d).unwrap();
    let want2: Vec<f64> = want.iter().map(|v| silu64(*v)).collect();
    assert_close("rows silu", &got2, &want2, TOL);
}

#[test]
fn terminal_cost_per_candidate_with_env_goals() {
    let Some(ctx) = gpu("terminal_cost_per_candidate_with_env_goals") else { return };
    let mut r = rng(40);
    // 3 envs x 7 candidates, this chunk starts at candidate 5; z_H is row 4 of 5 per candidate.
    let (envs, per_env, chunk0, rows, hp1, d) = (3, 7, 5, 13, 5, 33);
    let z = rand_vec(&mut r, rows * hp1 * d, 1.0);
    let goal = rand_vec(&mut r, envs * d, 1.0);
    let mut p = CostParams::new(rows, d, RowMap::affine(hp1, hp1 - 1), RowMap::broadcast(per_env, chunk0));
    p.o_off = chunk0 as u32;
    let mut want = vec![0.0f64; chunk0 + rows];
    let got_init = vec![0.0f32; chunk0 + rows];
    for (row, w) in want.iter_mut().skip(chunk0).enumerate() {
        let e = (row + chunk0) / per_env;
        *w = (0..d).map(|k| (z[(row * hp1 + hp1 - 1) * d + k] as f64 - goal[e * d + k] as f64).powi(2)).sum();
    }
    let (zb, gb, ob) = (ctx.upload("z", &z), ctx.upload("goal", &goal), ctx.upload("costs", &got_init));
    let mut pb = ProgramBuilder::new(&ctx);
    pb.cost(p, &zb, &gb, &ob);
    let prog = pb.finish();
    let got = ctx.run(&[&prog], Some((&ob, ((chunk0 + rows) * 4) as u64))).unwrap();
    assert_close("terminal cost", &got, &want, TOL);
}

#[test]
fn patch_embed_im2col_with_imagenet_normalisation() {
    let Some(ctx) = gpu("patch_embed_im2col_with_imagenet_normalisation") else { return };
    let mut r = rng(50);
    let (b, hw, p) = (2, 21, 7);
    let g = hw / p;
    let pix: Vec<u8> = (0..b * hw * hw * 3).map(|_| rand::Rng::random::<u8>(&mut r)).collect();
    let cols = 3 * p * p;
    let mut want = vec![0.0f64; b * g * g * cols];
    for img in 0..b {
        for pi in 0..g * g {
            for c in 0..3 {
                for ky in 0..p {
                    for kx in 0..p {
                        let (y, x) = ((pi / g) * p + ky, (pi % g) * p + kx);
                        let v = pix[((img * hw + y) * hw + x) * 3 + c] as f64 / 255.0;
                        let m = IMAGENET_MEAN[c] as f64;
                        let s = IMAGENET_STD[c] as f64;
                        want[(img * g * g + pi) * cols + c * p * p + ky * p + kx] = (v - m) / s;
                    }
                }
            }
        }
    }
    let pb_ = ctx.upload("pix", &pix);
    let out = ctx.buffer("out", (want.len() * 4) as u64);
    let mut pb = ProgramBuilder::new(&ctx);
    pb.patch(PatchParams::new(b, hw, hw, p), &pb_, &out);
    let prog = pb.finish();
    let got = ctx.run(&[&prog], Some((&out, (want.len() * 4) as u64))).unwrap();
    // Normalised pixels cross zero; judge against the 1% floor of the max like elsewhere.
    assert_close("patch im2col", &got, &want, TOL);
}

#[test]
fn gelu_matches_exact_erf_form_across_range() {
    // x W^T with W = identity isolates the activation: GELU on [-9, 9].
    let Some(ctx) = gpu("gelu_matches_exact_erf_form_across_range") else { return };
    let m = 1001;
    let x: Vec<f32> = (0..m).map(|i| -9.0 + 18.0 * i as f32 / (m - 1) as f32).collect();
    let (xb, wb, ob) = (ctx.upload("x", &x), ctx.upload("w", &[1.0f32]), ctx.buffer("o", (m * 4) as u64));
    let mut pb = ProgramBuilder::new(&ctx);
    pb.gemm(GemmParams::new(m, 1, 1).with_flags(false, Act::Gelu, Residual::None), &xb, &wb, None, None, &ob);
    let prog = pb.finish();
    let got = ctx.run(&[&prog], Some((&ob, (m * 4) as u64))).unwrap();
    let want: Vec<f64> = x.iter().map(|v| gelu64(*v as f64)).collect();
    // Pointwise relative error with no floor except for exact zero, down to GELU(-9) ~ 1e-18.
    let worst = hilewm::tensor::assert_close("GELU pointwise", &got, &want, hilewm::tensor::Floor::Abs(1e-30), TOL);
    eprintln!("gelu pointwise relative error {worst:.3e}");
}
