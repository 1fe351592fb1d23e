//! The f16 path (`--precision f16`) on an adapter with shader-f16 (lavapipe has it): each f16
//! kernel against an f64 reference on odd shapes (not multiples of the tiles), the f16
//! `WorldModel` against the f32 one and against PyTorch's float64 fixtures (the accuracy
//! contract, per tensor), and the refusals.
//!
//! Kernel exactness: an f16 kernel's operands are f16 but its arithmetic is f32, so against an
//! f64 reference over the same operands rounded to f16 it is as close as the f32 kernel is to
//! its reference (1e-4, the f32 tests' bound); against the unrounded operands it carries f16's
//! rounding (2^-11 relative per operand), bounded here at 2e-2 and printed.
//! Model contract: max |a - b| / max |b| per output tensor <= 2e-2 (the measure of the
//! fixture parity tests).
use crate::fixture_support;
use crate::gpu_kernels::{attn_ref, gated_rows_case, gemm_ref};
use crate::gpu_support::*;
use hilewm::backend::forward::forward;
use hilewm::backend::gpu::kernels::*;
use hilewm::backend::gpu::program::ProgramBuilder;
use hilewm::backend::gpu::{GpuBackend, GpuContext, GpuOptions, REQUIRE_GPU_ENV};
use hilewm::backend::{Precision, WorldModel};
use hilewm::model::config::ModelConfig;
use hilewm::model::init::random_params;
use hilewm::model::load::LoadedWeights;
use hilewm::weights::{Entry, TensorFile};
use std::sync::Arc;

/// The f32 kernels' bound, met by the f16 kernels over rounded operands.
const TOL: f64 = 1e-4;
/// The reduced-precision contract, per tensor.
const CONTRACT: f64 = 2e-2;

/// The shared context when it has shader-f16; else a loud skip (a failure with
/// HILEWM_REQUIRE_GPU=1).
fn f16_gpu(test: &str) -> Option<Arc<GpuContext>> {
    let ctx = gpu(test)?;
    if ctx.dev.features.contains(wgpu::Features::SHADER_F16) {
        return Some(ctx);
    }
    let label = ctx.dev.summary.label();
    if std::env::var(REQUIRE_GPU_ENV).as_deref() == Ok("1") {
        panic!("{REQUIRE_GPU_ENV}=1 but adapter {label} lacks shader-f16, which {test} needs");
    }
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "\n*** SKIPPED GPU TEST {test}: adapter {label} lacks shader-f16; set {REQUIRE_GPU_ENV}=1 to fail instead ***");
    None
}

fn round16(v: &[f32]) -> Vec<f32> {
    v.iter().map(|&x| half::f16::from_f32(x).to_f32()).collect()
}

/// The first `n` f16 values of `buf`, widened.
fn read_f16(ctx: &GpuContext, buf: &wgpu::Buffer, n: usize) -> Vec<f32> {
    let words = ctx.run(&[], Some((buf, (n.div_ceil(2) * 4) as u64))).unwrap();
    let halves: &[u16] = bytemuck::cast_slice(&words);
    halves[..n].iter().map(|&h| half::f16::from_bits(h).to_f32()).collect()
}

/// max |a - b| / max |b| within the reduced-precision contract, every value finite (a NaN
/// fails naming its position); printed (`how` says against what) and returned.
fn within_contract(what: &str, how: &str, got: &[f32], want: &[f64]) -> f64 {
    let e = hilewm::tensor::assert_close(&format!("{what} {how}"), got, want, hilewm::tensor::Floor::OfScale(1.0), CONTRACT);
    eprintln!("{what} {how}: {e:.2e} (max |a-b| / max |b|, tolerance {CONTRACT:e})");
    e
}

