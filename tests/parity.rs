//! Parity with the PyTorch twin (train/hilewm_train): committed fixtures made by
//! train/make_fixtures.py hold a random model, inputs and float64 PyTorch outputs. The CPU
//! backend must match every output: relative error <= 1e-4 (max |a-b| / max |b| per output,
//! the measure the fixtures record for float32 PyTorch: <= 1.1e-6).
use hilewm::backend::cpu::CpuBackend;
use hilewm::backend::forward::forward;
use hilewm::model::predictor::Savings;
use hilewm::weights::{LoadedWeights, TensorFile};
use std::path::Path;

const TOL: f32 = 1e-4;

fn rel(a: &[f32], b: &[f32]) -> f32 {
    let num = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max);
    let den = b.iter().map(|y| y.abs()).fold(0.0, f32::max);
    num / den.max(1e-30)
}

fn check(name: &str, savings: Savings) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name);
    let w = LoadedWeights::load(dir.join("model.safetensors")).unwrap();
    let mut be = CpuBackend::new(&w, 2).unwrap();
    be.savings = savings;
    let inp = TensorFile::read(dir.join("inputs.safetensors")).unwrap();
    let exp = TensorFile::read(dir.join("expected.safetensors")).unwrap();
    let got = forward(&mut be, &inp).unwrap();
    assert_eq!(got.tensors.keys().collect::<Vec<_>>(), exp.tensors.keys().collect::<Vec<_>>(), "{name}: output set");
    for (k, e) in &exp.tensors {
        let (g, e) = (got.f32(k).unwrap(), e.to_f32(k).unwrap());
        assert_eq!(g.shape, e.shape, "{name}/{k} shape");
        let r = rel(&g.data, &e.data);
        println!("{name}/{k}: rel err {r:.2e}");
        assert!(r <= TOL, "{name}/{k}: rel err {r:.3e} > {TOL:e}");
    }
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
