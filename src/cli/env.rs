//! PushT subcommands: sim, render, collect, replay, expert-stats.
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use hilewm::data::sim::{self, default_shard_episodes, expert_config, parse_state};
use hilewm::data::{self, CollectOptions};
use hilewm::env::pusht::Renderer;
use hilewm::outfile::{check_output, require_extension, write_png as save_png};

#[derive(clap::Subcommand)]
pub enum EnvCmd {
    /// Replay actions (safetensors `actions` [T,2]) from a state; write `states` [T+1,7] (f64;
    /// row 0 = right after set_state, extra substep included) and optionally `frames`.
    Sim(SimArgs),
    /// Render one state to a PNG.
    Render(RenderArgs),
    /// Collect scripted-expert episodes: one `.safetensors` file, or a resumable folder of shards.
    Collect(CollectArgs),
    /// Write one dataset episode as an animated GIF (rendered from its states).
    Replay(ReplayArgs),
    /// Statistics of the scripted expert: block motion per goal offset, episode lengths.
    ExpertStats(ExpertStatsArgs),
}

#[derive(Args)]
pub struct SimArgs {
    /// "agent_x,agent_y,block_x,block_y,angle,agent_vx,agent_vy"
    #[arg(long, allow_hyphen_values = true)]
    pub state: String,
    #[arg(long)]
    pub actions: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
    /// Also render every state at this size into `frames` [T+1,S,S,3] u8.
    #[arg(long)]
    pub frames: Option<usize>,
}

#[derive(Args)]
pub struct RenderArgs {
    #[arg(long, allow_hyphen_values = true)]
    pub state: String,
    #[arg(long, default_value_t = 224)]
    pub size: usize,
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Args)]
pub struct CollectArgs {
    #[arg(long)]
    pub episodes: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Store frames at this size (omit to store states only).
    #[arg(long)]
    pub image_size: Option<usize>,
    /// Episodes per shard (default 200, fewer with large frames: shards stay near 512 MB).
    #[arg(long)]
    pub shard_episodes: Option<usize>,
    /// The expert's knobs as JSON, inline (`--expert '{"explore": 0.5}'`) or in a file: any
    /// subset of the fields of docs/pusht.md's scripted expert; omitted fields and no
    /// --expert mean the defaults.
    #[arg(long)]
    pub expert: Option<PathBuf>,
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Args)]
pub struct ReplayArgs {
    pub dataset: PathBuf,
    /// Position of the episode in the dataset (0-based).
    #[arg(long)]
    pub episode: usize,
    #[arg(long, default_value_t = 224)]
    pub size: usize,
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Args)]
pub struct ExpertStatsArgs {
    #[arg(long, default_value_t = 300)]
    pub episodes: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, value_delimiter = ',', default_value = "25,50,75")]
    pub offsets: Vec<usize>,
    /// As `collect --expert`.
    #[arg(long)]
    pub expert: Option<PathBuf>,
}

pub fn run(cmd: EnvCmd) -> anyhow::Result<()> {
    match cmd {
        EnvCmd::Sim(a) => {
            check_output(&a.out, &[("actions file", &a.actions)]).context("--out")?;
            let states = sim::simulate(&parse_state(&a.state)?, &sim::read_actions(&a.actions)?, a.frames, &a.out)?;
            println!("{states} states -> {}", a.out.display());
            Ok(())
        }
        EnvCmd::Render(a) => {
            require_extension(&a.out, "png", "render")?;
            check_output(&a.out, &[]).context("--out")?;
            let s = parse_state(&a.state)?;
            Ok(save_png(&a.out, &Renderer::new(a.size)?.render(&s), a.size, a.size)?)
        }
        EnvCmd::Collect(a) => collect(a),
        EnvCmd::Replay(a) => {
            require_extension(&a.out, "gif", "replay")?;
            check_output(&a.out, &[("dataset", &a.dataset)]).context("--out")?;
            let frames = sim::replay_gif(&a.dataset, a.episode, a.size, &a.out)?;
            println!("episode {}: {frames} frames -> {}", a.episode, a.out.display());
            Ok(())
        }
        EnvCmd::ExpertStats(a) => expert_stats(a),
    }
}

/// `hilewm collect`: the scripted expert's episodes as a dataset.
fn collect(a: CollectArgs) -> anyhow::Result<()> {
    let out = &a.out;
    if out.extension().is_some_and(|e| e == "safetensors") {
        check_output(out, &[]).context("--out")?;
    }
    let shard_episodes = a.shard_episodes.unwrap_or_else(|| default_shard_episodes(a.image_size));
    let expert = expert_config(a.expert.as_deref())?;
    let opts = CollectOptions { episodes: a.episodes, seed: a.seed, image_size: a.image_size, shard_episodes, expert, progress: true };
    println!("{}", data::collect(out, &opts)?.summary(out));
    Ok(())
}

/// `hilewm expert-stats`: how far the expert moves the block in d steps, as a markdown table.
fn expert_stats(a: ExpertStatsArgs) -> anyhow::Result<()> {
    let stats = sim::expert_stats(a.episodes, a.seed, &a.offsets, &expert_config(a.expert.as_deref())?)?;
    print!("{}", stats.markdown(a.seed));
    Ok(())
}
