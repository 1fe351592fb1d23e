//! Evaluation cells, sweeps and reports.
pub mod cell;
pub mod presets;

pub use cell::{mean_std, run_batch, summarize, BatchTiming, CellConfig, EnvBatch, EpisodeRecord, GoalStatus, Summary, Variant};
