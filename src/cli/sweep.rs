//! `hilewm sweep`, `hilewm report` and `hilewm diagnose`.
use super::engine::EngineArgs;
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use super::data::{shipped_models, DataArgs, RunInputs};
use super::shipped;
use hilewm::data::read_dataset;
use hilewm::eval::diagnose::{self, ForecastSpec};
use hilewm::eval::pictures;
use hilewm::model::decoder::Decoder;
use hilewm::eval::report::{self, Merged};
use hilewm::eval::sweep::{self, Appender, GridOptions, Header, Models, BUILTIN_GRIDS};
use hilewm::eval::inflight::Watch;
use hilewm::eval::identity::Fingerprinted;
use hilewm::eval::slurm::ShardPlan;
use hilewm::outfile::WriterLock;
use hilewm::eval::{presets, video, CellConfig, Variant};
use hilewm::backend::Precision;
use hilewm::model::load::LoadedWeights;
use super::progress::Progress;
use std::path::{Path, PathBuf};

#[derive(Subcommand)]
pub enum SweepCmd {
    /// Run a grid of cells (a built-in grid or a TOML file), appending one result line per
    /// finished cell to --out; a rerun skips finished cells.
    Sweep(SweepArgs),
    /// Merge results files (a sweep's shards, or eval files of one model) into the paper-style
    /// table (markdown, CSV), per-cell CSV, an SVG of success against offset and success against
    /// planning compute (model GFLOP); optionally GIFs of chosen episodes.
    Report(ReportArgs),
    /// The high-level forecast diagnostic on dataset trajectories: per-dimension MSE of the
    /// stage predictions, teacher-forced, open-loop with true macros, open-loop with CEM macros.
    Diagnose(DiagnoseArgs),
}

