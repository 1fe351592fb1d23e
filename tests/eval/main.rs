//! Sweeps, results files, reports and the reliability guarantees.
//! One test binary per area (each file below was its own binary): one build and link.
mod eval_sweep;
mod eval_sweep_report;
mod reliability;
mod golden_keys;
mod reliability_round2;
mod progress;
mod reliability_round2_results;
mod rough_edges;
mod docs_commands;
mod discrete_cells;
mod repr_report;
mod docs_run;
mod trust;
