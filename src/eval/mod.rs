//! Evaluation cells, sweeps and reports.
