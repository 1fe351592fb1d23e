//! Reports of sweep results: merged shards, the paper-style table (markdown and CSV) with the
//! paper's own numbers beside ours, per-cell CSV, and an SVG of success against offset.
//!
//! One table row = one configuration (every field but the seed); its success is the mean and
//! sample std over seeds of the per-seed success rates, as the paper reports. The 95 %
//! interval is Student's t over the seeds, or Wilson's score interval on the episodes when
//! there is only one seed. The paper's findings are tested on the rows that ran (`findings`).
mod ceiling;
pub mod compute;
mod files;
mod findings;
mod merge;
mod stats;
mod rows;
mod table;
mod svg;

pub use files::{report_files, Media, ReportFile};
pub use merge::{check_mergeable, has_learned, merge, Merged};
pub use findings::{compare, findings, markdown as findings_markdown, Claim, Comparison, Finding};
pub use stats::{independent_difference, interval, paired_difference, t975, wilson, Difference};
pub use rows::{best, changes, describe, method, rows, Row};
pub use table::{cells_csv, csv, markdown};
pub use svg::{svg};
