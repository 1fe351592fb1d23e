//! `hilewm eval`: one cell (variant + preset + overrides) over one or more seeds.
use super::data::{CellRunArgs, DataArgs};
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
    #[command(flatten)]
    pub run: CellRunArgs,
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
            sets: self.run.sets.clone(),
            episodes: self.episodes,
            staged: self.staged,
            simulator: self.simulator,
            latent_cost: self.latent_cost,
            precision: self.run.engine.precision,
        };
        let record = Recordings { episodes: self.record_episodes.clone(), probes: self.record_probes.clone(), probes_per_solve: self.probes as usize, image_size: self.record_image_size };
        Ok(EvalRequest { cell, seeds: self.seeds.clone(), weights: self.weights.clone(), data: self.data.source(), out: self.run.out.clone(), record, engine: self.run.engine.engine() })
    }
}

pub fn run(cmd: EvalCmd) -> Result<()> {
    let EvalCmd::Eval(a) = cmd;
    if a.list_presets {
        presets::all_names().iter().for_each(|n| println!("{n}"));
        return Ok(());
    }
    let req = a.request()?;
    if a.dry_run {
        print!("{}", req.dry_run()?);
        return Ok(());
    }
    let bar = Progress::new()?;
    let outcome = evaluate::run(&req, &mut |ev| match bar.show(ev, &|_, _, label| label.to_string()) {
        Some(Event::Recorded { path, what, episodes, rows }) => {
            bar.finish();
            println!("{episodes} {what}, {rows} rows -> {}", path.display());
        }
        Some(Event::CellDone { record, resumed, .. }) => {
            bar.finish();
            println!("{}", req.cell_text(record, resumed));
        }
        _ => {}
    })?;
    req.summary_of(&outcome).into_iter().for_each(|l| println!("{l}"));
    Ok(())
}
