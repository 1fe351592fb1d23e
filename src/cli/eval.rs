//! `hilewm eval`: one cell (variant + preset + overrides) over one or more seeds.
use anyhow::{bail, Context, Result};
use clap::Subcommand;
use super::engine::EngineArgs;
use super::data::{weights_for, DataArgs, RunInputs};
use super::recording::Recording;
use hilewm::eval::presets;
use hilewm::eval::run::{check_cell, run_cell_on_simulator_recording, run_cell_recording, Record};
use hilewm::eval::sweep::{self, cell_key, Appender, Grid, GridCell, Header, SweepRecord};
use hilewm::outfile::WriterLock;
use hilewm::eval::{CellConfig, Variant};
use hilewm::model::load::LoadedWeights;
use super::progress::Progress;
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum EvalCmd {
    /// Evaluate one planner configuration on PushT (E episodes batched through one backend).
    #[command(group = clap::ArgGroup::new("recording").multiple(true).args(["record_episodes", "record_probes"]))]
    Eval {
        /// Model file (LeWM for flat; Hi-LeWM for hierarchical variants). Default: the
        /// shipped one in weights/pusht/.
        #[arg(long)]
        weights: Option<PathBuf>,
        /// Plan with PushT's own simulator as the world model (true states as latents): the
        /// planner's ceiling. The flat and oracle variants (the oracle's waypoints are the
        /// dataset's states); no model (but see --latent-cost).
        #[arg(long)]
        simulator: bool,
        /// With --simulator: score its end states by the LeWM's (--weights, default the shipped
        /// one) latent distance to the goal, as the model scores its predictions: perfect
        /// dynamics, the model's encoder and cost. What that encoder lets a planner reach.
        #[arg(long, requires = "simulator")]
        latent_cost: bool,
        #[command(flatten)]
        data: DataArgs,
        /// flat, hilewm, hilewm-c or oracle.
        #[arg(long, required_unless_present = "list_presets")]
        variant: Option<String>,
        /// A paper configuration, e.g. pusht-d50 or pusht-d50-staged (`--list-presets`).
        #[arg(long, default_value = "pusht-d50")]
        preset: String,
        /// Episodes per seed [default: the preset's, 50].
        #[arg(long)]
        episodes: Option<usize>,
        /// Comma-separated seeds; several give the mean over seeds with its interval [default: 42].
        #[arg(long, value_delimiter = ',')]
        seeds: Vec<u64>,
        /// Run the high level staged (plan once, follow targets by stage).
        #[arg(long)]
        staged: bool,
        /// TOML file of overrides (any cell config field).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Override one field, e.g. --set low.cem.samples=64 (repeatable).
        #[arg(long = "set")]
        sets: Vec<String>,
        #[command(flatten)]
        engine: EngineArgs,
        /// Results file (JSON lines: a header, then one record per seed), created or resumed:
        /// seeds already in it are not run again.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Write the executed episodes (every state from the start, the planner's actions, and
        /// frames) as a dataset file: episode `k * E + i` is episode i of the k-th seed.
        #[arg(long)]
        record_episodes: Option<PathBuf>,
        /// Write, for every low-level solve of every env still planning, the trajectories of
        /// the solve's plan and of --probes of its candidates (the lowest-cost one of evenly
        /// spaced solver iterations), simulated from the state it planned from, as a dataset
        /// file: what the planner believed good against what it does, to train a model on.
        #[arg(long)]
        record_probes: Option<PathBuf>,
        /// Candidates kept per solve besides its plan, with --record-probes.
        #[arg(long, default_value_t = 8, requires = "record_probes", value_parser = clap::value_parser!(u64).range(1..))]
        probes: u64,
        /// Pixels per side of the recorded frames (0: states and actions only).
        #[arg(long, default_value_t = 64, requires = "recording")]
        record_image_size: usize,
        /// Print the resolved config and exit.
        #[arg(long)]
        dry_run: bool,
        /// Print the names of the paper configurations (`--preset`) and exit.
        #[arg(long)]
        list_presets: bool,
    },
}

