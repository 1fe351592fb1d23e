//! Engine: weight files, configs, the CPU reference math and its exact savings.
use hilewm::backend::cpu::CpuBackend;
use hilewm::backend::{CandShape, ChunkShape, Frames, Latents, WorldModel};
use hilewm::model::config::{Layout, ModelConfig};
use hilewm::model::init::random_params;
use hilewm::model::names::{expected_tensors, param_counts};
use hilewm::model::predictor::Savings;
use hilewm::tensor::{assert_close, Floor};
use hilewm::weights::{sha256_hex, Entry, TensorFile};
use hilewm::model::load::{config_of, model_file, LoadedWeights, ModelSource};
use hilewm::Error;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn tmp(name: &str) -> std::path::PathBuf {
    // Cleared once per process: a recycled process id may find an earlier run's files here.
    static FRESH: std::sync::Once = std::sync::Once::new();
    let dir = std::env::temp_dir().join(format!("hilewm-engine-{}", std::process::id()));
    FRESH.call_once(|| {
        let _ = std::fs::remove_dir_all(&dir);
    });
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn tiny_file() -> TensorFile {
    let cfg = ModelConfig::tiny();
    model_file(&cfg, &random_params(&cfg, 7), false).unwrap()
}

fn tiny_backend() -> CpuBackend {
    CpuBackend::new(&LoadedWeights::from_file(&tiny_file(), ModelConfig::tiny()).unwrap(), 2).unwrap()
}

fn randn(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-1.5f32..1.5)).collect()
}

fn total(cfg: &ModelConfig, modules: &[&str]) -> usize {
    param_counts(&expected_tensors(cfg)).iter().filter(|(m, _)| modules.contains(&m.as_str())).map(|(_, c)| c).sum()
}

#[test]
fn published_parameter_counts() {
    let l = ModelConfig::lewm_pusht();
    let counts = param_counts(&expected_tensors(&l));
    let get = |m: &str| counts.iter().find(|(n, _)| n == m).unwrap().1;
    assert_eq!(get("encoder"), 5_501_376);
    assert_eq!(get("predictor"), 10_791_360);
    assert_eq!(get("action_encoder"), 156_206);
    assert_eq!(get("projector"), 792_768);
    assert_eq!(get("pred_proj"), 792_768);
    assert_eq!(counts.iter().map(|(_, c)| c).sum::<usize>(), 18_034_478);
    let h = ModelConfig::hilewm_pusht();
    assert_eq!(total(&h, &["high_predictor", "high_pred_proj", "latent_action_encoder", "macro_to_condition"]), 12_491_936);
}

#[test]
fn config_json_round_trip() {
    for cfg in [ModelConfig::lewm_pusht(), ModelConfig::hilewm_pusht(), ModelConfig::tiny()] {
        assert_eq!(ModelConfig::from_json(&cfg.to_json()).unwrap(), cfg);
    }
}

#[test]
fn upstream_config_json_parses() {
    let v: serde_json::Value = serde_json::from_str(
        r#"{"_target_": "stable_worldmodel.wm.lewm.LeWM",
            "encoder": {"_target_": "stable_worldmodel.wm.utils.vit_hf", "size": "tiny", "patch_size": 14, "image_size": 224, "pretrained": false},
            "predictor": {"_target_": "module.ARPredictor", "num_frames": 3, "input_dim": 192, "hidden_dim": 192, "output_dim": 192, "depth": 6, "heads": 16, "mlp_dim": 2048, "dim_head": 64, "dropout": 0.1, "emb_dropout": 0.0},
            "action_encoder": {"input_dim": 10, "emb_dim": 192},
            "projector": {"input_dim": 192, "output_dim": 192, "hidden_dim": 2048, "norm_fn": {"_target_": "torch.nn.BatchNorm1d"}},
            "pred_proj": {"input_dim": 192, "output_dim": 192, "hidden_dim": 2048}}"#,
    )
    .unwrap();
    assert_eq!(ModelConfig::from_json(&v).unwrap(), ModelConfig::lewm_pusht());
}

