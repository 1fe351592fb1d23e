//! The wgpu backend: device selection, WGSL kernels (`shaders/`), programs of cached kernel
//! calls replayed with one submit per call, activation arenas, timestamp profiling.
pub mod backend;
pub mod bench;
pub mod checks;
pub mod context;
pub mod device;
pub mod encoders;
pub mod kernels;
pub mod profile;
pub mod program;
pub mod rollout;
pub mod submit;
pub mod vq;
pub mod weights;

pub use backend::{GpuBackend, GpuOptions};
pub use context::GpuContext;
pub use device::{list_adapters, AdapterSummary};

/// Environment variable: when "1", a missing adapter fails GPU tests instead of skipping them.
pub const REQUIRE_GPU_ENV: &str = "HILEWM_REQUIRE_GPU";
