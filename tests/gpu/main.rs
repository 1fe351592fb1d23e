//! The GPU backend on whatever adapter is found (lavapipe in CI): kernels, parity, e2e.
//! One test binary per area (each file below was its own binary): one build and link.
#![cfg(feature = "gpu")]
#[path = "../fixture_support/mod.rs"]
mod fixture_support;
#[path = "../gpu_support/mod.rs"]
mod gpu_support;
mod gpu_backend;
mod gpu_kernels;
mod gpu_f16;
mod gpu_parity;
mod gpu_eval_e2e;
mod eval_sweep_gpu;