#[test]
fn bad_configs_name_the_problem() {
    let mut v = ModelConfig::tiny().to_json();
    v["predictor_missing"] = serde_json::json!(1);
    v.as_object_mut().unwrap().remove("low_predictor");
    let e = ModelConfig::from_json(&v).unwrap_err().to_string();
    assert!(e.contains("missing 'low_predictor'"), "{e}");
    let mut v = ModelConfig::tiny().to_json();
    v["low_predictor"]["depth"] = serde_json::json!("six");
    let e = ModelConfig::from_json(&v).unwrap_err().to_string();
    assert!(e.contains("low_predictor.depth"), "{e}");
    let mut v = ModelConfig::tiny().to_json();
    v["encoder"]["patch_size"] = serde_json::json!(5);
    let e = ModelConfig::from_json(&v).unwrap_err().to_string();
    assert!(e.contains("not a multiple of patch_size"), "{e}");
    assert!(ModelConfig::preset("nope").unwrap_err().to_string().contains("unknown model preset"));
}

#[test]
fn weights_round_trip_f32_and_f16() {
    let cfg = ModelConfig::tiny();
    let params = random_params(&cfg, 3);
    for f16 in [false, true] {
        let p = tmp(&format!("rt-{f16}.safetensors"));
        model_file(&cfg, &params, f16).unwrap().write(&p).unwrap();
        let w = LoadedWeights::load(&p).unwrap();
        assert_eq!(w.config, cfg);
        for (k, t) in &params {
            if f16 {
                assert_close(k, &w.params[k].data, &t.data, Floor::Abs(1e-2), 1e-3);
            } else {
                assert_eq!(w.params[k].data, t.data, "{k}: f32 round-trips exactly");
            }
        }
    }
}

#[test]
fn transformers5_vit_names_and_bf16_load() {
    let f = tiny_file();
    let mut g = TensorFile::new();
    g.metadata = f.metadata.clone();
    for (k, e) in &f.tensors {
        let k2 = k
            .replace("encoder.encoder.layer.", "encoder.layers.")
            .replace("attention.attention.query", "attention.q_proj")
            .replace("attention.attention.key", "attention.k_proj")
            .replace("attention.attention.value", "attention.v_proj")
            .replace("attention.output.dense", "attention.o_proj")
            .replace("intermediate.dense", "mlp.fc1")
            .replace(".output.dense", ".mlp.fc2");
        let t = e.to_f32(k).unwrap();
        let bytes = t.data.iter().flat_map(|v| half::bf16::from_f32(*v).to_le_bytes()).collect();
        g.insert(k2, Entry { dtype: safetensors::Dtype::BF16, shape: e.shape.clone(), bytes });
    }
    assert!(g.tensors.keys().any(|k| k.contains("q_proj")));
    LoadedWeights::from_file(&g, ModelConfig::tiny()).unwrap();
}

#[test]
fn validation_reports_every_problem_by_name() {
    let mut f = tiny_file();
    f.tensors.remove("projector.net.3.bias");
    f.tensors.insert("extra.weight".into(), Entry::from_f32(vec![1], &[0.0]));
    f.tensors.insert("low_predictor.pos_embedding".into(), Entry::from_f32(vec![1, 2, 32], &[0.0; 64]));
    f.tensors.insert("macro_to_condition.bias".into(), Entry::from_i64(vec![32], &[0; 32]));
    let mut nan = vec![0.0f32; 32];
    nan[5] = f32::NAN;
    f.tensors.insert("encoder.layernorm.bias".into(), Entry::from_f32(vec![32], &nan));
    f.tensors.insert("projector.net.1.num_batches_tracked".into(), Entry::from_i64(vec![], &[10]));
    let e = match LoadedWeights::from_file(&f, ModelConfig::tiny()) {
        Err(e @ Error::Validation { .. }) => e.to_string(),
        other => panic!("expected a validation error, got {:?}", other.err()),
    };
    for needle in [
        "missing: 'projector.net.3.bias'",
        "unexpected: 'extra.weight'",
        "wrong shape: 'low_predictor.pos_embedding' is [1, 2, 32], expected [1, 3, 32]",
        "wrong dtype: 'macro_to_condition.bias'",
        "non-finite: 'encoder.layernorm.bias' holds NaN at flat index 5",
        "5 problems",
    ] {
        assert!(e.contains(needle), "'{needle}' not in:\n{e}");
    }
}