#[allow(clippy::too_many_arguments)]
fn gemm_case(name: &str, seed: u64, p: GemmParams, act: Act, xlen: usize, olen: usize, glen: usize) {
    let Some(ctx) = f16_gpu(name) else { return };
    let mut r = rng(seed);
    let x = rand_vec(&mut r, xlen, 1.0);
    let w = rand_vec(&mut r, (p.n * p.ldw) as usize, 0.5);
    let b = rand_vec(&mut r, p.n as usize, 0.5);
    let g = rand_vec(&mut r, glen.max(1), 1.0);
    let o0 = rand_vec(&mut r, olen, 1.0);
    let exact = gemm_ref(&p, &round16(&x), &round16(&w), &b, &g, &o0, act);
    let unrounded = gemm_ref(&p, &x, &w, &b, &g, &o0, act);
    let w16 = ctx.upload("w f16", &to_f16_bits(&w));
    let (xb, bb, gb) = (ctx.upload("x", &x), ctx.upload("b", &b), ctx.upload("g", &g));
    for tile in [GemmTile::Small, GemmTile::Large] {
        let ob = ctx.upload("o", &o0);
        let mut pb = ProgramBuilder::with_operands(&ctx, Elem::F16);
        pb.gemm_tiled(tile, p, &xb, &w16, p.has_bias().then_some(&bb), (p.residual() == 2).then_some(&gb), &ob);
        let prog = pb.finish();
        let got = ctx.run(&[&prog], Some((&ob, (olen * 4) as u64))).unwrap();
        assert_close(&format!("{name} ({tile:?} tile) vs f64 of f16 operands"), &got, &exact, TOL);
        within_contract(&format!("{name} ({tile:?} tile)"), "vs f64 of f32 operands", &got, &unrounded);
    }
}

#[test]
fn f16_gemm_plain_odd_sizes() {
    let (m, n, k) = (67, 45, 37);
    gemm_case("f16_gemm_plain_odd_sizes", 1, GemmParams::new(m, n, k), Act::None, m * k, m * n, 0);
}

#[test]
fn f16_gemm_bias_gelu_multi_tile() {
    let (m, n, k) = (150, 140, 83);
    let p = GemmParams::new(m, n, k).with_flags(true, Act::Gelu, Residual::None);
    gemm_case("f16_gemm_bias_gelu_multi_tile", 2, p, Act::Gelu, m * k, m * n, 0);
}

#[test]
fn f16_gemm_gated_residual_with_row_maps() {
    // The predictor's attention-out / fc2 shape class; the residual stream stays f32.
    let (p, xlen, olen, glen) = gated_rows_case();
    gemm_case("f16_gemm_gated_residual_with_row_maps", 4, p, Act::None, xlen, olen, glen);
}

#[test]
fn f16_gemm_into_f16_qkv_rows() {
    // The qkv projection: bias, output rows mapped into a per-candidate cache, stored as f16.
    let Some(ctx) = f16_gpu("f16_gemm_into_f16_qkv_rows") else { return };
    let (m, n, k) = (33, 69, 19);
    let mut p = GemmParams::new(m, n, k).with_flags(true, Act::None, Residual::None);
    p.omap = RowMap::grouped(3, 4, 1);
    let olen = (m / 3 + 1) * 4 * n;
    let mut r = rng(5);
    let (x, w, b) = (rand_vec(&mut r, m * k, 1.0), rand_vec(&mut r, n * k, 0.5), rand_vec(&mut r, n, 0.5));
    let zeros = vec![0.0f32; olen];
    let exact = gemm_ref(&p, &round16(&x), &round16(&w), &b, &[], &zeros, Act::None);
    let ob = ctx.buffer("qkv f16", (olen * 2) as u64);
    ctx.write(&ob, 0, bytemuck::cast_slice(&to_f16_bits(&zeros)));
    let mut pb = ProgramBuilder::with_operands(&ctx, Elem::F16);
    pb.gemm_qkv(p, &ctx.upload("x", &x), &ctx.upload("w", &to_f16_bits(&w)), Some(&ctx.upload("b", &b)), &ob);
    let prog = pb.finish();
    ctx.run(&[&prog], None).unwrap();
    let got = read_f16(&ctx, &ob, olen);
    // One more rounding, of the output to f16: 2^-11 relative, 4.9e-4.
    assert_close("f16 gemm into f16 rows vs f64 of f16 operands", &got, &exact, 1e-3);
}

