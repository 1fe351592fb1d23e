//! The VQ macro encoder outside the parity fixture: its CLI outputs (`inspect`, `forward`
//! with the chosen codes), config checks that name the bad field, and the seam's code calls.
use crate::fixture_support;
use hilewm::backend::cpu::CpuBackend;
use hilewm::backend::{ChunkShape, WorldModel};
use hilewm::model::config::{ModelConfig, VqConfig};
use hilewm::model::init::random_params;
use hilewm::model::load::{model_file, LoadedWeights};
use hilewm::weights::TensorFile;
use serde_json::json;

fn hilewm_cli(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_hilewm")).args(args).output().unwrap()
}

fn tiny_vq() -> ModelConfig {
    let mut c = ModelConfig::tiny();
    c.high.as_mut().unwrap().macro_encoder.vq = Some(VqConfig { codebook_size: 5, code_dim: 8 });
    c
}

#[test]
fn inspect_names_the_codebook_and_forward_writes_the_codes() {
    let dir = fixture_support::dir("tiny-vq");
    let model = dir.join("model.safetensors");
    let o = hilewm_cli(&["inspect", model.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success() && text.contains("macro codebook (VQ): 16 codes x 8") && text.contains("validation: ok"), "{text}");
    let out = std::env::temp_dir().join(format!("hilewm-vq-forward-{}.safetensors", std::process::id()));
    let _ = std::fs::remove_file(&out);
    let o = hilewm_cli(&["forward", "--weights", model.to_str().unwrap(), "--inputs", dir.join("inputs.safetensors").to_str().unwrap(), "--out", out.to_str().unwrap(), "--threads", "1"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let got = TensorFile::read(&out).unwrap();
    let want = TensorFile::read(dir.join("expected.safetensors")).unwrap();
    assert_eq!(got.get("macro_codes").unwrap().to_i64("c").unwrap(), want.get("macro_codes").unwrap().to_i64("c").unwrap());
    // The quantized latents are exactly the chosen codebook rows.
    let file = TensorFile::read(&model).unwrap();
    let cb = file.f32("latent_action_encoder.codebook.weight").unwrap().data;
    let lat = got.f32("macro_latents").unwrap().data;
    for (i, c) in got.get("macro_codes").unwrap().to_i64("c").unwrap().iter().enumerate() {
        assert_eq!(&lat[i * 8..(i + 1) * 8], &cb[*c as usize * 8..(*c as usize + 1) * 8], "chunk {i}");
    }
    std::fs::remove_file(&out).unwrap();
}

#[test]
fn bad_vq_configs_name_the_problem() {
    let cases = [
        (json!({"codebook_size": 16, "code_dim": 7}), "latent_action_encoder.vq.code_dim 7 != latent_dim 8"),
        (json!({"codebook_size": 0, "code_dim": 8}), "latent_action_encoder.vq.codebook_size must be >= 1"),
        (json!({"code_dim": 8}), "missing 'latent_action_encoder.vq.codebook_size'"),
        (json!(16), "'latent_action_encoder.vq' must be an object"),
        (json!({"codebook_size": 2_000_000, "code_dim": 8}), "latent_action_encoder.vq.codebook_size = 2000000"),
    ];
    for (vq, needle) in cases {
        let mut v = ModelConfig::tiny().to_json();
        v["latent_action_encoder"]["vq"] = vq;
        let e = ModelConfig::from_json(&v).unwrap_err().to_string();
        assert!(e.contains(needle), "{needle}: {e}");
    }
    let v = tiny_vq().to_json();
    assert_eq!(v["latent_action_encoder"]["vq"], json!({"codebook_size": 5, "code_dim": 8}));
    assert_eq!(ModelConfig::from_json(&v).unwrap(), tiny_vq());
}

#[test]
fn a_vq_file_without_its_codebook_is_rejected_by_name() {
    let cfg = tiny_vq();
    let mut params = random_params(&cfg, 3);
    params.remove("latent_action_encoder.codebook.weight");
    let file = model_file(&ModelConfig::tiny(), &params, false).unwrap();
    let e = LoadedWeights::from_file(&file, cfg).err().expect("an error").to_string();
    assert!(e.contains("latent_action_encoder.codebook.weight"), "{e}");
}

#[test]
fn codes_through_the_seam() {
    let cfg = tiny_vq();
    let w = LoadedWeights::from_file(&model_file(&cfg, &random_params(&cfg, 4), false).unwrap(), cfg).unwrap();
    let mut be = CpuBackend::new(&w, 2).unwrap();
    let cb = be.macro_codebook().expect("a codebook");
    assert_eq!((cb.size, cb.dim), (5, 8));
    let shape = ChunkShape { batch: 7, max_len: 4, dim: 10 };
    let chunks: Vec<f32> = (0..7 * 4 * 10).map(|i| ((i * 37 % 23) as f32 - 11.0) / 7.0).collect();
    let lens = [4, 1, 2, 3, 4, 4, 2];
    let q = be.encode_macro_codes(&chunks, &lens, shape).unwrap();
    assert_eq!(q.latents, be.encode_macros(&chunks, &lens, shape).unwrap());
    assert_eq!(q.latents, cb.rows(&q.codes));
    // The continuous tiny model has no codes to give.
    let plain = LoadedWeights::from_file(&model_file(&ModelConfig::tiny(), &random_params(&ModelConfig::tiny(), 4), false).unwrap(), ModelConfig::tiny()).unwrap();
    let mut be = CpuBackend::new(&plain, 1).unwrap();
    assert!(be.macro_codebook().is_none());
    let e = be.encode_macro_codes(&chunks, &lens, shape).unwrap_err().to_string();
    assert!(e.contains("no VQ codebook"), "{e}");
}
