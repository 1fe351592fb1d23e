//! Every file of a report, named, with its text, so every name is checked before any is written.
use super::compute;
use super::merge::Merged;
use super::rows::rows;
use super::svg::svg;
use super::table::{cells_csv, csv, markdown};

/// One output of a report: its file name in the report folder and its text.
pub struct ReportFile {
    pub name: &'static str,
    pub text: String,
}

/// The files of a report of `m`: the table (markdown first, then CSV), the per-cell CSV and
/// success against offset; when the records carry compute, success against compute (learned
/// cells priced in FLOPs with `models`) and, for simulator cells, the ceiling table.
pub fn report_files(m: &Merged, models: &compute::PlanningModels) -> Vec<ReportFile> {
    let rows = rows(&m.records);
    let title = match m.grids.as_slice() {
        [h] => format!("PushT success rate vs goal offset ({})", h.grid),
        _ => "PushT success rate vs goal offset".to_string(),
    };
    let mut files = vec![
        ReportFile { name: "report.md", text: markdown(m, &rows) },
        ReportFile { name: "report.csv", text: csv(&rows) },
        ReportFile { name: "cells.csv", text: cells_csv(&m.records) },
        ReportFile { name: "success_vs_offset.svg", text: svg(&rows, &title) },
    ];
    let points = compute::points(&m.records, models);
    if !points.is_empty() {
        files.push(ReportFile { name: "success_vs_compute.md", text: compute::markdown(&points) });
        files.push(ReportFile { name: "success_vs_compute.csv", text: compute::csv(&points) });
        files.push(ReportFile { name: "success_vs_compute.svg", text: compute::svg(&points, "PushT success rate vs planning compute") });
        if let Some(text) = compute::ceiling_markdown(&points) {
            files.push(ReportFile { name: "ceiling.md", text });
        }
    }
    files
}
