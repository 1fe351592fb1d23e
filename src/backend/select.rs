//! Choosing a backend from `--backend cpu|gpu|auto`: `auto` takes the GPU when an adapter
//! opens and otherwise falls back to the CPU backend, saying why.
use super::cpu::CpuBackend;
#[cfg(feature = "gpu")]
use super::gpu::GpuBackend;
use super::GpuOptions;
use super::WorldModel;
use crate::model::load::LoadedWeights;
use crate::Result;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Choice {
    Cpu,
    Gpu,
    Auto,
}

pub struct Opened {
    pub backend: Box<dyn WorldModel>,
    /// Set when `auto` fell back to the CPU: the reason, to print.
    pub note: Option<String>,
}

/// `threads` is the CPU backend's thread count (0 = all cores); `gpu.precision` is the
/// precision either backend must run (the CPU backend runs f32, and bf16 on AVX512-BF16).
pub fn open(choice: Choice, weights: &LoadedWeights, threads: usize, gpu: GpuOptions) -> Result<Opened> {
    let cpu = |threads| -> Result<CpuBackend> {
        CpuBackend::with_precision(weights, threads, gpu.precision)
    };
    match choice {
        Choice::Cpu => Ok(Opened { backend: Box::new(cpu(threads)?), note: None }),
        Choice::Gpu => gpu_backend(weights, &gpu).map(|backend| Opened { backend, note: None }),
        Choice::Auto => match gpu_backend(weights, &gpu) {
            Ok(backend) => Ok(Opened { backend, note: None }),
            Err(e) => {
                let c = cpu(threads).map_err(|c| crate::Error::input(format!("--backend auto: no usable GPU ({e}), and {c}")))?;
                Ok(Opened { backend: Box::new(c), note: Some(format!("--backend auto: no usable GPU ({e}); using the CPU backend")) })
            }
        },
    }
}

/// How to open a model: which backend, its CPU threads (0 = all cores) and its precision. What
/// every job that runs a model takes (`eval`, `sweep`, `report --video`, `diagnose`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Engine {
    pub choice: Choice,
    pub threads: usize,
    pub precision: super::Precision,
}

impl Default for Engine {
    fn default() -> Self {
        Engine { choice: Choice::Cpu, threads: 0, precision: super::Precision::F32 }
    }
}

impl Engine {
    /// The thread count made usable (0 = all cores; more than the cores is capped), with the
    /// note to show when it was capped.
    pub fn threads(&self) -> (usize, Option<String>) {
        super::cpu::usable_threads(self.threads)
    }

    /// Opens `weights` on this engine; `note` receives what the user should read (a capped
    /// thread count, `auto`'s fallback to the CPU).
    pub fn open(&self, weights: &LoadedWeights, note: &mut dyn FnMut(String)) -> Result<Box<dyn WorldModel>> {
        let (threads, capped) = self.threads();
        capped.into_iter().for_each(&mut *note);
        let o = open(self.choice, weights, threads, GpuOptions { precision: self.precision, ..Default::default() })?;
        o.note.into_iter().for_each(note);
        Ok(o.backend)
    }
}

#[cfg(feature = "gpu")]
fn gpu_backend(weights: &LoadedWeights, gpu: &GpuOptions) -> Result<Box<dyn WorldModel>> {
    Ok(Box::new(GpuBackend::new(weights, gpu.clone())?))
}

#[cfg(not(feature = "gpu"))]
fn gpu_backend(_: &LoadedWeights, _: &GpuOptions) -> Result<Box<dyn WorldModel>> {
    Err(crate::Error::input("this hilewm was built without the GPU backend (cargo feature `gpu`, on by default: build without --no-default-features)"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::Precision;
    use crate::model::config::ModelConfig;
    use crate::model::init::random_params;

    #[test]
    fn the_cpu_backend_runs_bf16_where_it_can_and_refuses_f16_with_the_reason() {
        let cfg = ModelConfig::tiny();
        let w = LoadedWeights { params: random_params(&cfg, 0), config: cfg, dtypes: Default::default() };
        let at = |precision| open(Choice::Cpu, &w, 1, GpuOptions { precision, ..Default::default() });
        assert_eq!(at(Precision::F32).unwrap().backend.precision(), Precision::F32);
        match at(Precision::Bf16) {
            Ok(o) => assert!(crate::model::gemm_bf16::available() && o.backend.precision() == Precision::Bf16),
            Err(e) => assert!(!crate::model::gemm_bf16::available() && e.to_string().contains("bf16"), "{e}"),
        }
        let e = at(Precision::F16).err().expect("f16 is refused").to_string();
        assert!(e.contains("f32 and bf16") && e.contains("--backend gpu"), "{e}");
    }
}
