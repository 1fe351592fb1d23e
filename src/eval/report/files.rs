//! Every file of a report, named, with its text, so every name is checked before any is written.
use super::compute;
use super::findings;
use super::rows::{describe, method};
use std::fmt::Write as _;
use super::merge::{has_learned, Merged};
use crate::model::config::{EncoderConfig, ModelConfig};
use super::rows::rows_on;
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
    /// (record index, episode, why): asked for, but not drawn, since this machine cannot re-run
    /// the episode (a bf16 cell on a CPU without AVX512-BF16); report.md says so in words.
    pub unmade: Vec<(usize, usize, String)>,
    pub pictures: Vec<String>,
}

/// What kind of model a config describes, in a reader's words: "conv encoder (4 layers, 64 px),
/// predictor 6 blocks x 384, D = 192; high level 3 blocks x 384".
pub fn model_kind(c: &ModelConfig) -> String {
    let enc = match &c.encoder {
        EncoderConfig::Cnn(e) => format!("conv encoder ({} layers, {} px)", e.channels.len(), e.image_size),
        EncoderConfig::Vit(v) => format!("ViT encoder ({} layers x {}, {} px, patch {})", v.layers, v.hidden, v.image_size, v.patch_size),
    };
    let p = &c.predictor;
    let high = c.high.as_ref().map_or(String::new(), |h| format!("; high level {} blocks x {}, macro encoder {} layers", h.predictor.depth, h.predictor.dim, h.macro_encoder.num_layers));
    format!("{enc}, predictor {} blocks x {}, D = {}{high}", p.depth, p.dim, c.latent_dim())
}

/// The section naming the model and data files the rows ran on, as the results files record
/// them, with each model's kind where a given file has the recorded fingerprint.
fn models_markdown(m: &Merged, models: &compute::PlanningModels) -> String {
    let mut s = String::from("## What the rows ran on

| cells | file (fingerprint as recorded) | kind of model |
|---|---|---|
");
    let ids: Vec<_> = m.grids.iter().filter_map(|h| h.identity.as_ref()).filter(|i| i.backend != "simulator").collect();
    let kind = |c: &Option<ModelConfig>| c.as_ref().map_or_else(|| "not known: no --weights / --flat-weights file with this fingerprint was given".to_string(), model_kind);
    let mut seen = Vec::new();
    for id in &ids {
        for (what, fp, cfg) in [("flat", id.flat_model(), &models.flat), ("hierarchical", id.weights.as_ref(), &models.hierarchical)] {
            let (flat, hier) = (has_learned(&m.records, true), has_learned(&m.records, false));
            let (Some(fp), true) = (fp, if what == "flat" { flat } else { hier }) else { continue };
            if !seen.contains(&(what, fp.clone())) {
                seen.push((what, fp.clone()));
                let random = if crate::eval::identity::is_random(fp) { "random weights (init-random), " } else { "" };
                let _ = writeln!(s, "| {what} | model {fp} | {random}{} |", kind(cfg));
            }
        }
    }
    let mut data: Vec<String> = ids.iter().map(|i| format!("episodes from {}{}", i.dataset, i.bank.as_ref().map_or(String::new(), |b| format!(", macro bank from {b}")))).collect();
    data.dedup();
    for d in data {
        let _ = writeln!(s, "| every cell | {d} | - |");
    }
    let mut backends: Vec<String> = ids.iter().map(|i| format!("{} {} ({})", i.backend, i.precision, i.binary)).collect();
    backends.sort();
    backends.dedup();
    let _ = writeln!(s, "
Backends and precisions of the results files: {}. The files record neither the CPU nor the GPU model.", backends.join("; "));
    s
}

/// The list item naming one episode of record `i` and how it ended, as its record says.
fn episode_item(m: &Merged, i: usize, ep: usize) -> String {
    let r = &m.records[i];
    let c = &r.result.config;
    let outcome = match r.result.records.get(ep) {
        Some(e) if e.success => format!("success (first at env step {})", e.first_success_step.map_or("?".into(), |v| v.to_string())),
        Some(e) => format!("failure (final position error {:.1} px)", e.final_pos_error),
        None => "no record".into(),
    };
    format!("- **{} d = {}** ({}), seed {}, episode {ep}: {outcome}", method(c).0, c.offset, describe(c), c.seed)
}

/// The table, then the models the rows ran on, then the findings section when any finding
/// could be tested on these rows, then the media.
fn full_markdown(m: &Merged, table: String, f: &[findings::Finding], media: &Media, models: &compute::PlanningModels) -> String {
    let mut s = format!("{table}
{}", models_markdown(m, models));
    if f.iter().any(|x| !x.comparisons.is_empty()) {
        s = format!("{s}\n{}", findings::markdown(f));
    }
    if !media.gifs.is_empty() || !media.unmade.is_empty() {
        s.push_str(
            "\n## Episodes\n\nEach GIF re-runs one recorded episode of a cell. Its header names the method, offset, seed and episode, the env step of the budget and, \
             from the first success on, the success; the scene is on the left, the goal state on the right, this episode's goal pose outlined in red on both \
             (the green T is PushT's fixed marking, drawn in every frame for the models, not the goal); the frame turns green once the success test passes.\n\n",
        );
        for (file, i, ep) in &media.gifs {
            let _ = write!(s, "{}\n\n  ![{} episode {ep}]({file})\n\n", episode_item(m, *i, *ep), m.records[*i].key);
        }
        for (i, ep, why) in &media.unmade {
            let _ = write!(s, "{}\n\n  No GIF: {why}.\n\n", episode_item(m, *i, *ep));
        }
    }
    if !media.pictures.is_empty() {
        s.push_str("\n## Pictures\n\nPictures given with `--picture` (a `hilewm diagnose --pictures` grid names its columns on top and its rows in a caption below).\n\n");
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
    let random: Vec<bool> = (0..m.records.len()).map(|i| m.on_random_weights(i)).collect();
    let rows = rows_on(&m.records, &random);
    let title = match m.grids.as_slice() {
        [h] => format!("PushT success rate vs goal offset ({})", h.grid),
        _ => "PushT success rate vs goal offset".to_string(),
    };
    let mut files = vec![
        ReportFile { name: "report.md", text: full_markdown(m, markdown(m, &rows), &findings::findings(&rows, &m.records), media, models) },
        ReportFile { name: "report.csv", text: csv(&rows) },
        ReportFile { name: "cells.csv", text: cells_csv(&m.records) },
        ReportFile { name: "success_vs_offset.svg", text: svg(&rows, &title) },
    ];
    let points = compute::points(m, models);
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
