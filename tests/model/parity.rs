//! Parity with the PyTorch twin (train/hilewm_train): committed fixtures made by
//! train/make_fixtures.py hold a random model, inputs and float64 PyTorch outputs. The CPU
//! backend must match every output within `CPU_TOL` (max |a-b| / max |b| per output, the
//! measure the fixtures record for float32 PyTorch: <= 1.1e-6), every value finite.
use crate::fixture_support;
use hilewm::backend::cpu::CpuBackend;
use hilewm::model::predictor::Savings;

/// The largest error measured on these fixtures is 8.9e-7 (tiny/high_subgoals; every output of
/// every fixture is 1.2e-7 to 8.9e-7 with the matrixmultiply GEMM, 2026-12-23), and a float32
/// PyTorch run's own error is <= 1.1e-6: 4e-6 leaves a margin of 4.5x for another summation
/// order (a packed GEMM kernel) while a LayerNorm epsilon of 1e-5 instead of 1e-6 fails.
pub const CPU_TOL: f64 = 4e-6;

fn check(name: &str, savings: Savings) {
    let mut be = CpuBackend::new(&fixture_support::weights(name), 2).unwrap();
    be.savings = savings;
    fixture_support::check("cpu", name, &mut be, CPU_TOL);
}

#[test]
fn tiny_hilewm() {
    check("tiny", Savings::ALL);
    check("tiny", Savings::NONE);
}

#[test]
fn tiny_lewm_off_grid_sizes() {
    check("tiny-lewm", Savings::ALL);
}

#[test]
fn transformers5_names_f16() {
    check("tiny-v5-f16", Savings::ALL);
}

#[test]
fn bf16_storage() {
    check("tiny-bf16", Savings::ALL);
}

#[test]
fn conv_encoder() {
    check("tiny-cnn", Savings::ALL);
}

/// The twin's `to_json` (the fixture's stored config) and ours write the same tree, so conv
/// configs round-trip between the two.
#[test]
fn conv_config_json_matches_the_twin() {
    let w = fixture_support::weights("tiny-cnn");
    let file = hilewm::weights::TensorFile::read(fixture_support::dir("tiny-cnn").join("model.safetensors")).unwrap();
    let stored: serde_json::Value = serde_json::from_str(&file.metadata["config"]).unwrap();
    assert_eq!(w.config.to_json(), stored);
}

/// The VQ macro encoder (`tiny-vq`: 16 codes of d_l = 8): the chosen codes equal the float64
/// twin's exactly and the quantized latents are those codes' rows; the issue asks <= 1e-5.
#[test]
fn vq_macro_encoder() {
    check("tiny-vq", Savings::ALL);
    let w = fixture_support::weights("tiny-vq");
    let file = hilewm::weights::TensorFile::read(fixture_support::dir("tiny-vq").join("model.safetensors")).unwrap();
    let stored: serde_json::Value = serde_json::from_str(&file.metadata["config"]).unwrap();
    assert_eq!(w.config.to_json(), stored);
}
