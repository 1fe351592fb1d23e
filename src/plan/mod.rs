//! Planners: solvers batched over envs behind one [`Solver`] trait (Gaussian CEM,
//! empirical-macro CEM, iCEM, MPPI) and the policies of the Hi-LeWM paper. Planners see only
//! the `WorldModel` seam (no wgpu, no rapier).
//!
//! - Every solver solves for all E envs at once with one cost call per iteration; candidates
//!   are drawn on the host, so every backend scores the same candidates ([`solver`] has the
//!   protocol: configure, solve, shift the warm start by the executed steps).
//! - Randomness ([`rng`]): one ChaCha8 stream per (seed, purpose, episode id), so an episode's
//!   plans do not depend on its batch and per-env sampling runs in parallel deterministically.
//! - Policies ([`policy`]) pull observations: `needs_observation(step)` says when `act` will
//!   plan, and only then does the caller render and encode.
//! - Reference quirks are the defaults; the cleaner behaviours are options: `return_best` and
//!   `min_std` (Gaussian CEM), `follow_new_subgoal` (online Hi-LeWM), `warm_shift`.
pub mod cem;
pub mod config;
pub mod discrete;
pub mod empirical;
pub mod icem;
pub mod mppi;
pub mod policy;
pub mod rng;
pub mod select;
pub mod solver;

pub use cem::{gaussian, refit, shift_plan, Elites, PlanShape, Solution};
pub use config::{BankSampling, CemConfig, EmpiricalConfig, HighConfig, HighSolver, IcemConfig, LowConfig, LowSolver, MppiConfig, SolverConfig};
pub use empirical::{build_bank, empirical, ActionEpisodes, BankSpec, EpisodeActions, MacroBank};
pub use solver::{Bounds, Solver};
pub use policy::{Episodes, Flat, HighLevel, LowLevel, Online, PlanCounts, Policy, Staged, Targets};