#[test]
fn mismatched_config_is_a_validation_error() {
    let f = tiny_file();
    let mut cfg = ModelConfig::tiny();
    cfg.predictor.depth = 2;
    let e = LoadedWeights::from_file(&f, cfg).err().unwrap().to_string();
    assert!(e.contains("missing: 'low_predictor.transformer.layers.1.attn.to_qkv.weight'"), "{e}");
}

#[test]
fn corrupt_and_truncated_files_are_clear_errors() {
    let p = tmp("good.safetensors");
    tiny_file().write(&p).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    let cut = tmp("cut.safetensors");
    std::fs::write(&cut, &bytes[..bytes.len() - 100]).unwrap();
    let e = LoadedWeights::load(&cut).err().unwrap().to_string();
    assert!(e.contains("cut.safetensors") && e.contains("not a valid safetensors"), "{e}");
    let junk = tmp("junk.safetensors");
    std::fs::write(&junk, b"\xff\xff\xff\xff\x00\x00\x00\x00{not json").unwrap();
    let e = LoadedWeights::load(&junk).err().unwrap().to_string();
    assert!(e.contains("junk.safetensors") && e.contains("not a valid safetensors"), "{e}");
    let tiny = tmp("tiny.safetensors");
    std::fs::write(&tiny, b"abc").unwrap();
    assert!(LoadedWeights::load(&tiny).err().unwrap().to_string().contains("too short"));
    let e = LoadedWeights::load(tmp("absent.safetensors")).err().unwrap().to_string();
    assert!(e.contains("absent.safetensors"), "{e}");
    // No config anywhere.
    let mut f = tiny_file();
    f.metadata.clear();
    let nc = tmp("noconfig/w.safetensors");
    std::fs::create_dir_all(nc.parent().unwrap()).unwrap();
    f.write(&nc).unwrap();
    assert!(LoadedWeights::load(&nc).err().unwrap().to_string().contains("no 'config'"));
    // ...but a config.json beside it works.
    std::fs::write(nc.with_file_name("config.json"), ModelConfig::tiny().to_json().to_string()).unwrap();
    LoadedWeights::load(&nc).unwrap();
}

/// Bit patterns, so that equality also holds for -0.0 and NaN.
fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// docs/models.md 1.6: "each saving leaves every number as it is": bit for bit.
#[test]
fn savings_change_no_number() {
    let mut on = tiny_backend();
    let mut off = tiny_backend();
    off.savings = Savings::NONE;
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let d = 32;
    let ctx = Latents::new(2, d, randn(&mut rng, 2 * d)).unwrap();
    let goal = Latents::new(2, d, randn(&mut rng, 2 * d)).unwrap();
    for h in [1, 2, 3, 5, 7] {
        let shape = CandShape { envs: 2, cands: 5, horizon: h, dim: 10 };
        let a = randn(&mut rng, shape.len());
        let c1 = on.low_costs(&ctx, &goal, &a, shape).unwrap();
        let c0 = off.low_costs(&ctx, &goal, &a, shape).unwrap();
        assert_eq!(bits(&c1), bits(&c0), "low h={h}");
        let shape = CandShape { envs: 2, cands: 5, horizon: h, dim: 8 };
        let m = randn(&mut rng, shape.len());
        let z1 = on.high_rollout(&ctx, &m, shape).unwrap();
        let z0 = off.high_rollout(&ctx, &m, shape).unwrap();
        assert_eq!(bits(&z1.data), bits(&z0.data), "high h={h}");
    }
    // Each saving alone, too.
    for sv in [
        Savings { reuse_kv: true, ..Savings::NONE },
        Savings { last_token_tail: true, ..Savings::NONE },
        Savings { cache_modulation: true, ..Savings::NONE },
        Savings { first_token_value: true, ..Savings::NONE },
    ] {
        let mut one = tiny_backend();
        one.savings = sv;
        let shape = CandShape { envs: 2, cands: 3, horizon: 5, dim: 10 };
        let a = randn(&mut rng, shape.len());
        let r = one.low_rollout(&ctx, &a, shape).unwrap();
        let r0 = off.low_rollout(&ctx, &a, shape).unwrap();
        assert_eq!(bits(&r.data), bits(&r0.data), "{sv:?}");
    }
}

