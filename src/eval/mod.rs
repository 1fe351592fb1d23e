//! Evaluation cells, sweeps, reports and benchmarks.
pub mod bench;
pub mod cell;
pub mod cost;
pub mod diagnose;
pub mod pictures;
pub mod identity;
pub mod inflight;
pub mod memory;
pub mod presets;
pub mod pusht;
pub mod report;
pub mod retire;
pub mod run;
pub mod simulator;
pub mod slurm;
pub mod sweep;
pub mod video;

pub use cell::{mean_std, run_batch, run_batch_with, summarize, Observe, RunOptions, BatchTiming, CellConfig, EnvBatch, EnvOutcome, EpisodeRecord, GoalStatus, Summary, Variant};
