//! Random models of a config (tests, benchmarks, GPU checks without trained weights).
//! Linear weights ~ U(-1/sqrt(in), 1/sqrt(in)) like PyTorch; LayerNorm and BatchNorm get
//! non-trivial affine values and running statistics, and the AdaLN-zero modulations are NOT
//! zero, so every path of the math is exercised.
use super::config::ModelConfig;
use super::names::expected_tensors;
use crate::tensor::Tensor;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::collections::HashMap;

/// `hilewm init-random`: a random model of preset `preset` (seed `seed`, f16 or f32 tensors)
/// written to `out`, marked as random in its metadata so that results on it get no paper number.
pub fn write_random_model(preset: &str, seed: u64, f16: bool, out: &std::path::Path) -> crate::Result<()> {
    use crate::error::Within;
    crate::outfile::check_output(out, &[]).within("--out")?;
    let cfg = ModelConfig::preset(preset)?;
    let mut file = super::load::model_file(&cfg, &random_params(&cfg, seed), f16)?;
    file.metadata.insert(super::load::RANDOM_INIT.into(), format!("preset {preset}, seed {seed}"));
    file.write(out)
}

pub fn random_params(cfg: &ModelConfig, seed: u64) -> HashMap<String, Tensor> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = HashMap::new();
    for spec in expected_tensors(cfg) {
        let n: usize = spec.shape.iter().product();
        let name = spec.name.as_str();
        let leaf = name.rsplit('.').next().unwrap_or("");
        let fan_in: usize = if spec.shape.len() >= 2 { spec.shape[1..].iter().product() } else { spec.shape[0] };
        let bound = 1.0 / (fan_in.max(1) as f32).sqrt();
        let is_norm = name.contains("norm") || name.contains("layernorm") || name.ends_with("net.1.weight") || name.ends_with("net.1.bias");
        let data: Vec<f32> = (0..n)
            .map(|_| match leaf {
                "running_mean" => rng.random_range(-0.2..0.2),
                "running_var" => rng.random_range(0.5..2.0),
                "weight" if is_norm && spec.shape.len() == 1 => rng.random_range(0.8..1.2),
                "bias" if is_norm => rng.random_range(-0.1..0.1),
                "cls_token" | "pos_embedding" | "position_embeddings" => rng.random_range(-0.5..0.5),
                _ => rng.random_range(-bound..bound),
            })
            .collect();
        out.insert(spec.name.clone(), Tensor { shape: spec.shape.clone(), data });
    }
    out
}
