//! Evaluation cells, sweeps, reports and benchmarks.
pub mod bench;