fn attn_case(name: &str, seed: u64, p: AttnParams, rows: usize, lens: Option<Vec<u32>>) {
    let Some(ctx) = f16_gpu(name) else { return };
    let mut r = rng(seed);
    let qkv = rand_vec(&mut r, rows * p.ld as usize, 1.5);
    let lens_v = lens.clone().unwrap_or_else(|| vec![0; p.seqs as usize]);
    let exact = attn_ref(&p, &round16(&qkv), &lens_v);
    let unrounded = attn_ref(&p, &qkv, &lens_v);
    let qb = ctx.upload("qkv f16", &to_f16_bits(&qkv));
    let lb = ctx.upload("lens", &lens_v);
    let ob = ctx.buffer("out", (exact.len() * 4) as u64);
    let mut pb = ProgramBuilder::with_operands(&ctx, Elem::F16);
    pb.attention(p, &qb, lens.is_some().then_some(&lb), &ob);
    let prog = pb.finish();
    let got = ctx.run(&[&prog], Some((&ob, (exact.len() * 4) as u64))).unwrap();
    assert_close(&format!("{name} vs f64 of f16 q/k/v"), &got, &exact, TOL);
    within_contract(name, "vs f64 of f32 q/k/v", &got, &unrounded);
}

#[test]
fn f16_attention_causal_predictor_window() {
    // 5 heads of 20 (not a multiple of the 16-wide head variants).
    attn_case("f16_attention_causal_predictor_window", 20, AttnParams::packed(7, 3, 5, 20).causal(), 7 * 3, None);
}

#[test]
fn f16_attention_last_query_over_cache_rows() {
    let mut p = AttnParams::packed(6, 4, 4, 16).causal();
    p.tq = 1;
    p.q_off = 2;
    p.tk = 4;
    attn_case("f16_attention_last_query_over_cache_rows", 22, p, 6 * 4, None);
}

#[test]
fn f16_attention_key_padding_and_vit_like() {
    let p = AttnParams::packed(5, 11, 3, 24).key_lengths();
    attn_case("f16_attention_key_padding", 23, p, 5 * 11, Some(vec![11, 1, 4, 7, 10]));
    attn_case("f16_attention_vit_like", 24, AttnParams::packed(2, 37, 2, 64), 2 * 37, None);
}

#[test]
fn f16_rows_copy_value_rows_out_of_an_f16_cache() {
    // The predictor's own-value rows: columns [2 inner, 3 inner) of position 0 of each
    // candidate's cache, widened exactly.
    let Some(ctx) = f16_gpu("f16_rows_copy_value_rows_out_of_an_f16_cache") else { return };
    let (cands, f, inner) = (5, 3, 13);
    let cache = rand_vec(&mut rng(31), cands * f * 3 * inner, 2.0);
    let mut p = RowsParams::new(cands, inner);
    p.lda = (3 * inner) as u32;
    p.a_col = (2 * inner) as u32;
    p.amap = RowMap::affine(f, 0);
    let out = ctx.buffer("values", (cands * inner * 4) as u64);
    let mut pb = ProgramBuilder::with_operands(&ctx, Elem::F16);
    pb.rows_qkv(p, &ctx.upload("cache f16", &to_f16_bits(&cache)), &out);
    let prog = pb.finish();
    let got = ctx.run(&[&prog], Some((&out, (cands * inner * 4) as u64))).unwrap();
    let want: Vec<f32> = (0..cands).flat_map(|c| round16(&cache[c * f * 3 * inner + 2 * inner..c * f * 3 * inner + 3 * inner])).collect();
    assert_eq!(got, want);
}

/// Every output of `inputs`, f16 against f32 on the same device, each within the contract;
/// returns (tensor, error) for printing.
fn contract(test: &str, ctx: Arc<GpuContext>, w: &LoadedWeights, inputs: &TensorFile) -> Vec<(String, f64)> {
    let mut f32_be = GpuBackend::with_context(ctx.clone(), w, GpuOptions::default()).unwrap();
    let mut f16_be = GpuBackend::with_context(ctx, w, GpuOptions { precision: Precision::F16, ..Default::default() }).unwrap();
    assert_eq!(f16_be.precision(), Precision::F16);
    let want = forward(&mut f32_be, inputs).unwrap();
    let got = forward(&mut f16_be, inputs).unwrap();
    let mut errs = Vec::new();
    for (k, e) in &want.tensors {
        let (g, e) = (got.f32(k).unwrap(), e.to_f32(k).unwrap());
        let err = within_contract(&format!("{test} {k}"), "f16 vs f32", &g.data, &e.data.iter().map(|v| *v as f64).collect::<Vec<_>>());
        errs.push((k.clone(), err));
    }
    errs
}

