//! Evaluation cells, sweeps, reports and benchmarks.
pub mod batch;
pub mod bench;
pub mod cell;
pub mod cost;
pub mod diagnose;
pub mod pictures;
pub mod identity;
pub mod inflight;
pub mod jobs;
pub mod memory;
pub mod presets;
pub mod records;
pub mod pusht;
pub mod report;
pub mod retire;
pub mod run;
pub mod simulator;
pub mod slurm;
pub mod shipped;
pub mod sweep;
pub mod video;

pub use batch::{run_batch, run_batch_with, BatchTiming, EnvBatch, EnvOutcome, GoalStatus, Observe, RunOptions};
pub use cell::{CellConfig, Variant};
pub use records::{mean_std, summarize, CellResult, EpisodeRecord, Outcome, Summary};
