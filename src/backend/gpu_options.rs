//! What opening a GPU backend takes: plain data, so that fronts can pass it through
//! `select::open` also in a build without the `gpu` feature.
use super::precision::Precision;

/// Environment variable: the activation budget per chunk in MiB (default 1024). Larger
/// budgets mean fewer, bigger chunks (fewer dispatches, larger GEMMs) on big GPUs.
pub const MEMORY_ENV: &str = "HILEWM_GPU_MEMORY_MIB";

#[derive(Clone, Debug)]
pub struct GpuOptions {
    /// Adapter name substring (else `HILEWM_ADAPTER`, else the best adapter).
    pub adapter: Option<String>,
    /// Bytes of activations one chunk may use.
    pub memory_budget: u64,
    /// Upper bound on rows per chunk (None: `HILEWM_GPU_CHUNK` or no bound).
    pub max_chunk: Option<usize>,
    /// f32, or f16 GEMM / attention operands (needs shader-f16); bf16 is refused.
    pub precision: Precision,
}

impl Default for GpuOptions {
    fn default() -> Self {
        let mib = std::env::var(MEMORY_ENV).ok().and_then(|v| v.parse::<u64>().ok()).filter(|&m| m > 0).unwrap_or(1024);
        GpuOptions { adapter: None, memory_budget: mib << 20, max_chunk: None, precision: Precision::F32 }
    }
}

