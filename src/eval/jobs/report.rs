//! `hilewm report` as a library call: results files merged into the report files (tables,
//! CSV, SVG), and GIFs of chosen episodes re-run on the models their records came from.
use super::inputs::{shipped_models, DataSource};
use super::sweep::open_models;
pub use super::event::Gif;
use super::event::Event;
use crate::backend::select::Engine;
use crate::backend::Precision;
use crate::eval::cell::Variant;
use crate::eval::identity::{fingerprint, Fingerprinted, RerunFiles};
use crate::eval::report::{self, Merged, ReportFile};
use crate::eval::sweep::{self, Models};
use crate::eval::video;
use crate::model::config::ModelConfig;
use crate::model::load::ModelSource;
use crate::{Error, Result, Within};
use std::path::{Path, PathBuf};

/// One report.
#[derive(Clone, Debug)]
pub struct ReportRequest {
    /// Results files of sweeps (or of `eval --out`), merged.
    pub results: Vec<PathBuf>,
    pub out_dir: PathBuf,
    /// Episode GIFs: `CELL:EPISODES` (a cell key, a unique part of one, or
    /// PRESET/VARIANT/SEED; comma-separated episode positions).
    pub videos: Vec<String>,
    /// Pictures inside `out_dir` for report.md to show.
    pub pictures: Vec<PathBuf>,
    /// Model files for the GIFs' re-runs and the learned cells' FLOPs; None (both): the
    /// shipped ones.
    pub weights: Option<PathBuf>,
    pub flat_weights: Option<PathBuf>,
    pub data: DataSource,
    /// Pixels per side of each GIF panel.
    pub video_size: usize,
    /// Keep a GIF already in `out_dir` at `video_size` instead of re-running its episode.
    pub keep_videos: bool,
    pub engine: Engine,
    /// The representation table of several high levels' cells (`report::representation_files`)
    /// instead of the report of one model's.
    pub representation: bool,
}

/// What a report wrote.
pub struct ReportOutcome {
    /// The report files, as written into `out_dir`.
    pub files: Vec<ReportFile>,
    pub gifs: Vec<Gif>,
}

impl ReportOutcome {
    /// What `hilewm report` prints: the markdown tables (the table, then the ceiling table
    /// when there is one) and which files went into `out_dir`.
    pub fn summary(&self, out_dir: &std::path::Path) -> String {
        let mut t: String = self.files.iter().filter(|f| f.name.ends_with(".md")).map(|f| format!("{}\n", f.text)).collect();
        t += &format!("wrote {} to {}\n", self.files.iter().map(|f| f.name).collect::<Vec<_>>().join(", "), out_dir.display());
        t
    }
}