pub fn run(cmd: EvalCmd) -> Result<()> {
    let EvalCmd::Eval { weights, simulator, latent_cost, data, variant, preset, episodes, seeds, staged, config, sets, engine, out, record_episodes, record_probes, probes, record_image_size, dry_run, list_presets } = cmd;
    if list_presets {
        for n in presets::names().into_iter().chain(presets::solver_names()) {
            println!("{n}");
        }
        return Ok(());
    }
    let variant = Variant::parse(&variant.context("--variant is required")?)?;
    let p = presets::find(&preset)?;
    let mut cfg = p.cell(variant)?;
    if let Some(path) = &config {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let t: toml::Table = toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
        cfg = cfg.with_overrides(&t)?;
    }
    cfg = cfg.with_overrides(&CellConfig::parse_sets(&sets)?)?;
    if let Some(n) = episodes {
        cfg.episodes = n;
    }
    if staged {
        cfg.staged = true;
    }
    // Before the cell keys are made: the simulator is part of what a cell is.
    cfg.simulator = simulator;
    cfg.latent_cost = latent_cost;
    if simulator && !latent_cost && weights.is_some() {
        bail!("--simulator plans without a model; --weights goes with it only to score end states (--latent-cost)");
    }
    // A reduced --precision is recorded in the cell (f32 leaves it as the config says).
    if engine.precision != hilewm::backend::Precision::F32 {
        cfg.precision = engine.precision;
    }
    cfg.validate()?;
    let seeds = if seeds.is_empty() { vec![cfg.seed] } else { seeds };
    hilewm::eval::sweep::check_seeds(&seeds).context("--seeds")?;
    if dry_run {
        // One resolved cell per seed, each with its own seed and key.
        for &s in &seeds {
            let c = CellConfig { seed: s, ..cfg.clone() };
            println!("# cell {}\n{}", hilewm::eval::sweep::cell_key(&c), toml::to_string(&c)?);
        }
        return Ok(());
    }
    let weights = match (simulator, latent_cost) {
        (true, false) => None,
        (true, true) => Some(weights_for(weights, Variant::Flat)?),
        (false, _) => Some(weights_for(weights, variant)?),
    };
    let (dataset, bank) = data.paths()?;
    let inputs = RunInputs { weights: weights.clone(), flat_weights: None, dataset, bank, others: config.iter().map(|c| ("config file", c.clone())).collect() };
    // The --out file is a results file of a one-row grid (one cell per seed): the same header,
    // lock, identity and resume as a sweep's.
    let cells: Vec<GridCell> = seeds
        .iter()
        .map(|&s| {
            let c = CellConfig { seed: s, ..cfg.clone() };
            GridCell { key: cell_key(&c), preset: preset.clone(), config: c }
        })
        .collect();
    let grid = Grid { name: format!("eval-{}-{preset}", variant.name()), cells };
    for (path, flag) in [(&record_episodes, "--record-episodes"), (&record_probes, "--record-probes")] {
        if let Some(path) = path {
            inputs.check_output(path).context(flag)?;
            if out.as_ref().is_some_and(|o| o == path) {
                bail!("{flag} and --out name the same file {}", path.display());
            }
        }
    }
    if record_episodes.is_some() && record_episodes == record_probes {
        bail!("--record-episodes and --record-probes name the same file");
    }
    let recording = record_episodes.is_some() || record_probes.is_some();
    let renderer = match (recording, record_image_size) {
        (true, n) if n > 0 => Some(hilewm::env::pusht::Renderer::new(n).context("--record-image-size")?),
        _ => None,
    };
    let results = match &out {
        Some(path) => {
            inputs.check_output(path).context("--out")?;
            let lock = WriterLock::acquire(path)?;
            let resume = sweep::inspect(path, &grid)?;
            Some((path, lock, resume))
        }
        None => None,
    };
    let ds = data.load()?;
    let loaded = weights.as_deref().map(LoadedWeights::load).transpose()?;
    // The planning model; None plans with the simulator (scored by `loaded` with --latent-cost).
    let mut be = match &loaded {
        Some(w) if !simulator => {
            let be = engine.open(w)?;
            for c in &grid.cells {
                check_cell(&c.config, be.as_ref(), &ds)?;
            }
            Some(be)
        }
        _ => None,
    };
    let mut appender = None;
    if let Some((path, _, resume)) = &results {
        let (kind, precision) = be.as_ref().map_or_else(|| ("simulator".to_string(), hilewm::backend::Precision::F32), |b| (b.describe().backend, b.precision()));
        let identity = inputs.identity(&kind, precision)?;
        sweep::check_identity(path, resume, &identity)?;
        appender = Some(Appender::open(path, &Header::of_run(&grid, identity), resume)?);
    }
    let out_name = out.as_ref().map_or(String::new(), |p| p.display().to_string());
    // Each recording is written as each seed finishes; a rerun resumes the ones it holds.
    let done: Vec<String> = results.as_ref().map_or(Vec::new(), |(_, _, r)| grid.cells.iter().filter(|c| r.done.contains(&c.key)).map(|c| c.key.clone()).collect());
    let mut recordings = Vec::new();
    for (path, what) in [(&record_episodes, "executed episodes".to_string()), (&record_probes, format!("probe plans ({probes} per solve besides its plan)"))] {
        recordings.push(path.as_ref().map(|p| Recording::open(p, what, &done, renderer.as_ref(), &out_name)).transpose()?);
    }
    let source = format!("hilewm eval --variant {} --preset {preset}, seeds {:?}", variant.name(), seeds);
    let mut rates = Vec::new();
    for cell in &grid.cells {
        let (c, s) = (&cell.config, cell.config.seed);
        let done = results.as_ref().and_then(|(_, _, r)| r.records.iter().find(|r| r.key == cell.key));
        let r = match done {
            Some(rec) => {
                println!("seed {s}: already in {out_name} (delete the file or give another --out to run it again)");
                rec.result.clone()
            }
            None => {
                let bar = Progress::new()?;
                bar.start(&format!("{} {} seed {s}", variant.name(), preset), c.budget() as u64);
                let n = c.episodes;
                let mut tick = |step: usize, _budget: usize, k: usize| bar.update(step as u64, format!("success {k}/{n}"));
                let record = Record { executed: record_episodes.is_some(), probes: if record_probes.is_some() { probes as usize } else { 0 } };
                let (r, kept) = match be.as_mut() {
                    Some(be) => run_cell_recording(c, be.as_mut(), &ds, record, &mut tick)?,
                    None => {
                        let encoder = loaded.as_ref().map(|w| engine.open(w)).transpose()?;
                        run_cell_on_simulator_recording(c, &ds, encoder, record, &mut tick)?
                    }
                };
                bar.finish();
                if let Some(a) = appender.as_mut() {
                    a.append(&SweepRecord { key: cell.key.clone(), preset: preset.clone(), result: r.clone() })?;
                }
                for (rec, eps) in recordings.iter_mut().zip([&kept.executed, &kept.probes]) {
                    if let Some(rec) = rec {
                        rec.add(&cell.key, eps, renderer.as_ref(), &source)?;
                    }
                }
                r
            }
        };
        let sm = &r.summary;
        println!(
            "{} {preset} seed {s}: success {:.1}% ({}/{}), mean final pos error {:.1}, {:.3} s/step (overhead {:.2} ms/step), plan {:.1} s of {:.1} s, {} rollout steps per episode",
            hilewm::eval::report::label(c),
            sm.success_rate,
            sm.successes,
            sm.episodes,
            sm.mean_final_pos_error,
            sm.wall_seconds_per_step,
            sm.overhead_seconds_per_step * 1e3,
            sm.plan_seconds,
            sm.wall_seconds,
            sm.low_rollout_steps + sm.high_rollout_steps
        );
        rates.push((sm.success_rate, sm.successes, sm.episodes));
    }
    let (k, n) = rates.iter().fold((0, 0), |(k, n), r| (k + r.1, n + r.2));
    if let Some(first) = grid.cells.first() {
        println!("{}", hilewm::eval::report::summary(&first.config, &preset, &rates.iter().map(|r| r.0).collect::<Vec<_>>(), k, n));
    }
    Ok(())
}