#[test]
fn mlp_row_chunks_change_no_number() {
    // A wide MLP makes the predictor's L2-sized MLP chunks 24 rows: one block of 21
    // candidates x 3 window tokens spans several chunks, one candidate per block spans one.
    let mut cfg = ModelConfig::tiny();
    cfg.predictor.mlp_dim = 8192;
    let f = model_file(&cfg, &random_params(&cfg, 3), false).unwrap();
    let w = LoadedWeights::from_file(&f, cfg).unwrap();
    let mut a = CpuBackend::new(&w, 1).unwrap();
    a.block = 1;
    let mut b = CpuBackend::new(&w, 1).unwrap();
    b.block = 1000;
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let ctx = Latents::new(3, 32, randn(&mut rng, 96)).unwrap();
    let shape = CandShape { envs: 3, cands: 7, horizon: 5, dim: 10 };
    let acts = randn(&mut rng, shape.len());
    assert_eq!(a.low_rollout(&ctx, &acts, shape).unwrap(), b.low_rollout(&ctx, &acts, shape).unwrap());
}

#[test]
fn batching_changes_no_number() {
    let mut a = tiny_backend();
    a.block = 1;
    let mut b = tiny_backend();
    b.block = 1000;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let ctx = Latents::new(3, 32, randn(&mut rng, 96)).unwrap();
    let shape = CandShape { envs: 3, cands: 7, horizon: 4, dim: 10 };
    let acts = randn(&mut rng, shape.len());
    assert_eq!(a.low_rollout(&ctx, &acts, shape).unwrap(), b.low_rollout(&ctx, &acts, shape).unwrap());
    // Env e's candidates only see env e's context: one env alone gives the same numbers.
    let one = CandShape { envs: 1, ..shape };
    let ctx1 = Latents::new(1, 32, ctx.row(1).to_vec()).unwrap();
    let acts1 = &acts[one.len()..2 * one.len()];
    let all = a.low_rollout(&ctx, &acts, shape).unwrap();
    assert_eq!(a.low_rollout(&ctx1, acts1, one).unwrap().data, all.data[7 * 32..14 * 32]);
}

#[test]
fn bad_calls_are_clear_errors() {
    let mut be = tiny_backend();
    let ctx = Latents::new(2, 32, vec![0.0; 64]).unwrap();
    let ok = CandShape { envs: 2, cands: 3, horizon: 2, dim: 10 };
    let e = be.low_costs(&ctx, &ctx, &[], CandShape { cands: 0, ..ok }).unwrap_err().to_string();
    assert!(e.contains("empty"), "{e}");
    let e = be.low_costs(&ctx, &ctx, &vec![0.0; ok.len() - 1], ok).unwrap_err().to_string();
    assert!(e.contains("candidates"), "{e}");
    let e = be.low_costs(&ctx, &ctx, &vec![0.0; 2 * 3 * 2 * 9], CandShape { dim: 9, ..ok }).unwrap_err().to_string();
    assert!(e.contains("width 9"), "{e}");
    let mut nan = vec![0.0; ok.len()];
    nan[3] = f32::NAN;
    assert!(be.low_costs(&ctx, &ctx, &nan, ok).unwrap_err().to_string().contains("not finite"));
    let e = be.encode(&Frames { count: 1, height: 20, width: 20, data: vec![0; 1200] }).unwrap_err().to_string();
    assert!(e.contains("frames"), "{e}");
    let e = be.encode(&Frames { count: 0, height: 28, width: 28, data: vec![] }).unwrap_err().to_string();
    assert!(e.contains("empty batch of frames"), "{e}");
    let cs = ChunkShape { batch: 2, max_len: 3, dim: 10 };
    let e = be.encode_macros(&[0.0; 60], &[1, 4], cs).unwrap_err().to_string();
    assert!(e.contains("length 4"), "{e}");
    let e = be.encode_macros(&vec![0.0; 2 * 16 * 10], &[1, 1], ChunkShape { max_len: 16, ..cs }).unwrap_err().to_string();
    assert!(e.contains("max_seq_len"), "{e}");
    // A LeWM-only model has no high level.
    let cfg = ModelConfig { high: None, layout: hilewm::model::config::Layout::Lewm, ..ModelConfig::tiny() };
    let f = model_file(&cfg, &random_params(&cfg, 1), false).unwrap();
    let mut lewm = CpuBackend::new(&LoadedWeights::from_file(&f, cfg).unwrap(), 1).unwrap();
    let e = lewm.high_costs(&ctx, &ctx, &[0.0; 16], CandShape { envs: 2, cands: 1, horizon: 1, dim: 8 }).unwrap_err().to_string();
    assert!(e.contains("no high level"), "{e}");
}

