//! Choosing a backend from `--backend cpu|gpu|auto`: `auto` takes the GPU when an adapter
//! opens and otherwise falls back to the CPU backend, saying why.
use super::cpu::CpuBackend;
use super::gpu::{GpuBackend, GpuOptions};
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

/// `threads` is the CPU backend's thread count (0 = all cores).
pub fn open(choice: Choice, weights: &LoadedWeights, threads: usize, gpu: GpuOptions) -> Result<Opened> {
    match choice {
        Choice::Cpu => Ok(Opened { backend: Box::new(CpuBackend::new(weights, threads)?), note: None }),
        Choice::Gpu => Ok(Opened { backend: Box::new(GpuBackend::new(weights, gpu)?), note: None }),
        Choice::Auto => match GpuBackend::new(weights, gpu) {
            Ok(g) => Ok(Opened { backend: Box::new(g), note: None }),
            Err(e) => Ok(Opened {
                backend: Box::new(CpuBackend::new(weights, threads)?),
                note: Some(format!("--backend auto: no usable GPU ({e}); using the CPU backend")),
            }),
        },
    }
}
