//! `hilewm sweep`, `hilewm report` and `hilewm diagnose`.
use super::data::{CellRunArgs, DataArgs};
use super::engine::EngineArgs;
use super::progress::Progress;
use anyhow::Result;
use clap::{Args, Subcommand};
use hilewm::eval::jobs::report::ReportRequest;
use hilewm::eval::jobs::sweep::{cell_line, grid_options, shard_of, SweepPlan, SweepRequest};
use hilewm::eval::jobs::diagnose::DiagnoseRequest;
use hilewm::eval::jobs::{self, Event};
use hilewm::eval::Variant;
use std::path::PathBuf;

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
    #[command(flatten)]
    pub run: CellRunArgs,
    /// Run each cell in parts of at most N episodes, each kept in OUT.parts as it finishes:
    /// an interrupted cell then resumes from its last finished part instead of its start.
    /// The cell's record goes to --out when its last part ends (docs/sweeps.md).
    #[arg(long, value_name = "N")]
    pub chunk: Option<usize>,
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
    /// The representation table (the paper's appendix) of the cells of several high levels,
    /// one model file per variant, beside the simulator's cells for the planner's ceiling
    /// (results/repr/README.md).
    #[arg(long)]
    pub representation: bool,
    #[command(flatten)]
    pub engine: EngineArgs,
}

#[derive(Args)]
pub struct DiagnoseArgs {
    /// A Hi-LeWM model file.
    #[arg(long)]
    pub weights: PathBuf,
    #[command(flatten)]
    pub data: DataArgs,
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

impl SweepArgs {
    /// The library request of these flags.
    pub fn request(&self) -> Result<SweepRequest> {
        Ok(SweepRequest {
            grid: self.grid.clone(),
            options: grid_options(self.episodes, self.seeds.clone(), &self.run.sets, self.run.engine.precision)?,
            weights: self.weights.clone(),
            flat_weights: self.flat_weights.clone(),
            data: self.data.source(),
            out: self.run.out.clone(),
            shard: shard_of(self.shard.as_deref())?,
            plan: self.plan.clone(),
            chunk: self.chunk,
            engine: self.run.engine.engine(),
        })
    }
}

/// `hilewm sweep`: the shard's pending cells, each appended to --out as it finishes.
fn sweep_cmd(a: SweepArgs) -> Result<()> {
    if a.list {
        print!("{}", jobs::sweep::builtin_grids_text());
        return Ok(());
    }
    let req = a.request()?;
    if a.dry_run {
        print!("{}", jobs::sweep::plan(&req)?.text());
        return Ok(());
    }
    let bar = Progress::new()?;
    let t0 = std::time::Instant::now();
    let outcome = jobs::sweep::run(&req, &mut |p: &SweepPlan| println!("{}", p.summary()), &mut |ev| match bar.show(ev, &|i, n, key| format!("[{}/{n}] {key}", i + 1)) {
        Some(Event::PartDone { index, of, part, episodes }) => bar.println(&part.line(index, of, episodes)),
        Some(Event::CellDone { index, of, record, .. }) => bar.println(&cell_line(index, of, record, t0.elapsed().as_secs_f64())),
        _ => {}
    })?;
    bar.finish();
    println!("{}", outcome.summary());
    Ok(())
}

/// `hilewm report`: the report files of merged results files, and GIFs of chosen episodes.
fn report_cmd(a: ReportArgs) -> Result<()> {
    let req = ReportRequest {
        results: a.results,
        out_dir: a.out_dir,
        videos: a.video,
        pictures: a.picture,
        weights: a.weights,
        flat_weights: a.flat_weights,
        data: a.data.source(),
        video_size: a.video_size,
        keep_videos: a.keep_videos,
        engine: a.engine.engine(),
        representation: a.representation,
    };
    let size = req.video_size;
    let outcome = jobs::report::run(&req, &mut |ev| match ev {
        Event::Gif(g) => println!("{}", g.text(size)),
        Event::Note(n) => eprintln!("{n}"),
        _ => {}
    })?;
    print!("{}", outcome.summary(&req.out_dir));
    Ok(())
}

/// `hilewm diagnose`: the high-level forecast errors on dataset trajectories.
fn diagnose_cmd(a: DiagnoseArgs) -> Result<()> {
    let variants = a.variant.iter().map(|v| Variant::parse(v)).collect::<hilewm::Result<Vec<_>>>()?;
    let req = DiagnoseRequest {
        weights: a.weights,
        data: a.data.source(),
        offset: a.d,
        stages: a.h_h,
        pairs: a.pairs,
        seed: a.seed,
        variants,
        preset: a.preset,
        sets: a.sets,
        engine: a.engine.engine(),
        out: a.out,
        decoder: a.decoder,
        pictures: a.pictures,
        picture_rows: a.picture_rows,
    };
    let outcome = jobs::diagnose::run(&req, &mut |ev| {
        if let Event::Note(n) = ev {
            eprintln!("{n}")
        }
    })?;
    print!("{}", outcome.text(req.pictures.as_deref()));
    Ok(())
}
