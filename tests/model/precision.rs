//! `--precision bf16` on the CPU backend against f32: the accuracy contract. Every output of
//! every `WorldModel` call (rollouts, costs, macro latents) within a relative error of 2e-2
//! (max |a - b| / max |b| per output), on the shipped Hi-LeWM and on random weights at the
//! published size; the image encoder stays f32 (its latents are the f32 ones, bit for bit); and
//! on rendered PushT scenes the planner's elite set of a CEM iteration is kept. Skipped loudly
//! on a CPU without AVX512-BF16.
use hilewm::backend::cpu::CpuBackend;
use hilewm::backend::{CandShape, ChunkShape, Frames, Latents, Precision, WorldModel};
use hilewm::model::config::ModelConfig;
use hilewm::model::gemm_bf16;
use hilewm::model::init::random_params;
use hilewm::model::load::{model_file, LoadedWeights};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use hilewm::tensor::{assert_close, Floor};

const TOL: f32 = 2e-2;

/// max |a - b| / max |b| within the contract, every value finite (a NaN fails naming its
/// position).
fn check(what: &str, got: &[f32], want: &[f32]) -> f32 {
    let e = assert_close(&format!("{what}: bf16 vs f32"), got, want, Floor::OfScale(1.0), TOL as f64) as f32;
    eprintln!("{what}: bf16 vs f32 relative error {e:.2e} (tolerance {TOL:.0e})");
    e
}

fn skipped(test: &str) -> bool {
    !gemm_bf16::test_can_run(test)
}

/// Every call of both backends on the same inputs; `images` frames are encoded.
fn agree(name: &str, w: &LoadedWeights, images: usize) {
    let mut f32b = CpuBackend::with_precision(w, 2, Precision::F32).unwrap();
    let mut bf16b = CpuBackend::with_precision(w, 2, Precision::Bf16).unwrap();
    assert_eq!(bf16b.precision(), Precision::Bf16);
    let cfg = w.config.clone();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let s = cfg.encoder.image_size();
    // Smooth random images (a blurred checker of random colours), closer to rendered scenes
    // than per-pixel noise.
    let cell = (s / 8).max(1);
    let colours: Vec<u8> = (0..images * 64 * 3).map(|_| rng.random_range(0..=255)).collect();
    let data = (0..images * s * s * 3)
        .map(|i| {
            let (n, y, x, c) = (i / (s * s * 3), i / (s * 3) % s, i / 3 % s, i % 3);
            colours[((n * 8 + (y / cell).min(7)) * 8 + (x / cell).min(7)) * 3 + c]
        })
        .collect();
    let frames = Frames { count: images, height: s, width: s, data };
    let zf = f32b.encode(&frames).unwrap();
    let zb = bf16b.encode(&frames).unwrap();
    assert_eq!(zb.data, zf.data, "{name}: the encoder runs f32 at every precision");

    let d = cfg.latent_dim();
    let envs = images / 2;
    let ctx = Latents::new(envs, d, zf.data[..envs * d].to_vec()).unwrap();
    let goal = Latents::new(envs, d, zf.data[envs * d..2 * envs * d].to_vec()).unwrap();
    let shape = CandShape { envs, cands: 24, horizon: 5, dim: cfg.block_dim() };
    let acts: Vec<f32> = (0..shape.len()).map(|_| rng.random_range(-1.5f32..1.5)).collect();
    check(&format!("{name} low_rollout"), &bf16b.low_rollout(&ctx, &acts, shape).unwrap().data, &f32b.low_rollout(&ctx, &acts, shape).unwrap().data);
    check(&format!("{name} low_costs"), &bf16b.low_costs(&ctx, &goal, &acts, shape).unwrap(), &f32b.low_costs(&ctx, &goal, &acts, shape).unwrap());
    let Some(high) = &cfg.high else { return };
    let me = &high.macro_encoder;
    let cs = ChunkShape { batch: 6, max_len: me.max_seq_len.min(5), dim: me.input_dim };
    let chunks: Vec<f32> = (0..cs.batch * cs.max_len * cs.dim).map(|_| rng.random_range(-1.5f32..1.5)).collect();
    let lens: Vec<u32> = (0..cs.batch).map(|i| 1 + (i % cs.max_len) as u32).collect();
    check(&format!("{name} encode_macros"), &bf16b.encode_macros(&chunks, &lens, cs).unwrap(), &f32b.encode_macros(&chunks, &lens, cs).unwrap());
    let shape = CandShape { envs, cands: 24, horizon: 2, dim: me.latent_dim };
    let macros: Vec<f32> = (0..shape.len()).map(|_| rng.random_range(-1.5f32..1.5)).collect();
    check(&format!("{name} high_rollout"), &bf16b.high_rollout(&ctx, &macros, shape).unwrap().data, &f32b.high_rollout(&ctx, &macros, shape).unwrap().data);
    check(&format!("{name} high_costs"), &bf16b.high_costs(&ctx, &goal, &macros, shape).unwrap(), &f32b.high_costs(&ctx, &goal, &macros, shape).unwrap());
}

#[test]
fn bf16_agrees_with_f32_on_the_shipped_hilewm() {
    if skipped("bf16_agrees_with_f32_on_the_shipped_hilewm") {
        return;
    }
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/pusht/hilewm.safetensors");
    agree("shipped Hi-LeWM", &LoadedWeights::load(&path).unwrap(), 8);
}

