//! The GPU backend against the PyTorch twin's committed fixtures (tests/fixtures, float64
//! PyTorch outputs of random models, the same files tests/parity.rs checks the CPU with):
//! every output within relative error 1e-4 (max |a-b| / max |b| per output).
mod gpu_support;
use gpu_support::gpu;
use hilewm::backend::forward::forward;
use hilewm::backend::gpu::{GpuBackend, GpuOptions};
use hilewm::weights::{LoadedWeights, TensorFile};
use std::path::Path;

const TOL: f32 = 1e-4;

fn rel(a: &[f32], b: &[f32]) -> f32 {
    let num = a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max);
    let den = b.iter().map(|y| y.abs()).fold(0.0, f32::max);
    num / den.max(1e-30)
}

fn check(name: &str, max_chunk: Option<usize>) {
    let Some(ctx) = gpu(&format!("gpu_parity {name}")) else { return };
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name);
    let w = LoadedWeights::load(dir.join("model.safetensors")).unwrap();
    let mut be = GpuBackend::with_context(ctx, &w, GpuOptions { max_chunk, ..Default::default() }).unwrap();
    let inp = TensorFile::read(dir.join("inputs.safetensors")).unwrap();
    let exp = TensorFile::read(dir.join("expected.safetensors")).unwrap();
    let got = forward(&mut be, &inp).unwrap();
    assert_eq!(got.tensors.keys().collect::<Vec<_>>(), exp.tensors.keys().collect::<Vec<_>>(), "{name}: output set");
    for (k, e) in &exp.tensors {
        let (g, e) = (got.f32(k).unwrap(), e.to_f32(k).unwrap());
        assert_eq!(g.shape, e.shape, "{name}/{k} shape");
        let r = rel(&g.data, &e.data);
        eprintln!("gpu {name}/{k}: rel err {r:.2e}");
        assert!(r <= TOL, "gpu {name}/{k}: rel err {r:.3e} > {TOL:e}");
    }
}

#[test]
fn gpu_matches_pytorch_tiny_hilewm() {
    check("tiny", None);
    check("tiny", Some(2));
}

#[test]
fn gpu_matches_pytorch_tiny_lewm_off_grid_sizes() {
    check("tiny-lewm", None);
}

#[test]
fn gpu_matches_pytorch_transformers5_names_f16() {
    check("tiny-v5-f16", None);
}

#[test]
fn gpu_matches_pytorch_bf16_storage() {
    check("tiny-bf16", None);
}