#[test]
fn f16_world_model_within_contract_on_the_fixtures() {
    // The tiny Hi-LeWM (ViT) and the conv-encoder fixture: f16 against the GPU in f32 and
    // against PyTorch's float64 outputs.
    for name in ["tiny", "tiny-cnn"] {
        let test = format!("f16_world_model_within_contract_on_the_fixtures {name}");
        let Some(ctx) = f16_gpu(&test) else { return };
        let w = fixture_support::weights(name);
        let inputs = TensorFile::read(fixture_support::dir(name).join("inputs.safetensors")).unwrap();
        let errs = contract(&test, ctx.clone(), &w, &inputs);
        assert_eq!(errs.len(), 6, "every output of {name}");
        let torch = TensorFile::read(fixture_support::dir(name).join("expected.safetensors")).unwrap();
        let mut be = GpuBackend::with_context(ctx, &w, GpuOptions { precision: Precision::F16, ..Default::default() }).unwrap();
        let got = forward(&mut be, &inputs).unwrap();
        for (k, t) in &torch.tensors {
            let want: Vec<f64> = t.to_f32(k).unwrap().data.iter().map(|v| *v as f64).collect();
            within_contract(&format!("{test} {k}"), "f16 vs PyTorch f64", &got.f32(k).unwrap().data, &want);
        }
    }
}

#[test]
fn f16_world_model_within_contract_at_the_published_predictor_size() {
    // The published LeWM predictor (6 blocks, 16 heads x 64, D = 192) with a handful of
    // candidates; the encoder at this size is the fixtures' job (its 224-pixel ViT takes
    // minutes on a software adapter).
    let test = "f16_world_model_within_contract_at_the_published_predictor_size";
    let Some(ctx) = f16_gpu(test) else { return };
    let cfg = ModelConfig::preset("lewm-pusht").unwrap();
    let w = LoadedWeights { params: random_params(&cfg, 3), config: cfg.clone(), dtypes: Default::default() };
    let (d, a) = (cfg.latent_dim(), cfg.block_dim());
    let (envs, cands, h) = (2, 3, 5);
    let mut r = rng(9);
    let mut inputs = TensorFile::new();
    inputs.insert("context", Entry::from_f32(vec![envs, d], &rand_vec(&mut r, envs * d, 1.0)));
    inputs.insert("goal", Entry::from_f32(vec![envs, d], &rand_vec(&mut r, envs * d, 1.0)));
    inputs.insert("actions", Entry::from_f32(vec![envs, cands, h, a], &rand_vec(&mut r, envs * cands * h * a, 1.5)));
    let errs = contract(test, ctx, &w, &inputs);
    assert_eq!(errs.iter().map(|(k, _)| k.as_str()).collect::<Vec<_>>(), ["low_cost", "low_final"]);
}

#[test]
fn f16_and_bf16_refusals_name_what_is_missing() {
    let Some(ctx) = gpu("f16_and_bf16_refusals_name_what_is_missing") else { return };
    let w = fixture_support::weights("tiny");
    let e = GpuBackend::with_context(ctx.clone(), &w, GpuOptions { precision: Precision::Bf16, ..Default::default() }).err().expect("bf16 is refused").to_string();
    assert!(e.contains("WGSL has no bf16 type"), "{e}");
    if !ctx.dev.features.contains(wgpu::Features::SHADER_F16) {
        let e = GpuBackend::with_context(ctx.clone(), &w, GpuOptions { precision: Precision::F16, ..Default::default() }).err().expect("f16 is refused").to_string();
        assert!(e.contains(&ctx.dev.summary.label()) && e.contains("shader-f16"), "{e}");
    }
    // The f32 backend says so; the f16 one (where it opens) names its precision.
    let be = GpuBackend::with_context(ctx.clone(), &w, GpuOptions::default()).unwrap();
    assert_eq!(be.precision(), Precision::F32);
    if let Ok(be) = GpuBackend::with_context(ctx, &w, GpuOptions { precision: Precision::F16, ..Default::default() }) {
        let d = be.describe();
        assert!(d.details.iter().any(|(k, v)| k == "precision" && v.starts_with("f16")), "{:?}", d.details);
    }
}