#[test]
fn bf16_agrees_with_f32_at_the_published_size() {
    if skipped("bf16_agrees_with_f32_at_the_published_size") {
        return;
    }
    let cfg = ModelConfig::hilewm_pusht();
    let w = LoadedWeights::from_file(&model_file(&cfg, &random_params(&cfg, 5), false).unwrap(), cfg).unwrap();
    agree("random Hi-LeWM, published size", &w, 4);
}

#[test]
fn a_bf16_row_does_not_depend_on_the_rows_beside_it() {
    // The planners' exact savings drop rows (solved envs, repeated candidates): a candidate's
    // cost must be the same whether it is planned alone or in a batch.
    if skipped("a_bf16_row_does_not_depend_on_the_rows_beside_it") {
        return;
    }
    let cfg = ModelConfig::tiny();
    let w = LoadedWeights::from_file(&model_file(&cfg, &random_params(&cfg, 9), false).unwrap(), cfg.clone()).unwrap();
    let mut be = CpuBackend::with_precision(&w, 1, Precision::Bf16).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let d = cfg.latent_dim();
    let ctx = Latents::new(1, d, (0..d).map(|_| rng.random_range(-1.0f32..1.0)).collect()).unwrap();
    let goal = Latents::new(1, d, (0..d).map(|_| rng.random_range(-1.0f32..1.0)).collect()).unwrap();
    let shape = CandShape { envs: 1, cands: 40, horizon: 3, dim: cfg.block_dim() };
    let acts: Vec<f32> = (0..shape.len()).map(|_| rng.random_range(-1.5f32..1.5)).collect();
    let all = be.low_costs(&ctx, &goal, &acts, shape).unwrap();
    let one = CandShape { cands: 1, ..shape };
    let per = one.len();
    for c in [0, 17, 39] {
        let alone = be.low_costs(&ctx, &goal, &acts[c * per..(c + 1) * per], one).unwrap();
        assert_eq!(alone[0].to_bits(), all[c].to_bits(), "candidate {c}");
    }
}


#[test]
fn bf16_keeps_the_elites_of_a_cem_iteration_on_rendered_scenes() {
    // Success depends on which candidates rank best, which the relative error of the costs
    // (dominated by the distance to the goal) does not show: the 30 best of 300 candidates of
    // rendered start / goal scenes, bf16 against f32.
    if skipped("bf16_keeps_the_elites_of_a_cem_iteration_on_rendered_scenes") {
        return;
    }
    use hilewm::env::pusht::{Renderer, State};
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/pusht/hilewm.safetensors");
    let w = LoadedWeights::load(&path).unwrap();
    let cfg = w.config.clone();
    let mut f32b = CpuBackend::with_precision(&w, 2, Precision::F32).unwrap();
    let mut bf16b = CpuBackend::with_precision(&w, 2, Precision::Bf16).unwrap();
    let s = cfg.encoder.image_size();
    let r = Renderer::new(s).unwrap();
    // (start, goal) pairs: agent x, y, block x, y, angle, agent velocity.
    let pairs = [
        ([200.0, 150.0, 256.0, 300.0, 0.3, 0.0, 0.0], [260.0, 200.0, 290.0, 320.0, 0.6, 0.0, 0.0]),
        ([100.0, 400.0, 180.0, 250.0, -1.0, 0.0, 0.0], [150.0, 350.0, 200.0, 260.0, -0.7, 0.0, 0.0]),
        ([350.0, 100.0, 300.0, 200.0, 2.0, 0.0, 0.0], [330.0, 160.0, 310.0, 240.0, 2.4, 0.0, 0.0]),
    ];
    let envs = pairs.len();
    let mut data = Vec::new();
    for (a, _) in &pairs {
        data.extend(r.render(&State(*a)));
    }
    for (_, g) in &pairs {
        data.extend(r.render(&State(*g)));
    }
    let z = f32b.encode(&Frames { count: 2 * envs, height: s, width: s, data }).unwrap();
    let d = cfg.latent_dim();
    let ctx = Latents::new(envs, d, z.data[..envs * d].to_vec()).unwrap();
    let goal = Latents::new(envs, d, z.data[envs * d..].to_vec()).unwrap();
    let (n, k) = (300, 30);
    let shape = CandShape { envs, cands: n, horizon: 5, dim: cfg.block_dim() };
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let acts: Vec<f32> = (0..shape.len()).map(|_| rng.random_range(-1.0f32..1.0) + rng.random_range(-1.0f32..1.0)).collect();
    let cf = f32b.low_costs(&ctx, &goal, &acts, shape).unwrap();
    let cb = bf16b.low_costs(&ctx, &goal, &acts, shape).unwrap();
    let best = |c: &[f32]| {
        let mut i: Vec<usize> = (0..n).collect();
        i.sort_by(|a, b| c[*a].total_cmp(&c[*b]));
        i.truncate(k);
        i
    };
    for e in 0..envs {
        let (f, b) = (best(&cf[e * n..(e + 1) * n]), best(&cb[e * n..(e + 1) * n]));
        let kept = f.iter().filter(|i| b.contains(i)).count();
        eprintln!("scene {e}: bf16 keeps {kept} of f32's {k} elites");
        assert!(kept >= k - 3, "scene {e}: bf16 keeps only {kept} of f32's {k} elites");
    }
}
