//! GpuBackend against CpuBackend on a random tiny model whose widths are not multiples of any
//! tile (36, 50, 70, 12-wide heads): every `WorldModel` call, E > 1, horizons past the window
//! (sliding), chunked batches with a partial last chunk, program reuse, and bad calls.
//! Tolerance: relative error <= 1e-4 (floor: 1% of the output's max magnitude).
use crate::gpu_support;
use gpu_support::*;
use hilewm::backend::cpu::CpuBackend;
use hilewm::backend::gpu::{GpuBackend, GpuOptions};
use hilewm::backend::{CandShape, ChunkShape, Frames, Latents, WorldModel};
use hilewm::model::config::{CnnConfig, EncoderConfig, ModelConfig, VitConfig};
use hilewm::model::init::random_params;
use hilewm::model::load::LoadedWeights;
use rand::Rng;

const TOL: f64 = 1e-4;

fn odd_config() -> ModelConfig {
    let mut c = ModelConfig::tiny();
    let d = 36;
    c.encoder = EncoderConfig::Vit(VitConfig { image_size: 28, patch_size: 7, hidden: d, layers: 2, heads: 3, mlp: 70 });
    c.projector.input = d;
    c.projector.hidden = 50;
    c.projector.output = d;
    c.action_encoder.emb_dim = d;
    c.predictor.dim = d;
    c.predictor.heads = 3;
    c.predictor.dim_head = 12;
    c.predictor.mlp_dim = 70;
    c.predictor.depth = 2;
    c.pred_proj = c.projector.clone();
    let h = c.high.as_mut().unwrap();
    h.predictor = c.predictor.clone();
    h.predictor.num_frames = 4;
    h.pred_proj = c.projector.clone();
    h.macro_encoder.model_dim = d;
    h.macro_encoder.num_heads = 3;
    h.macro_encoder.mlp_dim = 50;
    h.macro_encoder.num_layers = 2;
    c.validate().unwrap();
    c
}

fn weights() -> LoadedWeights {
    let cfg = odd_config();
    let params = random_params(&cfg, 11);
    LoadedWeights { config: cfg, params, dtypes: Default::default() }
}

fn backends(test: &str, max_chunk: Option<usize>) -> Option<(CpuBackend, GpuBackend)> {
    backends_of(test, &weights(), max_chunk)
}

fn backends_of(test: &str, w: &LoadedWeights, max_chunk: Option<usize>) -> Option<(CpuBackend, GpuBackend)> {
    let ctx = gpu(test)?;
    let cpu = CpuBackend::new(w, 1).unwrap();
    let gpu = GpuBackend::with_context(ctx, w, GpuOptions { max_chunk, ..Default::default() }).unwrap();
    Some((cpu, gpu))
}

fn f64s(v: &[f32]) -> Vec<f64> {
    v.iter().map(|x| *x as f64).collect()
}

fn latents(r: &mut rand_chacha::ChaCha8Rng, rows: usize, d: usize) -> Latents {
    Latents::new(rows, d, rand_vec(r, rows * d, 1.0)).unwrap()
}

fn low_case(test: &str, max_chunk: Option<usize>, envs: usize, cands: usize, h: usize) {
    let Some((mut cpu, mut gpu)) = backends(test, max_chunk) else { return };
    let d = cpu.config().latent_dim();
    let a = cpu.config().block_dim();
    let mut r = rng(100 + h as u64);
    let ctx = latents(&mut r, envs, d);
    let goal = latents(&mut r, envs, d);
    let shape = CandShape { envs, cands, horizon: h, dim: a };
    let acts = rand_vec(&mut r, shape.len(), 1.5);
    let want = cpu.low_costs(&ctx, &goal, &acts, shape).unwrap();
    let got = gpu.low_costs(&ctx, &goal, &acts, shape).unwrap();
    assert_close(&format!("{test} low_costs"), &got, &f64s(&want), TOL);
    let want = cpu.low_rollout(&ctx, &acts, shape).unwrap();
    let got = gpu.low_rollout(&ctx, &acts, shape).unwrap();
    assert_eq!((got.rows, got.dim), (envs * cands, d));
    assert_close(&format!("{test} low_rollout"), &got.data, &f64s(&want.data), TOL);
}

#[test]
fn low_level_matches_cpu_two_envs_sliding_window() {
    low_case("low_level_matches_cpu_two_envs_sliding_window", None, 2, 7, 5);
}