#[test]
fn padding_beyond_length_is_ignored_by_g() {
    let mut be = tiny_backend();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut chunks = randn(&mut rng, 2 * 6 * 10);
    let lens = [3u32, 6];
    let a = be.encode_macros(&chunks, &lens, ChunkShape { batch: 2, max_len: 6, dim: 10 }).unwrap();
    for v in &mut chunks[3 * 10..6 * 10] {
        *v = 99.0;
    }
    let b = be.encode_macros(&chunks, &lens, ChunkShape { batch: 2, max_len: 6, dim: 10 }).unwrap();
    assert_eq!(a, b);
}

#[test]
fn erf_is_accurate_to_a_few_ulp() {
    let mut worst = 0.0f64;
    for i in -60000..=60000 {
        let x = i as f32 / 10000.0;
        worst = worst.max((hilewm::model::ops::erf(x) as f64 - libm::erf(x as f64)).abs());
    }
    assert!(worst < 5e-7, "max abs error {worst:e}");
}

// ----- split Hi-LeWM files: the high level alone, naming the LeWM file it completes -----

const HIGH_LEVEL: [&str; 4] = ["high_predictor.", "high_pred_proj.", "latent_action_encoder.", "macro_to_condition."];

fn fixture(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tiny").join(name)
}

/// The whole Hi-LeWM fixture cut into `dir/lewm.safetensors` (its low level, LeWM names and
/// config) and `dir/hi/hilewm.safetensors` (its high level, naming `../lewm.safetensors`).
/// `edit_low` changes the LeWM file before its digest is recorded. Returns the Hi-LeWM path.
fn split_fixture(dir: &str, edit_low: impl FnOnce(&mut TensorFile)) -> std::path::PathBuf {
    let whole = TensorFile::read(fixture("model.safetensors")).unwrap();
    let cfg = LoadedWeights::load(fixture("model.safetensors")).unwrap().config;
    let lewm_cfg = ModelConfig { layout: Layout::Lewm, high: None, ..cfg };
    let (mut low, mut high) = (TensorFile::new(), TensorFile::new());
    for (k, e) in &whole.tensors {
        if HIGH_LEVEL.iter().any(|p| k.starts_with(p)) {
            high.insert(k.clone(), e.clone());
        } else {
            let k = k.strip_prefix("low_").unwrap_or(k);
            low.insert(k.to_string(), e.clone());
        }
    }
    low.metadata.insert("config".into(), lewm_cfg.to_json().to_string());
    edit_low(&mut low);
    let low_path = tmp(&format!("{dir}/lewm.safetensors"));
    std::fs::create_dir_all(low_path.parent().unwrap().join("hi")).unwrap();
    low.write(&low_path).unwrap();
    high.metadata = whole.metadata.clone();
    high.metadata.insert("low_level_file".into(), "../lewm.safetensors".into());
    high.metadata.insert("low_level_sha256".into(), sha256_hex(&std::fs::read(&low_path).unwrap()));
    let hi_path = low_path.with_file_name("hi/hilewm.safetensors");
    high.write(&hi_path).unwrap();
    hi_path
}

fn hilewm_cli(args: &[&std::ffi::OsStr]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_hilewm")).args(args).output().unwrap()
}

