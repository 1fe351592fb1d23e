//! Reports of sweep results: merged shards, the paper-style table (markdown and CSV) with the
//! paper's own numbers beside ours, per-cell CSV, and an SVG of success against offset.
//!
//! One table row = one configuration (every field but the seed); its success is estimated once
//! (`stats::Estimate`: the mean over seeds of the per-seed success rates, their std, and a 95 %
//! interval, pooled Wilson below 3 seeds and Student's t over the seeds from 3), and every
//! table, CSV and plot of the report draws that same estimate. The paper's findings are tested
//! on the rows that ran (`findings`), each with a verdict from its interval. A report of the
//! representation variants (`repr`) compares the cells of several high levels instead.
mod ceiling;
pub mod compute;
mod files;
mod findings;
pub mod label;
mod merge;
mod stats;
mod rows;
mod repr;
mod table;
mod svg;

pub use files::{report_files, Media, ReportFile};
pub use merge::{check_mergeable, has_learned, merge, Merged};
pub use findings::{compare, findings, markdown as findings_markdown, Claim, Comparison, Finding, Verdict, INCONCLUSIVE_WIDTH};
pub use stats::{independent_difference, interval, paired_difference, t975, wilson, Difference, Estimate, T_MIN_SEEDS};
pub use label::{changes, label, paper_comparison, paper_comparison_on, summary, PaperComparison};
pub use rows::{best, describe, method, rows, Row};
pub use repr::{kind_text, representation_files, variant_of, PaperVariant, OFFSETS, VARIANTS};
pub use table::{cells_csv, csv, markdown};
pub use svg::{svg};