#[test]
fn low_level_matches_cpu_in_chunks() {
    // 3 x 5 = 15 candidates in chunks of 4 (last chunk 3), horizon inside the window.
    low_case("low_level_matches_cpu_in_chunks", Some(4), 3, 5, 2);
}

fn high_case(test: &str, max_chunk: Option<usize>, envs: usize, cands: usize, h: usize) {
    let Some((mut cpu, mut gpu)) = backends(test, max_chunk) else { return };
    let d = cpu.config().latent_dim();
    let dl = cpu.config().high.as_ref().unwrap().macro_encoder.latent_dim;
    let mut r = rng(200 + h as u64);
    let ctx = latents(&mut r, envs, d);
    let goal = latents(&mut r, envs, d);
    let shape = CandShape { envs, cands, horizon: h, dim: dl };
    let macros = rand_vec(&mut r, shape.len(), 1.5);
    let want = cpu.high_costs(&ctx, &goal, &macros, shape).unwrap();
    let got = gpu.high_costs(&ctx, &goal, &macros, shape).unwrap();
    assert_close(&format!("{test} high_costs"), &got, &f64s(&want), TOL);
    let want = cpu.high_rollout(&ctx, &macros, shape).unwrap();
    let got = gpu.high_rollout(&ctx, &macros, shape).unwrap();
    assert_eq!((got.rows, got.dim), (envs * cands * h, d));
    assert_close(&format!("{test} high_rollout"), &got.data, &f64s(&want.data), TOL);
}

#[test]
fn high_level_matches_cpu_window_of_four_sliding() {
    high_case("high_level_matches_cpu_window_of_four_sliding", None, 2, 5, 6);
}

#[test]
fn high_level_matches_cpu_in_chunks() {
    high_case("high_level_matches_cpu_in_chunks", Some(3), 2, 4, 3);
}

fn encode_case(test: &str, w: &LoadedWeights) {
    let Some((mut cpu, mut gpu)) = backends_of(test, w, Some(2)) else { return };
    let s = cpu.config().encoder.image_size();
    let mut r = rng(300);
    let frames = Frames { count: 5, height: s, width: s, data: (0..5 * s * s * 3).map(|_| r.random::<u8>()).collect() };
    let want = cpu.encode(&frames).unwrap();
    let got = gpu.encode(&frames).unwrap();
    assert_eq!((got.rows, got.dim), (want.rows, want.dim));
    assert_close(&format!("{test} encode"), &got.data, &f64s(&want.data), TOL);
}

#[test]
fn encode_matches_cpu_in_chunks() {
    encode_case("encode_matches_cpu_in_chunks", &weights());
}

/// The conv encoder with channel counts off every tile and a 1x1 (unpadded) last kernel;
/// 5 images in chunks of 2, so later chunks read the frames from an offset.
#[test]
fn conv_encoder_matches_cpu_in_chunks() {
    let mut cfg = odd_config();
    cfg.encoder = EncoderConfig::Cnn(CnnConfig { image_size: 32, channels: vec![5, 7, 9], kernels: vec![5, 3, 1], hidden: 36 });
    let params = random_params(&cfg, 12);
    encode_case("conv_encoder_matches_cpu_in_chunks", &LoadedWeights { config: cfg, params, dtypes: Default::default() });
}

#[test]
fn encode_macros_matches_cpu_with_padding_in_chunks() {
    let Some((mut cpu, mut gpu)) = backends("encode_macros_matches_cpu_with_padding_in_chunks", Some(3)) else { return };
    let a = cpu.config().block_dim();
    let mut r = rng(400);
    let shape = ChunkShape { batch: 7, max_len: 6, dim: a };
    let chunks = rand_vec(&mut r, shape.batch * shape.max_len * a, 1.5);
    let lens = vec![6, 1, 3, 6, 2, 5, 4];
    let want = cpu.encode_macros(&chunks, &lens, shape).unwrap();
    let got = gpu.encode_macros(&chunks, &lens, shape).unwrap();
    assert_close("encode_macros", &got, &f64s(&want), TOL);
    // A second, shorter shape on the same arena.
    let shape2 = ChunkShape { batch: 2, max_len: 2, dim: a };
    let want = cpu.encode_macros(&chunks[..2 * 2 * a], &[2, 1], shape2).unwrap();
    let got = gpu.encode_macros(&chunks[..2 * 2 * a], &[2, 1], shape2).unwrap();
    assert_close("encode_macros (second shape)", &got, &f64s(&want), TOL);
}

