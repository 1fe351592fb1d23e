//! Every file of a report, named, with its text, so every name is checked before any is written.
use super::compute;
use super::findings;
use super::rows::{describe, method};
use std::fmt::Write as _;
use super::merge::Merged;
use super::rows::rows;
use super::svg::svg;
use super::table::{cells_csv, csv, markdown};

/// One output of a report: its file name in the report folder and its text.
pub struct ReportFile {
    pub name: &'static str,
    pub text: String,
}

/// What `report.md` shows beside its tables, by paths relative to the report folder: episode
/// GIFs (`report --video`) and pictures (e.g. `diagnose --pictures` grids).
#[derive(Clone, Debug, Default)]
pub struct Media {
    /// (file, record index in the merged records, episode).
    pub gifs: Vec<(String, usize, usize)>,
    pub pictures: Vec<String>,
}

/// The table, then the findings section when any finding could be tested on these rows, then
/// the media.
fn full_markdown(m: &Merged, table: String, f: &[findings::Finding], media: &Media) -> String {
    let mut s = table;
    if f.iter().any(|x| !x.comparisons.is_empty()) {
        s = format!("{s}\n{}", findings::markdown(f));
    }
    if !media.gifs.is_empty() {
        s.push_str("\n## Episodes\n\nEach GIF re-runs one recorded episode of a cell: the scene left, the goal right, the frame turning green once the success test passes.\n\n");
        for (file, i, ep) in &media.gifs {
            let r = &m.records[*i];
            let c = &r.result.config;
            let outcome = match r.result.records.get(*ep) {
                Some(e) if e.success => format!("success (first at env step {})", e.first_success_step.map_or("?".into(), |v| v.to_string())),
                Some(e) => format!("failure (final position error {:.1} px)", e.final_pos_error),
                None => "no record".into(),
            };
            let _ = write!(s, "- **{} d = {}** ({}), seed {}, episode {ep}: {outcome}\n\n  ![{} episode {ep}]({file})\n\n", method(c).0, c.offset, describe(c), c.seed, r.key);
        }
    }
    if !media.pictures.is_empty() {
        s.push_str("\n## Pictures\n\n");
        for p in &media.pictures {
            let _ = write!(s, "![{p}]({p})\n\n");
        }
    }
    s
}

/// The files of a report of `m`: the table (markdown first, then CSV), the per-cell CSV and
/// success against offset (the markdown with the paper's findings tested, and `media`); when the records carry compute, success against compute (learned
/// cells priced in FLOPs with `models`) and, for simulator cells, the ceiling table.
pub fn report_files(m: &Merged, models: &compute::PlanningModels, media: &Media) -> Vec<ReportFile> {
    let rows = rows(&m.records);
    let title = match m.grids.as_slice() {
        [h] => format!("PushT success rate vs goal offset ({})", h.grid),
        _ => "PushT success rate vs goal offset".to_string(),
    };
    let mut files = vec![
        ReportFile { name: "report.md", text: full_markdown(m, markdown(m, &rows), &findings::findings(&rows, &m.records), media) },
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