fn load_err(path: &std::path::Path) -> String {
    LoadedWeights::load(path).err().expect("an error").to_string()
}

#[test]
fn split_hilewm_loads_and_runs_like_the_whole_file() {
    let hi = split_fixture("split-ok", |_| {});
    let (a, b) = (LoadedWeights::load(fixture("model.safetensors")).unwrap(), LoadedWeights::load(&hi).unwrap());
    assert_eq!(a.config, b.config);
    assert_eq!(a.dtypes, b.dtypes);
    assert_eq!(a.params.len(), b.params.len());
    for (k, t) in &a.params {
        assert_eq!((&t.shape, &t.data), (&b.params[k].shape, &b.params[k].data), "{k}");
    }
    let src = ModelSource::read(&hi).unwrap();
    assert_eq!(src.files(), [hi.as_path(), hi.parent().unwrap().join("../lewm.safetensors").as_path()]);
    // `hilewm forward` on the pair writes the same bytes as on the whole file.
    let mut outs = Vec::new();
    for (w, out) in [(fixture("model.safetensors"), tmp("split-ok/whole-out.safetensors")), (hi.clone(), tmp("split-ok/split-out.safetensors"))] {
        let o = hilewm_cli(&["forward".as_ref(), "--weights".as_ref(), w.as_os_str(), "--inputs".as_ref(),
            fixture("inputs.safetensors").as_os_str(), "--out".as_ref(), out.as_os_str(), "--threads".as_ref(), "1".as_ref()]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        outs.push(std::fs::read(&out).unwrap());
    }
    assert!(outs[0] == outs[1], "forward outputs differ between the whole file and the split pair");
    let o = hilewm_cli(&["inspect".as_ref(), hi.as_os_str()]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success() && text.contains("low level: ") && text.contains("validation: ok"), "{text}");
}

#[test]
fn split_hilewm_with_a_changed_missing_or_foreign_lewm_is_a_clear_error() {
    // Changed after the Hi-LeWM file was written: the digests differ.
    let hi = split_fixture("split-changed", |_| {});
    let low = hi.parent().unwrap().join("../lewm.safetensors");
    let recorded = sha256_hex(&std::fs::read(&low).unwrap());
    let mut f = TensorFile::read(&low).unwrap();
    f.insert("projector.net.0.bias", Entry::from_f32(vec![64], &[0.5; 64]));
    f.write(&low).unwrap();
    let now = sha256_hex(&std::fs::read(&low).unwrap());
    let e = load_err(&hi);
    for needle in ["hilewm.safetensors", "lewm.safetensors", recorded.as_str(), now.as_str()] {
        assert!(e.contains(needle), "'{needle}' not in: {e}");
    }
    // Missing.
    std::fs::remove_file(&low).unwrap();
    let e = load_err(&hi);
    assert!(e.contains("hilewm.safetensors") && e.contains("lewm.safetensors") && e.contains("cannot be read"), "{e}");
    // Another LeWM (other config), digest recorded: not this Hi-LeWM's low level.
    let hi = split_fixture("split-foreign", |f| {
        let mut cfg = config_of(f, std::path::Path::new("lewm.safetensors")).unwrap();
        cfg.history = 1;
        f.metadata.insert("config".into(), cfg.to_json().to_string());
    });
    let e = load_err(&hi);
    assert!(e.contains("is not the low level of") && e.contains("differs in history_size"), "{e}");
    // A referenced digest without a file name, and a whole Hi-LeWM file as the low level.
    let mut f = TensorFile::read(&hi).unwrap();
    f.metadata.remove("low_level_file");
    f.write(&hi).unwrap();
    assert!(load_err(&hi).contains("has 'low_level_sha256' but no 'low_level_file'"));
    let low = hi.parent().unwrap().join("../lewm.safetensors");
    std::fs::copy(fixture("model.safetensors"), &low).unwrap();
    f.metadata.insert("low_level_file".into(), "../lewm.safetensors".into());
    f.metadata.insert("low_level_sha256".into(), sha256_hex(&std::fs::read(&low).unwrap()));
    f.write(&hi).unwrap();
    assert!(load_err(&hi).contains("is a Hi-LeWM file"), "{}", load_err(&hi));
}

#[test]
fn split_hilewm_reports_every_tensor_problem_by_file() {
    let hi = split_fixture("split-bad", |f| {
        f.tensors.remove("predictor.pos_embedding");
        f.insert("low_predictor.pos_embedding", Entry::from_f32(vec![1, 3, 32], &[0.0; 96]));
    });
    let mut f = TensorFile::read(&hi).unwrap();
    f.tensors.remove("macro_to_condition.bias");
    f.insert("encoder.layernorm.bias", Entry::from_f32(vec![32], &[0.0; 32]));
    f.write(&hi).unwrap();
    let e = load_err(&hi);
    for needle in [
        "lewm.safetensors: missing: 'predictor.pos_embedding'",
        "lewm.safetensors: unexpected: 'low_predictor.pos_embedding'",
        "hilewm.safetensors: missing: 'macro_to_condition.bias'",
        "hilewm.safetensors: unexpected: 'encoder.layernorm.bias'",
        "4 problems",
    ] {
        assert!(e.contains(needle), "'{needle}' not in:\n{e}");
    }
}

/// The tiny fixture cut into `dir/m.safetensors` and shards `m.shard-1/2.safetensors` (every
/// third tensor in each), as `train/ship_weights.py --max-file-mib` writes it.
fn sharded_fixture(dir: &str) -> std::path::PathBuf {
    let whole = TensorFile::read(fixture("model.safetensors")).unwrap();
    let main = tmp(&format!("{dir}/m.safetensors"));
    std::fs::create_dir_all(main.parent().unwrap()).unwrap();
    let mut parts = [TensorFile::new(), TensorFile::new(), TensorFile::new()];
    for (i, (k, e)) in whole.tensors.iter().enumerate() {
        parts[i % 3].insert(k.clone(), e.clone());
    }
    let mut list = vec![];
    for (i, part) in parts.iter_mut().enumerate().skip(1) {
        part.metadata.insert("shard_of".into(), "m.safetensors".into());
        let p = main.with_file_name(format!("m.shard-{i}.safetensors"));
        part.write(&p).unwrap();
        list.push(serde_json::json!({"file": format!("m.shard-{i}.safetensors"), "sha256": sha256_hex(&std::fs::read(&p).unwrap())}));
    }
    parts[0].metadata = whole.metadata.clone();
    parts[0].metadata.insert("shard_files".into(), serde_json::Value::Array(list).to_string());
    parts[0].write(&main).unwrap();
    main
}

#[test]
fn sharded_file_loads_like_the_whole_file_and_checks_its_shards() {
    let main = sharded_fixture("sharded");
    let (a, b) = (LoadedWeights::load(fixture("model.safetensors")).unwrap(), LoadedWeights::load(&main).unwrap());
    assert_eq!(a.config, b.config);
    assert_eq!(a.params.len(), b.params.len());
    for (k, t) in &a.params {
        assert_eq!(&t.data, &b.params[k].data, "{k}");
    }
    let src = ModelSource::read(&main).unwrap();
    assert_eq!(src.files().len(), 3);
    let o = hilewm_cli(&["inspect".as_ref(), main.as_os_str()]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success() && text.contains("m.shard-2.safetensors") && text.contains("validation: ok"), "{text}");
    // A shard alone, a changed shard, a missing shard.
    let shard = main.with_file_name("m.shard-1.safetensors");
    let e = load_err(&shard);
    assert!(e.contains("is a shard of m.safetensors"), "{e}");
    let mut f = TensorFile::read(&shard).unwrap();
    let k = f.tensors.keys().next().unwrap().clone();
    let mut changed = f.tensors[&k].clone();
    changed.bytes[0] ^= 1;
    f.insert(k, changed);
    f.write(&shard).unwrap();
    let e = load_err(&main);
    assert!(e.contains("m.shard-1.safetensors has sha256") && e.contains("not the recorded"), "{e}");
    std::fs::remove_file(&shard).unwrap();
    let e = load_err(&main);
    assert!(e.contains("m.shard-1.safetensors cannot be read"), "{e}");
}
