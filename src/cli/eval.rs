//! `hilewm eval`: one cell (variant + preset + overrides) over one or more seeds.
use super::data::DataArgs;
use super::engine::EngineArgs;
use super::progress::Progress;
use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use hilewm::eval::jobs::evaluate::{self, CellSpec, EvalRequest, Recordings};
use hilewm::eval::jobs::Event;
use hilewm::eval::{presets, Variant};
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum EvalCmd {
    /// Evaluate one planner configuration on PushT (E episodes batched through one backend).
    Eval(EvalArgs),
}

#[derive(Args)]
#[command(group = clap::ArgGroup::new("recording").multiple(true).args(["record_episodes", "record_probes"]))]
pub struct EvalArgs {
    /// Model file (LeWM for flat; Hi-LeWM for hierarchical variants). Default: the
    /// shipped one in weights/pusht/.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Plan with PushT's own simulator as the world model (true states as latents): the
    /// planner's ceiling. The flat and oracle variants (the oracle's waypoints are the
    /// dataset's states); no model (but see --latent-cost).
    #[arg(long)]
    pub simulator: bool,
    /// With --simulator: score its end states by the LeWM's (--weights, default the shipped
    /// one) latent distance to the goal, as the model scores its predictions: perfect
    /// dynamics, the model's encoder and cost. What that encoder lets a planner reach.
    #[arg(long, requires = "simulator")]
    pub latent_cost: bool,
    #[command(flatten)]
    pub data: DataArgs,
    /// flat, hilewm, hilewm-c or oracle.
    #[arg(long, required_unless_present = "list_presets")]
    pub variant: Option<String>,
    /// A paper configuration, e.g. pusht-d50 or pusht-d50-staged (`--list-presets`).
    #[arg(long, default_value = "pusht-d50")]
    pub preset: String,
    /// Episodes per seed [default: the preset's, 50].
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Comma-separated seeds; several give the mean over seeds with its interval [default: 42].
    #[arg(long, value_delimiter = ',')]
    pub seeds: Vec<u64>,
    /// Run the high level staged (plan once, follow targets by stage).
    #[arg(long)]
    pub staged: bool,
    /// TOML file of overrides (any cell config field).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override one field, e.g. --set low.cem.samples=64 (repeatable).
    #[arg(long = "set")]
    pub sets: Vec<String>,
    #[command(flatten)]
    pub engine: EngineArgs,
    /// Results file (JSON lines: a header, then one record per seed), created or resumed:
    /// seeds already in it are not run again.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write the executed episodes (every state from the start, the planner's actions, and
    /// frames) as a dataset file: episode `k * E + i` is episode i of the k-th seed.
    #[arg(long)]
    pub record_episodes: Option<PathBuf>,
    /// Write, for every low-level solve of every env still planning, the trajectories of
    /// the solve's plan and of --probes of its candidates (the lowest-cost one of evenly
    /// spaced solver iterations), simulated from the state it planned from, as a dataset
    /// file: what the planner believed good against what it does, to train a model on.
    #[arg(long)]
    pub record_probes: Option<PathBuf>,
    /// Candidates kept per solve besides its plan, with --record-probes.
    #[arg(long, default_value_t = 8, requires = "record_probes", value_parser = clap::value_parser!(u64).range(1..))]
    pub probes: u64,
    /// Pixels per side of the recorded frames (0: states and actions only).
    #[arg(long, default_value_t = 64, requires = "recording")]
    pub record_image_size: usize,
    /// Print the resolved config and exit.
    #[arg(long)]
    pub dry_run: bool,
    /// Print the names of the paper configurations (`--preset`) and exit.
    #[arg(long)]
    pub list_presets: bool,
}

impl EvalArgs {
    /// The library request of these flags.
    fn request(&self) -> Result<EvalRequest> {
        let variant = Variant::parse(self.variant.as_deref().context("--variant is required")?)?;
        let cell = CellSpec {
            variant,
            preset: self.preset.clone(),
            config_file: self.config.clone(),
            sets: self.sets.clone(),
            episodes: self.episodes,
            staged: self.staged,
            simulator: self.simulator,
            latent_cost: self.latent_cost,
            precision: self.engine.precision,
        };
        let record = Recordings { episodes: self.record_episodes.clone(), probes: self.record_probes.clone(), probes_per_solve: self.probes as usize, image_size: self.record_image_size };
        Ok(EvalRequest { cell, seeds: self.seeds.clone(), weights: self.weights.clone(), data: self.data.source(), out: self.out.clone(), record, engine: self.engine.engine() })
    }
}

pub fn run(cmd: EvalCmd) -> Result<()> {
    let EvalCmd::Eval(a) = cmd;
    if a.list_presets {
        for n in presets::names().into_iter().chain(presets::solver_names()) {
            println!("{n}");
        }
        return Ok(());
    }
    let req = a.request()?;
    if a.dry_run {
        // One resolved cell per seed, each with its own seed and key.
        for c in req.grid()?.cells {
            println!("# cell {}\n{}", c.key, toml::to_string(&c.config)?);
        }
        return Ok(());
    }
    let preset = req.cell.preset.as_str();
    let out_name = req.out.as_ref().map_or(String::new(), |p| p.display().to_string());
    let bar = Progress::new()?;
    let outcome = evaluate::run(&req, &mut |ev| match bar.show(ev, &|_, _, label| label.to_string()) {
        Some(Event::Recorded { path, what, episodes, rows }) => {
            bar.finish();
            println!("{episodes} {what}, {rows} rows -> {}", path.display());
        }
        Some(Event::CellDone { record, resumed, .. }) => {
            bar.finish();
            let (s, sm) = (record.result.config.seed, &record.result.summary);
            if resumed {
                println!("seed {s}: already in {out_name} (delete the file or give another --out to run it again)");
            }
            println!(
                "{} {preset} seed {s}: success {:.1}% ({}/{}), mean final pos error {:.1}, {:.3} s/step (overhead {:.2} ms/step), plan {:.1} s of {:.1} s, {} rollout steps per episode",
                hilewm::eval::report::label(&record.result.config),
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
        }
        _ => {}
    })?;
    let rates: Vec<f64> = outcome.runs.iter().map(|r| r.result.summary.success_rate).collect();
    let (k, n) = outcome.runs.iter().fold((0, 0), |(k, n), r| (k + r.result.summary.successes, n + r.result.summary.episodes));
    if let Some(first) = outcome.runs.first() {
        let random = req.weights.as_deref().is_some_and(hilewm::eval::identity::written_by_init_random);
        println!("{}", hilewm::eval::report::summary(&first.result.config, preset, random, &rates, k, n));
    }
    Ok(())
}
