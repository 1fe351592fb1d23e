//! The GPU backend against the PyTorch twin's committed fixtures (tests/fixtures, float64
//! PyTorch outputs of random models, the same files tests/parity.rs checks the CPU with):
//! every output within relative error 1e-4 (max |a-b| / max |b| per output).
use crate::fixture_support;
use crate::gpu_support;
use gpu_support::gpu;
use hilewm::backend::gpu::{GpuBackend, GpuOptions};

/// f32 kernels whose reduction order differs from PyTorch's, on any adapter (the CPU backend's
/// tolerance is tighter: tests/model/parity.rs).
const GPU_TOL: f64 = 1e-4;

fn check(name: &str, max_chunk: Option<usize>) {
    let Some(ctx) = gpu(&format!("gpu_parity {name}")) else { return };
    let w = fixture_support::weights(name);
    let mut be = GpuBackend::with_context(ctx, &w, GpuOptions { max_chunk, ..Default::default() }).unwrap();
    fixture_support::check("gpu", name, &mut be, GPU_TOL);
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

#[test]
fn gpu_matches_pytorch_conv_encoder() {
    check("tiny-cnn", None);
    check("tiny-cnn", Some(2));
}

/// The VQ macro encoder's nearest-code kernel: the same codes as the float64 twin and their
/// rows within the 1e-5 (the rows are copied, so only the chosen index could differ),
/// in one chunk and in chunks of 2 (the kernel's output offsets).
#[test]
fn gpu_matches_pytorch_vq_macro_encoder() {
    for max_chunk in [None, Some(2)] {
        let Some(ctx) = gpu("gpu_parity tiny-vq") else { return };
        let w = fixture_support::weights("tiny-vq");
        let mut be = GpuBackend::with_context(ctx, &w, GpuOptions { max_chunk, ..Default::default() }).unwrap();
        fixture_support::check("gpu", "tiny-vq", &mut be, 1e-5);
    }
}