#[derive(Args)]
pub struct SweepArgs {
    /// Built-in grid name (`--list`) or a TOML grid file.
    #[arg(default_value = "pusht-paper")]
    pub grid: String,
    /// Model file for the hierarchical and oracle cells (and flat ones without
    /// --flat-weights). Default: the shipped Hi-LeWM, when there is one.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Model file for the flat cells (a LeWM file). Default: the shipped LeWM when
    /// --weights is not given either; with --weights and no --flat-weights, flat cells run
    /// on --weights.
    #[arg(long)]
    pub flat_weights: Option<PathBuf>,
    #[command(flatten)]
    pub data: DataArgs,
    /// Results file (JSON lines), created or resumed.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Run shard i of n (0 <= i < n): every n-th cell of the grid from the i-th, or the
    /// cells --plan gives shard i.
    #[arg(long)]
    pub shard: Option<String>,
    /// A shard plan (plan.json of `hilewm slurm`): shards balanced by estimated FLOPs.
    #[arg(long)]
    pub plan: Option<PathBuf>,
    /// Episodes per cell for every cell (makes a different grid) [default: each cell's own, 50
    /// in the built-in grids].
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Seeds for every cell (comma-separated; makes a different grid) [default: the grid's own,
    /// 42, 123, 321 in the built-in grids].
    #[arg(long, value_delimiter = ',')]
    pub seeds: Vec<u64>,
    /// Override a field of every cell, e.g. --set low.cem.samples=64 (repeatable).
    #[arg(long = "set")]
    pub sets: Vec<String>,
    /// Run each cell in parts of at most N episodes, each kept in OUT.parts as it finishes:
    /// an interrupted cell then resumes from its last finished part instead of its start.
    /// The cell's record goes to --out when its last part ends (docs/sweeps.md).
    #[arg(long, value_name = "N")]
    pub chunk: Option<usize>,
    #[command(flatten)]
    pub engine: EngineArgs,
    /// List the cells (with their state in --out) and exit.
    #[arg(long)]
    pub dry_run: bool,
    /// List the built-in grids and exit.
    #[arg(long)]
    pub list: bool,
}

#[derive(Args)]
pub struct ReportArgs {
    /// Results files of `hilewm sweep` (or `hilewm eval --out`).
    #[arg(required = true)]
    pub results: Vec<PathBuf>,
    #[arg(long, default_value = "report")]
    pub out_dir: PathBuf,
    /// Episode GIFs: CELL:EPISODES, CELL a cell key (or a unique part of one, see
    /// cells.csv) or PRESET/VARIANT/SEED, EPISODES comma-separated positions, e.g.
    /// pusht-d50-staged/hilewm-c/42:0,3.
    #[arg(long)]
    pub video: Vec<String>,
    /// A picture (e.g. a `diagnose --pictures` grid) inside --out-dir for report.md to show
    /// (repeatable).
    #[arg(long)]
    pub picture: Vec<PathBuf>,
    /// Model files for --video (the episodes are re-run) and for the learned cells' FLOPs
    /// (used when their fingerprint is the recorded one); defaults as for sweep.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    #[arg(long)]
    pub flat_weights: Option<PathBuf>,
    #[command(flatten)]
    pub data: DataArgs,
    /// Pixels per side of each GIF panel.
    #[arg(long, default_value_t = 192)]
    pub video_size: usize,
    /// Keep a --video GIF already in --out-dir (its name holds the cell key, whose hash covers
    /// the cell's config, and a tag of the model and data files) when its size is
    /// --video-size, instead of re-running the episode.
    #[arg(long)]
    pub keep_videos: bool,
    #[command(flatten)]
    pub engine: EngineArgs,
}

#[derive(Args)]
pub struct DiagnoseArgs {
    /// A Hi-LeWM model file.
    #[arg(long)]
    pub weights: PathBuf,
    #[arg(long)]
    pub dataset: PathBuf,
    /// Offset d (env steps) of the final state.
    #[arg(long, default_value_t = 50)]
    pub d: usize,
    /// Stages h_h (each d / h_h env steps).
    #[arg(long = "h-h", alias = "h_h", default_value_t = 2)]
    pub h_h: usize,
    /// Trajectory pairs.
    #[arg(long, default_value_t = 50)]
    pub pairs: usize,
    #[arg(long, default_value_t = 42)]
    pub seed: u64,
    /// hilewm (Gaussian CEM) or hilewm-c (empirical-macro CEM); several, comma-separated
    /// (hilewm,hilewm-c), run on the same pairs, each with its own table and --pictures column.
    #[arg(long, default_value = "hilewm", value_delimiter = ',')]
    pub variant: Vec<String>,
    /// Trajectories hilewm-c's empirical macro bank is built from. Default: the shipped
    /// training split when --dataset is the shipped held-out file, else --dataset itself.
    #[arg(long)]
    pub bank: Option<PathBuf>,
    /// The preset whose high-level CEM budget is used (its h_h is replaced by --h-h);
    /// pusht-d{d} by default (pusht-d50 for offsets the paper has no preset for).
    #[arg(long)]
    pub preset: Option<String>,
    /// Override a cell field, e.g. --set high.solver.samples=64 (repeatable).
    #[arg(long = "set")]
    pub sets: Vec<String>,
    #[command(flatten)]
    pub engine: EngineArgs,
    /// Write the numbers as JSON (with several --variant values, an object of them by variant).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// A latent decoder probe file (train/train_decoder.py) for --pictures; it must decode
    /// this model's latents at its image size.
    #[arg(long, requires = "pictures")]
    pub decoder: Option<PathBuf>,
    /// Draw what the planner aims at as a PNG grid, a row per pair: start frame, goal frame,
    /// goal latent decoded, oracle subgoal frame (one stage on), its latent decoded, then the
    /// subgoal each --variant's high-level CEM selected, decoded (docs/sweeps.md).
    #[arg(long, requires = "decoder")]
    pub pictures: Option<PathBuf>,
    /// Rows (pairs) of --pictures.
    #[arg(long, default_value_t = 4)]
    pub picture_rows: usize,
}

pub fn run(cmd: SweepCmd) -> Result<()> {
    match cmd {
        SweepCmd::Sweep(a) => sweep_cmd(a),
        SweepCmd::Report(a) => report_cmd(a),
        SweepCmd::Diagnose(a) => diagnose_cmd(a),
    }
}

/// The grid options of a sweep's flags (also what `hilewm slurm` plans with, so that its plan
/// names the grid its tasks load).
pub fn grid_options(episodes: Option<usize>, seeds: Vec<u64>, sets: &[String], precision: Precision) -> Result<GridOptions> {
    let mut overrides = CellConfig::parse_sets(sets)?;
    // A reduced --precision is recorded in every cell (f32, the default, leaves the cells as
    // they are, so their keys stay those of f32 results).
    if precision != Precision::F32 {
        overrides.insert("precision".into(), toml::Value::String(precision.name().into()));
    }
    Ok(GridOptions { episodes, seeds: (!seeds.is_empty()).then_some(seeds), overrides })
}

/// `hilewm sweep`: the shard's pending cells, each appended to --out as it finishes.
fn sweep_cmd(a: SweepArgs) -> Result<()> {
    let SweepArgs { grid, weights, flat_weights, data, out, shard, plan, episodes, seeds, sets, chunk, engine, dry_run, list } = a;
    if chunk == Some(0) {
        bail!("--chunk 0: a part needs at least one episode");
    }
    if list {
        for (n, what) in BUILTIN_GRIDS {
            println!("{n}: {what}");
        }
        return Ok(());
    }
    let g = sweep::load(&grid, &grid_options(episodes, seeds, &sets, engine.precision)?)?;
    let (si, sn) = match &shard {
        Some(s) => sweep::parse_shard(s)?,
        None => (0, 1),
    };
    let cells = match &plan {
        Some(p) => ShardPlan::read(p)?.cells(&g, si, sn, p)?,
        None => g.shard(si, sn)?,
    };
    if dry_run {
        let resume = match &out {
            Some(p) => sweep::inspect(p, &g)?,
            None => Default::default(),
        };
        let todo = sweep::pending(&cells, &resume);
        print_plan(&g, (si, sn), cells.len(), todo.len());
        if resume.partial_tail > 0 {
            println!("the results file ends in a partial line ({} bytes, a killed run): a run cuts it off and reruns its cell", resume.partial_tail);
        }
        let parts = match &out {
            Some(p) => sweep::read_parts(p)?,
            None => Vec::new(),
        };
        for c in &cells {
            let state = if resume.done.contains(&c.key) { "done" } else { "todo" };
            let ran = match (resume.done.contains(&c.key), &out) {
                (false, Some(p)) => sweep::covered(&parts, &c.key, &sweep::parts_path(p))?,
                _ => 0,
            };
            let ran = if ran > 0 { format!(" ({ran} of {} episodes in parts)", c.config.episodes) } else { String::new() };
            println!("{state} {} {} {}{ran}", c.key, c.preset, report::describe(&c.config));
        }
        return Ok(());
    }
    let out = out.context("--out RESULTS.jsonl is required (the file the sweep appends to and resumes from)")?;
    let (weights, flat_weights) = shipped_models(weights, flat_weights);
    let (dataset, bank) = data.paths()?;
    let grid_file = Path::new(&grid).is_file().then(|| ("grid file", PathBuf::from(&grid)));
    let inputs = RunInputs { weights, flat_weights, dataset, bank, others: grid_file.into_iter().collect() };
    inputs.check_output(&out).context("--out")?;
    // One writer per results file: held until this run ends.
    let _lock = WriterLock::acquire(&out)?;
    let resume = sweep::inspect(&out, &g)?;
    let todo = sweep::pending(&cells, &resume);
    print_plan(&g, (si, sn), cells.len(), todo.len());
    // Also ends a whole last record that lacks its newline (kept, never rerun).
    sweep::cut_tail(&out, &resume)?;
    if resume.partial_tail > 0 {
        println!("cut off a partial line ({} bytes, the last a killed run wrote) from {}: its cell reruns", resume.partial_tail, out.display());
    }
    if todo.is_empty() {
        println!("nothing to run: every cell of this shard is in {}", out.display());
        return Ok(());
    }
    let (weights, flat_weights) = (inputs.weights.clone(), inputs.flat_weights.clone());
    let need_main = todo.iter().any(|c| c.config.variant != Variant::Flat || flat_weights.is_none());
    let need_flat = flat_weights.is_some() && todo.iter().any(|c| c.config.variant == Variant::Flat);
    let mut models = open_models(engine, need_main.then_some(weights.as_deref()).flatten(), need_flat.then_some(flat_weights.as_deref()).flatten())?;
    if need_main && models.main.is_none() {
        bail!("--weights is required: {} pending cells need it", todo.iter().filter(|c| c.config.variant != Variant::Flat || flat_weights.is_none()).count());
    }
    let ds = data.load()?;
    let identity = inputs.identity(&models.backend_kind(), models.precision())?;
    sweep::check_identity(&out, &resume, &identity)?;
    sweep::check_all(&todo, &mut models, &ds)?;
    let header = Header::of_run(&g, identity);
    let mut parts = sweep::Parts::open(&out, &header, &resume.done)?;
    if chunk.is_none() && !parts.is_empty() {
        bail!("{} holds finished parts of cells (a run with --chunk): resume with --chunk N, or move the file away to rerun those cells whole", parts.path().display());
    }
    let mut app = Appender::open(&out, &header, &resume)?;
    let n = todo.len();
    let watch = Watch::start(&out, &if sn > 1 { format!("shard {si}/{sn}") } else { String::new() }, cells.len() - n, cells.len(), chunk.is_some())?;
    let bar = Progress::new()?;
    let t0 = std::time::Instant::now();
    let mut part_done = |i: usize, p: &sweep::Part| {
        watch.part_finished();
        let sm = &p.result.summary;
        let line = format!(
            "[{}/{n}] {}: episodes {}..{} of {}: success {}/{}, {:.0} s",
            i + 1,
            p.key,
            p.first,
            p.first + sm.episodes,
            todo[i].config.episodes,
            sm.successes,
            sm.episodes,
            sm.wall_seconds
        );
        bar.println(&line);
    };
    sweep::run_cells(
        &todo,
        &mut models,
        &ds,
        &mut app,
        match chunk {
            Some(chunk) => sweep::Batching::Parts { chunk, parts: &mut parts, part_done: &mut part_done },
            None => sweep::Batching::Whole,
        },
        &mut |i, step, budget, k| {
            watch.step(&todo[i].key, step, budget);
            if step == 1 {
                bar.start(&format!("[{}/{n}] {}", i + 1, todo[i].key), budget as u64);
            }
            bar.update(step as u64, format!("success {k}/{}", todo[i].config.episodes));
        },
        &mut |i, rec| {
            watch.finished();
            let sm = &rec.result.summary;
            let line = format!(
                "[{}/{n}] {} ({}; {}): success {:.1}% ({}/{}), {:.3} s/step, {:.0} s; {:.0} s elapsed",
                i + 1,
                rec.key,
                rec.preset,
                report::label(&rec.result.config),
                sm.success_rate,
                sm.successes,
                sm.episodes,
                sm.wall_seconds_per_step,
                sm.wall_seconds,
                t0.elapsed().as_secs_f64()
            );
            bar.println(&line);
        },
    )?;
    bar.finish();
    println!("{n} cells appended to {}", out.display());
    Ok(())
}

/// The configs of the models the learned cells ran with, for their FLOPs: a given (or shipped)
/// model file counts when its fingerprint is the one the results record; otherwise a note says
/// whose FLOPs are unknown.
fn planning_models(m: &mut Merged, files: &[Option<&Path>]) -> Result<report::compute::PlanningModels> {
    let mut known: Vec<(String, hilewm::model::config::ModelConfig)> = Vec::new();
    for p in files.iter().flatten() {
        let config = hilewm::model::load::ModelSource::read(p).with_context(|| format!("reading {} for the report's FLOPs", p.display()))?.config;
        known.push((hilewm::eval::identity::fingerprint(p)?, config));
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

/// `hilewm report`: the report files of merged results files, and GIFs of chosen episodes.
fn report_cmd(a: ReportArgs) -> Result<()> {
    let ReportArgs { results, out_dir, video, picture, weights, flat_weights, data, video_size, keep_videos, engine } = a;
    let (weights, flat_weights) = shipped_models(weights, flat_weights);
    let files = results.iter().map(|p| sweep::read_results(p)).collect::<hilewm::Result<Vec<_>>>()?;
    report::check_mergeable(&files)?;
    let mut m = report::merge(&files);
    if m.records.is_empty() {
        bail!("no finished cells in {}", results.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "));
    }
    // Video requests are resolved before anything is written.
    let picks = video.iter().map(|v| resolve_video(&m, v)).collect::<Result<Vec<_>>>()?;
    std::fs::create_dir_all(&out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    // No output may replace a results file being reported (or a model or dataset read).
    let mut inputs: Vec<(&str, &Path)> = results.iter().map(|p| ("results file", p.as_path())).collect();
    inputs.extend(weights.iter().map(|p| ("weights file", p.as_path())).chain(flat_weights.iter().map(|p| ("flat weights file", p.as_path()))));
    // Every re-run is checked against what its records came from before anything is written.
    let tags: Vec<String> = if picks.is_empty() {
        Vec::new()
    } else {
        let (dataset, bank) = data.paths()?;
        let fp = |p: Option<&Path>| p.map(Fingerprinted::of).transpose();
        let (dataset, bank) = (Fingerprinted::of(&dataset)?, fp(bank.as_deref())?);
        let models = [fp(weights.as_deref())?, fp(flat_weights.as_deref())?];
        picks.iter().map(|(i, _)| rerun_tag(&m, *i, &models, &dataset, bank.as_ref())).collect::<Result<_>>()?
    };
    let mut gifs = Vec::new();
    let mut media = report::Media::default();
    for ((i, eps), tag) in picks.iter().zip(&tags) {
        for e in eps {
            let file = video::gif_name(&m.records[*i].key, tag, *e);
            gifs.push(file.clone());
            media.gifs.push((file, *i, *e));
        }
    }
    media.pictures = picture.iter().map(|p| relative_to(p, &out_dir).with_context(|| format!("--picture {}", p.display()))).collect::<Result<_>>()?;
    let models = planning_models(&mut m, &[weights.as_deref(), flat_weights.as_deref()])?;
    let report_files = report::report_files(&m, &models, &media);
    for name in report_files.iter().map(|f| f.name).chain(gifs.iter().map(String::as_str)) {
        hilewm::outfile::check_output(&out_dir.join(name), &inputs).context("--out-dir")?;
    }
    let picks: Vec<_> = picks.into_iter().zip(tags).collect();
    let picks = if keep_videos { without_kept_videos(&m, picks, &out_dir, video_size) } else { picks };
    if !picks.is_empty() {
        let need_main = picks.iter().any(|((i, _), _)| m.records[*i].result.config.variant != Variant::Flat || flat_weights.is_none());
        let need_flat = flat_weights.is_some() && picks.iter().any(|((i, _), _)| m.records[*i].result.config.variant == Variant::Flat);
        if need_main && weights.is_none() {
            bail!("--video needs --weights (the model the cell ran with)");
        }
        // A cell re-runs at the precision it ran in: the models are opened once per precision.
        let mut opened: Vec<(hilewm::backend::Precision, Models)> = Vec::new();
        let ds = data.load()?;
        for ((i, eps), tag) in picks {
            let rec = &m.records[i];
            let precision = rec.result.config.precision;
            if !opened.iter().any(|(p, _)| *p == precision) {
                let e = EngineArgs { precision, ..engine };
                opened.push((precision, open_models(e, need_main.then_some(weights.as_deref()).flatten(), need_flat.then_some(flat_weights.as_deref()).flatten())?));
            }
            let models = &mut opened.iter_mut().find(|(p, _)| *p == precision).expect("opened above").1;
            let wm = models.for_variant(rec.result.config.variant)?;
            let traces = video::replay(&rec.result.config, wm, &ds, &eps)?;
            for t in traces {
                let p = out_dir.join(video::gif_name(&rec.key, &tag, t.episode));
                video::write_gif(&p, &t, video_size)?;
                let was = rec.result.records.get(t.episode).map(|r| (r.first_success_step, r.final_pos_error));
                let same = match was {
                    Some((f, e)) if f == t.first_success_step && (e - t.final_pos_error).abs() <= 1e-6 * e.abs().max(1.0) => "as recorded".to_string(),
                    Some((f, e)) => format!("recorded: first success {}, final pos error {e:.3}; the re-run differs", step_text(f)),
                    None => "no record".to_string(),
                };
                println!(
                    "{}: first success {}, final pos error {:.3} ({same}), {} frames",
                    p.display(),
                    step_text(t.first_success_step),
                    t.final_pos_error,
                    t.states.len()
                );
            }
        }
    }
    // Last, once every GIF it links exists: a failed or stopped re-run leaves no report.md
    // with dangling links (the report of an earlier run, if any, stays as it was).
    for f in &report_files {
        hilewm::outfile::write_atomic(&out_dir.join(f.name), f.text.as_bytes())?;
    }
    // The table, then the ceiling table when there is one.
    for f in report_files.iter().filter(|f| f.name.ends_with(".md")) {
        println!("{}", f.text);
    }
    println!("wrote {} to {}", report_files.iter().map(|f| f.name).collect::<Vec<_>>().join(", "), out_dir.display());
    Ok(())
}

/// The --video picks whose GIF is not yet in `out_dir` at the panel size `size` (a re-run
/// episode is several minutes of planning; a kept GIF is named on the output).
fn without_kept_videos(m: &Merged, picks: Vec<((usize, Vec<usize>), String)>, out_dir: &Path, size: usize) -> Vec<((usize, Vec<usize>), String)> {
    let (w, h) = video::gif_size(size);
    picks
        .into_iter()
        .filter_map(|((i, eps), tag)| {
            let run: Vec<usize> = eps
                .into_iter()
                .filter(|e| {
                    let p = out_dir.join(video::gif_name(&m.records[i].key, &tag, *e));
                    let kept = image::image_dimensions(&p).is_ok_and(|d| d == (w as u32, h as u32));
                    if kept {
                        println!("{}: kept (already in --out-dir at --video-size {size})", p.display());
                    }
                    !kept
                })
                .collect();
            (!run.is_empty()).then_some(((i, run), tag))
        })
        .collect()
}

/// The tag of what a re-run of record `i` is drawn from, once its model (of `models`: main,
/// flat), dataset and bank are shown to be the files the record's results header names.
fn rerun_tag(m: &Merged, i: usize, models: &[Option<Fingerprinted>; 2], dataset: &Fingerprinted, bank: Option<&Fingerprinted>) -> Result<String> {
    let rec = &m.records[i];
    let Some(id) = m.origins[i].and_then(|g| m.grids[g].identity.as_ref()) else {
        bail!("--video {}: its results file records no identity (no header, or a version 1 file), so no re-run can be shown to use the model and data of its records", rec.key);
    };
    let c = &rec.result.config;
    let flat = c.variant == Variant::Flat;
    let model = if flat { models[1].as_ref().or(models[0].as_ref()) } else { models[0].as_ref() };
    let files = hilewm::eval::identity::RerunFiles { model, dataset, bank };
    id.check_rerun(flat, c.simulator, files).with_context(|| format!("--video {}", rec.key))
}

/// `hilewm diagnose`: the high-level forecast errors on dataset trajectories.
fn diagnose_cmd(a: DiagnoseArgs) -> Result<()> {
    let DiagnoseArgs { weights, dataset, d, h_h, pairs, seed, variant, bank, preset, sets, engine, out, decoder, pictures, picture_rows } = a;
    if pairs == 0 {
        bail!("--pairs must be >= 1 (trajectory pairs the errors are averaged over)");
    }
    if pictures.is_some() && picture_rows == 0 {
        bail!("--picture-rows must be >= 1");
    }
    let mut variants = Vec::new();
    for name in &variant {
        let v = Variant::parse(name)?;
        if !matches!(v, Variant::Hilewm | Variant::HilewmC) {
            bail!("--variant must be hilewm or hilewm-c (the high-level solver to diagnose), got {name}");
        }
        if variants.contains(&v) {
            bail!("--variant lists {name} twice");
        }
        variants.push(v);
    }
    // The empirical bank comes from the training split when the pairs are the shipped held-out ones.
    let bank = match bank {
        Some(b) => b,
        None => {
            let train = shipped::path(shipped::TRAIN);
            if same_file(&shipped::path(shipped::HELDOUT), &dataset) && train.exists() {
                train
            } else {
                dataset.clone()
            }
        }
    };
    let inputs: Vec<(&str, &Path)> = [("weights file", weights.as_path()), ("dataset", dataset.as_path()), ("bank dataset", bank.as_path())]
        .into_iter()
        .chain(decoder.as_deref().map(|p| ("decoder file", p)))
        .collect();
    if let Some(p) = &pictures {
        super::env::require_extension(p, "png", "diagnose --pictures").context("--pictures")?;
        hilewm::outfile::check_output(p, &inputs).context("--pictures")?;
    }
    if let Some(p) = &out {
        hilewm::outfile::check_output(p, &inputs).context("--out")?;
    }
    // The offset's own preset when the paper has one, else d = 50's budgets.
    let name = preset.unwrap_or_else(|| if presets::find(&format!("pusht-d{d}")).is_ok() { format!("pusht-d{d}") } else { "pusht-d50".into() });
    let highs = variants
        .iter()
        .map(|&v| -> Result<_> {
            let mut cell = presets::find(&name)?.cell(v)?;
            if let Some(h) = cell.high.as_mut() {
                h.horizon = h_h;
            }
            cell = cell.with_overrides(&CellConfig::parse_sets(&sets)?)?;
            cell.high.context("the preset has no high-level config")
        })
        .collect::<Result<Vec<_>>>()?;
    let w = LoadedWeights::load(&weights)?;
    let dec = match &decoder {
        Some(p) => {
            let dec = Decoder::load(p).with_context(|| format!("--decoder {}", p.display()))?;
            dec.check_fits(w.config.latent_dim(), w.config.encoder.image_size(), &weights.display().to_string())
                .with_context(|| format!("--decoder {}", p.display()))?;
            Some(dec)
        }
        None => None,
    };
    let mut be = engine.open(&w)?;
    let ds = read_dataset(&dataset)?;
    // Only Hi-LeWM-C draws a bank.
    let bank_ds = if bank == dataset || !variants.contains(&Variant::HilewmC) { None } else { Some(read_dataset(&bank)?) };
    let mut runs = Vec::new();
    for (v, high) in variants.iter().zip(highs) {
        let (f, lat) = diagnose::forecast_latents(be.as_mut(), &ds, bank_ds.as_ref().unwrap_or(&ds), &ForecastSpec { offset: d, pairs, seed, high })?;
        print!("{}", diagnose::markdown(&f));
        runs.push((v.name(), f, lat));
    }
    if let Some(p) = out {
        let json = match runs.as_slice() {
            [(_, f, _)] => serde_json::to_value(f)?,
            _ => serde_json::Value::Object(runs.iter().map(|(v, f, _)| Ok((v.to_string(), serde_json::to_value(f)?))).collect::<Result<_>>()?),
        };
        hilewm::outfile::write_atomic(&p, (serde_json::to_string_pretty(&json)? + "\n").as_bytes())?;
    }
    if let (Some(p), Some(dec)) = (&pictures, &dec) {
        let plans: Vec<_> = runs.iter().map(|(v, _, l)| (*v, l)).collect();
        let pic = pictures::subgoal_grid(&ds, &plans, dec, picture_rows)?;
        super::env::save_png(p, &pic.rgb, pic.width, pic.height)?;
        let names: Vec<&str> = plans.iter().map(|(v, _)| *v).collect();
        println!("{}: {} rows of {}", p.display(), pic.rows, pictures::columns(&names).join(" | "));
    }
    Ok(())
}

/// `p`'s path inside `dir`, as report.md links it; an error when it is missing or elsewhere.
fn relative_to(p: &Path, dir: &Path) -> Result<String> {
    let (fp, fd) = (p.canonicalize().context("no such file")?, dir.canonicalize()?);
    let rel = fp.strip_prefix(&fd).map_err(|_| anyhow::anyhow!("the picture must lie inside --out-dir {} (report.md links it by a relative path)", dir.display()))?;
    Ok(rel.to_string_lossy().replace('\\', "/"))
}

/// Whether two paths name one file (so a relative and an absolute spelling agree).
fn same_file(a: &Path, b: &Path) -> bool {
    matches!((a.canonicalize(), b.canonicalize()), (Ok(x), Ok(y)) if x == y)
}

/// The grid, shard and how many of its cells are left.
fn print_plan(g: &sweep::Grid, (si, sn): (usize, usize), cells: usize, todo: usize) {
    println!("grid {} (hash {}): {} cells; shard {si}/{sn}: {cells} cells, {} done, {todo} to run", g.name, g.hash(), g.cells.len(), cells - todo);
}

fn open_models(engine: EngineArgs, main: Option<&Path>, flat: Option<&Path>) -> Result<Models> {
    let open = |p: Option<&Path>| -> Result<Option<Box<dyn hilewm::backend::WorldModel>>> {
        match p {
            Some(p) => {
                let w = LoadedWeights::load(p)?;
                Ok(Some(engine.open(&w)?))
            }
            None => Ok(None),
        }
    };
    Ok(Models { main: open(main)?, flat: open(flat)? })
}

/// `CELL:EPISODES` -> (record index, episode positions).
fn resolve_video(m: &Merged, spec: &str) -> Result<(usize, Vec<usize>)> {
    let (sel, eps) = spec.rsplit_once(':').with_context(|| format!("--video '{spec}' is not CELL:EPISODES (e.g. {}:0,1)", m.records[0].key))?;
    let eps: Vec<usize> = eps.split(',').map(|e| e.trim().parse::<usize>()).collect::<std::result::Result<_, _>>().with_context(|| format!("--video '{spec}': episodes must be comma-separated numbers"))?;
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
            if let Some(e) = eps.iter().find(|&&e| e >= n) {
                bail!("--video '{spec}': episode {e} out of range (cell {} has {n} episodes)", m.records[*i].key);
            }
            Ok((*i, eps))
        }
        [] => bail!("--video '{spec}': no cell key contains '{sel}', nor is it PRESET/VARIANT/SEED of a cell (keys are in cells.csv)"),
        many => bail!(
            "--video '{spec}': '{sel}' matches {} cells ({}{}); give more of the key",
            many.len(),
            many.iter().take(4).map(|&i| m.records[i].key.as_str()).collect::<Vec<_>>().join(", "),
            if many.len() > 4 { ", ..." } else { "" }
        ),
    }
}

/// A first-success step for people: the step, or "none".
fn step_text(step: Option<usize>) -> String {
    step.map_or_else(|| "none".to_string(), |s| format!("at step {s}"))
}