#[test]
fn repeated_calls_replay_one_program_with_new_inputs() {
    let Some((mut cpu, mut gpu)) = backends("repeated_calls_replay_one_program_with_new_inputs", None) else { return };
    let d = cpu.config().latent_dim();
    let a = cpu.config().block_dim();
    let mut r = rng(500);
    let ctx = latents(&mut r, 2, d);
    let goal = latents(&mut r, 2, d);
    let shape = CandShape { envs: 2, cands: 6, horizon: 4, dim: a };
    for it in 0..3 {
        let acts = rand_vec(&mut r, shape.len(), 1.5);
        let want = cpu.low_costs(&ctx, &goal, &acts, shape).unwrap();
        let got = gpu.low_costs(&ctx, &goal, &acts, shape).unwrap();
        assert_close(&format!("iteration {it}"), &got, &f64s(&want), TOL);
        assert_eq!(gpu.cached_programs(), 1, "one shape class, one program");
    }
}

#[test]
fn bad_calls_are_clear_errors_like_the_cpu_backend() {
    let Some((mut cpu, mut gpu)) = backends("bad_calls_are_clear_errors_like_the_cpu_backend", None) else { return };
    let d = cpu.config().latent_dim();
    let a = cpu.config().block_dim();
    let ctx = Latents::new(1, d, vec![0.0; d]).unwrap();
    let goal = ctx.clone();
    let ok = CandShape { envs: 1, cands: 2, horizon: 3, dim: a };
    let acts = vec![0.1; ok.len()];
    let cases: Vec<(&str, CandShape, Vec<f32>)> = vec![
        ("empty", CandShape { cands: 0, ..ok }, vec![]),
        ("zero horizon", CandShape { horizon: 0, ..ok }, vec![]),
        ("wrong width", CandShape { dim: a + 1, ..ok }, vec![0.0; 2 * 3 * (a + 1)]),
        ("short data", ok, acts[1..].to_vec()),
        ("non-finite", ok, { let mut v = acts.clone(); v[3] = f32::NAN; v }),
    ];
    for (what, shape, data) in cases {
        let e_cpu = cpu.low_costs(&ctx, &goal, &data, shape).unwrap_err().to_string();
        let e_gpu = gpu.low_costs(&ctx, &goal, &data, shape).unwrap_err().to_string();
        assert_eq!(e_gpu, e_cpu, "{what}");
    }
    let bad_goal = Latents::new(2, d, vec![0.0; 2 * d]).unwrap();
    let e = gpu.low_costs(&ctx, &bad_goal, &acts, ok).unwrap_err().to_string();
    assert!(e.contains("goal"), "{e}");
    let e = gpu.encode(&Frames { count: 0, height: 1, width: 1, data: vec![] }).unwrap_err().to_string();
    assert!(e.contains("empty"), "{e}");
    let e = gpu.encode(&Frames { count: 1, height: 5, width: 5, data: vec![0; 75] }).unwrap_err().to_string();
    assert!(e.contains("frames"), "{e}");
    let e = gpu.encode_macros(&[0.0; 10], &[0], ChunkShape { batch: 1, max_len: 1, dim: a }).unwrap_err().to_string();
    assert!(e.contains("length 0"), "{e}");
    // A LeWM-only model has no high level.
    let mut cfg = ModelConfig::tiny();
    cfg.layout = hilewm::model::config::Layout::Lewm;
    cfg.high = None;
    let params = random_params(&cfg, 3);
    let w = LoadedWeights { config: cfg, params, dtypes: Default::default() };
    let mut g2 = GpuBackend::with_context(gpu.context().clone(), &w, GpuOptions::default()).unwrap();
    let e = g2.high_costs(&ctx_of(&w), &ctx_of(&w), &[0.0; 8], CandShape { envs: 1, cands: 1, horizon: 1, dim: 8 }).unwrap_err().to_string();
    assert!(e.contains("no high level"), "{e}");
}

fn ctx_of(w: &LoadedWeights) -> Latents {
    let d = w.config.latent_dim();
    Latents::new(1, d, vec![0.0; d]).unwrap()
}