/// Writes the report: GIFs first, then (once every GIF it links exists) the report files, so
/// a failed or stopped re-run leaves no report.md with dangling links.
pub fn run(req: &ReportRequest, on: &mut dyn FnMut(Event)) -> Result<ReportOutcome> {
    let (weights, flat_weights) = shipped_models(req.weights.clone(), req.flat_weights.clone());
    let files = req.results.iter().map(|p| sweep::read_results(p)).collect::<Result<Vec<_>>>()?;
    if req.representation {
        return representation(req, &files, [weights.as_deref(), flat_weights.as_deref()]);
    }
    report::check_mergeable(&files)?;
    let mut m = report::merge(&files);
    if m.records.is_empty() {
        return Err(Error::input(format!("no finished cells in {}", req.results.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "))));
    }
    // Video requests are resolved before anything is written.
    let picks = req.videos.iter().map(|v| resolve_video(&m, v)).collect::<Result<Vec<_>>>()?;
    let out_dir = &req.out_dir;
    std::fs::create_dir_all(out_dir).map_err(|e| Error::io(out_dir, e))?;
    // No output may replace a results file being reported (or a model or dataset read).
    let mut inputs: Vec<(&str, &Path)> = req.results.iter().map(|p| ("results file", p.as_path())).collect();
    inputs.extend(weights.iter().map(|p| ("weights file", p.as_path())).chain(flat_weights.iter().map(|p| ("flat weights file", p.as_path()))));
    let tags = rerun_tags(&m, &picks, req, [weights.as_deref(), flat_weights.as_deref()])?;
    let mut media = report::Media::default();
    for ((i, eps), tag) in picks.iter().zip(&tags) {
        // An episode this machine cannot re-run is described in words, unless its GIF is kept.
        let refusal = video::rerun_refusal(m.records[*i].result.config.precision);
        for &e in eps {
            let name = video::gif_name(&m.records[*i].key, tag, e);
            match &refusal {
                Some(why) if !(req.keep_videos && video::is_written(&out_dir.join(&name), req.video_size)) => media.unmade.push((*i, e, why.clone())),
                _ => media.gifs.push((name, *i, e)),
            }
        }
    }
    media.pictures = req.pictures.iter().map(|p| relative_to(p, out_dir).within(format!("--picture {}", p.display()))).collect::<Result<_>>()?;
    let models = planning_models(&mut m, &[weights.as_deref(), flat_weights.as_deref()])?;
    let report_files = report::report_files(&m, &models, &media);
    for name in report_files.iter().map(|f| f.name).chain(media.gifs.iter().map(|g| g.0.as_str())) {
        crate::outfile::check_output(&out_dir.join(name), &inputs).within("--out-dir")?;
    }
    let mut gifs = Vec::new();
    let mut picks: Vec<_> = picks.into_iter().zip(tags).collect();
    if req.keep_videos {
        picks = without_kept_videos(&m, picks, out_dir, req.video_size, &mut gifs);
        gifs.iter().for_each(|g| on(Event::Gif(g)));
    }
    picks.retain(|((i, _), _)| video::rerun_refusal(m.records[*i].result.config.precision).is_none());
    for (i, e, why) in &media.unmade {
        on(Event::Note(format!("--video {}:{e}: no GIF, report.md says why: {why}", m.records[*i].key)));
    }
    rerun_videos(req, &m, picks, [weights.as_deref(), flat_weights.as_deref()], &mut gifs, on)?;
    for f in &report_files {
        crate::outfile::write_atomic(&out_dir.join(f.name), f.text.as_bytes())?;
    }
    Ok(ReportOutcome { files: report_files, gifs })
}

/// The representation report of `files`, the high levels of the given `models` files known by
/// their fingerprints (for results headers that do not record theirs).
fn representation(req: &ReportRequest, files: &[sweep::ResultsFile], models: [Option<&Path>; 2]) -> Result<ReportOutcome> {
    if !req.videos.is_empty() || !req.pictures.is_empty() {
        return Err(Error::input("--representation writes the representation table alone: --video and --picture belong to the report of one model's cells"));
    }
    let mut known = Vec::new();
    for p in models.into_iter().flatten() {
        if let Some(k) = crate::eval::identity::high_level_of(p)? {
            known.push((fingerprint(p)?, k));
        }
    }
    let out = report::representation_files(files, &known)?;
    std::fs::create_dir_all(&req.out_dir).map_err(|e| Error::io(&req.out_dir, e))?;
    let inputs: Vec<(&str, &Path)> = req.results.iter().map(|p| ("results file", p.as_path())).collect();
    for f in &out {
        crate::outfile::check_output(&req.out_dir.join(f.name), &inputs).within("--out-dir")?;
    }
    for f in &out {
        crate::outfile::write_atomic(&req.out_dir.join(f.name), f.text.as_bytes())?;
    }
    Ok(ReportOutcome { files: out, gifs: Vec::new() })
}

/// A GIF request resolved: (record index, episode positions), and the tag of what its re-run
/// is drawn from.
type Pick = ((usize, Vec<usize>), String);

/// Re-runs the picked episodes into GIFs, each cell at the precision it ran in (the models are
/// opened once per precision).
fn rerun_videos(req: &ReportRequest, m: &Merged, picks: Vec<Pick>, files: [Option<&Path>; 2], gifs: &mut Vec<Gif>, on: &mut dyn FnMut(Event)) -> Result<()> {
    if picks.is_empty() {
        return Ok(());
    }
    let variant = |i: usize| m.records[i].result.config.variant;
    let [weights, flat_weights] = files;
    let need_main = picks.iter().any(|((i, _), _)| variant(*i) != Variant::Flat || flat_weights.is_none());
    let need_flat = flat_weights.is_some() && picks.iter().any(|((i, _), _)| variant(*i) == Variant::Flat);
    if need_main && weights.is_none() {
        return Err(Error::input("--video needs --weights (the model the cell ran with)"));
    }
    let mut opened: Vec<(Precision, Models)> = Vec::new();
    let data = req.data.load()?;
    for ((i, eps), tag) in picks {
        let rec = &m.records[i];
        let precision = rec.result.config.precision;
        if !opened.iter().any(|(p, _)| *p == precision) {
            let engine = Engine { precision, ..req.engine };
            opened.push((precision, open_models(&engine, weights.filter(|_| need_main), flat_weights.filter(|_| need_flat), on)?));
        }
        let models = &mut opened.iter_mut().find(|(p, _)| *p == precision).expect("opened above").1;
        let wm = models.for_variant(rec.result.config.variant)?;
        for t in video::replay(&rec.result.config, wm, &data, &eps)? {
            let path = req.out_dir.join(video::gif_name(&rec.key, &tag, t.episode));
            video::write_gif(&path, &t, req.video_size)?;
            let recorded = rec.result.records.get(t.episode).map(|r| (r.first_success_step, r.final_pos_error));
            let gif = Gif::Written { path, first_success_step: t.first_success_step, final_pos_error: t.final_pos_error, frames: t.states.len(), recorded };
            on(Event::Gif(&gif));
            gifs.push(gif);
        }
    }
    Ok(())
}

/// The tags of what the picks' re-runs are drawn from, each checked against the files its
/// records' results header names (before anything is written).
fn rerun_tags(m: &Merged, picks: &[(usize, Vec<usize>)], req: &ReportRequest, files: [Option<&Path>; 2]) -> Result<Vec<String>> {
    if picks.is_empty() {
        return Ok(Vec::new());
    }
    let (dataset, bank) = req.data.paths()?;
    let fp = |p: Option<&Path>| p.map(Fingerprinted::of).transpose();
    let (dataset, bank) = (Fingerprinted::of(&dataset)?, fp(bank.as_deref())?);
    let models = [fp(files[0])?, fp(files[1])?];
    picks.iter().map(|(i, _)| rerun_tag(m, *i, &models, &dataset, bank.as_ref())).collect()
}

/// The configs of the models the learned cells ran with, for their FLOPs: a given (or shipped)
/// model file counts when its fingerprint is the one the results record; otherwise a note says
/// whose FLOPs are unknown.
fn planning_models(m: &mut Merged, files: &[Option<&Path>]) -> Result<report::compute::PlanningModels> {
    let mut known: Vec<(String, ModelConfig)> = Vec::new();
    for p in files.iter().flatten() {
        let config = ModelSource::read(p).within(format!("reading {} for the report's FLOPs", p.display()))?.config;
        known.push((fingerprint(p)?, config));
    }
    let learned: Vec<_> = m.grids.iter().filter_map(|h| h.identity.clone()).filter(|i| i.backend != "simulator").collect();
    let (flat, hier) = (report::has_learned(&m.records, true), report::has_learned(&m.records, false));
    let mut pick = |want: Option<String>, what: &str, needed: bool| {
        let found = want.as_ref().and_then(|fp| known.iter().find(|(k, _)| k == fp)).map(|(_, c)| c.clone());
        if found.is_none() && needed {
            let fp = want.unwrap_or_else(|| "not recorded".into());
            m.notes.push(format!("the {what} cells' model FLOPs are not computed: no --weights / --flat-weights file has the recorded fingerprint {fp}"));
        }
        found
    };
    let id = learned.first();
    Ok(report::compute::PlanningModels {
        flat: pick(id.and_then(|i| i.flat_model().cloned()), "flat", flat),
        hierarchical: pick(id.and_then(|i| i.weights.clone()), "hierarchical", hier),
    })
}

/// The picks whose GIF is not yet in `out_dir` at the panel size `size` (a re-run episode is
/// several minutes of planning); the kept ones go to `kept`.
fn without_kept_videos(m: &Merged, picks: Vec<Pick>, out_dir: &Path, size: usize, kept: &mut Vec<Gif>) -> Vec<Pick> {
    let mut left = Vec::new();
    for ((i, eps), tag) in picks {
        let mut run = Vec::new();
        for e in eps {
            let path = out_dir.join(video::gif_name(&m.records[i].key, &tag, e));
            if video::is_written(&path, size) {
                kept.push(Gif::Kept { path });
            } else {
                run.push(e);
            }
        }
        if !run.is_empty() {
            left.push(((i, run), tag));
        }
    }
    left
}

/// The tag of what a re-run of record `i` is drawn from, once its model (of `models`: main,
/// flat), dataset and bank are shown to be the files the record's results header names.
fn rerun_tag(m: &Merged, i: usize, models: &[Option<Fingerprinted>; 2], dataset: &Fingerprinted, bank: Option<&Fingerprinted>) -> Result<String> {
    let rec = &m.records[i];
    let Some(id) = m.origins[i].and_then(|g| m.grids[g].identity.as_ref()) else {
        return Err(Error::input(format!(
            "--video {}: its results file records no identity (no header, or a version 1 file), so no re-run can be shown to use the model and data of its records",
            rec.key
        )));
    };
    let c = &rec.result.config;
    let flat = c.variant == Variant::Flat;
    let model = if flat { models[1].as_ref().or(models[0].as_ref()) } else { models[0].as_ref() };
    id.check_rerun(flat, c.simulator, RerunFiles { model, dataset, bank }).within(format!("--video {}", rec.key))
}

/// `p`'s path inside `dir`, as report.md links it; an error when it is missing or elsewhere.
fn relative_to(p: &Path, dir: &Path) -> Result<String> {
    let fp = p.canonicalize().map_err(|_| Error::input("no such file"))?;
    let fd = dir.canonicalize().map_err(|e| Error::io(dir, e))?;
    let rel = fp.strip_prefix(&fd).map_err(|_| Error::input(format!("the picture must lie inside --out-dir {} (report.md links it by a relative path)", dir.display())))?;
    Ok(rel.to_string_lossy().replace('\\', "/"))
}

/// `CELL:EPISODES` -> (record index, episode positions).
fn resolve_video(m: &Merged, spec: &str) -> Result<(usize, Vec<usize>)> {
    let bad = |what: String| Error::input(format!("--video '{spec}': {what}"));
    let (sel, eps) = spec.rsplit_once(':').ok_or_else(|| Error::input(format!("--video '{spec}' is not CELL:EPISODES (e.g. {}:0,1)", m.records[0].key)))?;
    let eps: Vec<usize> = eps.split(',').map(|e| e.trim().parse::<usize>()).collect::<std::result::Result<_, _>>().map_err(|_| bad("episodes must be comma-separated numbers".into()))?;
    let by_name = |i: &usize| {
        // PRESET/VARIANT/SEED, e.g. pusht-d50-staged/hilewm-c/42.
        let r = &m.records[*i];
        let c = &r.result.config;
        sel == format!("{}/{}/{}", r.preset, c.variant.name(), c.seed)
    };
    let exact: Vec<usize> = (0..m.records.len()).filter(|&i| m.records[i].key == sel || by_name(&i)).collect();
    let found = if exact.is_empty() { (0..m.records.len()).filter(|&i| m.records[i].key.contains(sel)).collect() } else { exact };
    match found.as_slice() {
        [i] => {
            let n = m.records[*i].result.config.episodes;
            match eps.iter().find(|&&e| e >= n) {
                Some(e) => Err(bad(format!("episode {e} out of range (cell {} has {n} episodes)", m.records[*i].key))),
                None => Ok((*i, eps)),
            }
        }
        [] => Err(bad(format!("no cell key contains '{sel}', nor is it PRESET/VARIANT/SEED of a cell (keys are in cells.csv)"))),
        many => Err(bad(format!(
            "'{sel}' matches {} cells ({}{}); give more of the key",
            many.len(),
            many.iter().take(4).map(|&i| m.records[i].key.as_str()).collect::<Vec<_>>().join(", "),
            if many.len() > 4 { ", ..." } else { "" }
        ))),
    }
}
