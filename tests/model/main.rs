//! Weight files, configs, the CPU reference math, parity with PyTorch fixtures.
//! One test binary per area (each file below was its own binary): one build and link.
#[path = "../fixture_support/mod.rs"]
mod fixture_support;
mod engine;
mod parity;
mod decoder;
mod precision;
mod cpu_paths;
mod memory_bounds;
mod threads;
mod vq;
