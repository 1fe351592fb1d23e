//! Planners: Gaussian CEM and empirical-macro CEM batched over envs, and the policies of the
//! Hi-LeWM paper. Planners see only the `WorldModel` seam (no wgpu, no rapier).
pub mod cem;
pub mod config;
pub mod empirical;
pub mod policy;
pub mod rng;

pub use cem::{gaussian, refit, shift_plan, Elites, PlanShape, Solution};
pub use config::{BankSampling, CemConfig, EmpiricalConfig, HighConfig, HighSolver, LowConfig};
pub use empirical::{build_bank, empirical, ActionEpisodes, BankSpec, EpisodeActions, MacroBank};
pub use policy::{Episodes, Flat, HighLevel, LowLevel, Online, PlanCounts, Policy, Staged, Targets};
