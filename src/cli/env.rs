//! PushT subcommands: sim, render, collect, replay, expert-stats.
use std::path::PathBuf;

use clap::Args;
use hilewm::data::sim::{self, expert_config};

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
            let states = sim::simulate_file(&a.state, &a.actions, a.frames, &a.out)?;
            println!("{states} states -> {}", a.out.display());
        }
        EnvCmd::Render(a) => sim::render_png(&a.state, a.size, &a.out)?,
        EnvCmd::Collect(a) => {
            let report = sim::collect_expert(&a.out, a.episodes, a.seed, a.image_size, a.shard_episodes, a.expert.as_deref())?;
            println!("{}", report.summary(&a.out));
        }
        EnvCmd::Replay(a) => {
            let frames = sim::replay_gif(&a.dataset, a.episode, a.size, &a.out)?;
            println!("episode {}: {frames} frames -> {}", a.episode, a.out.display());
        }
        EnvCmd::ExpertStats(a) => {
            let stats = sim::expert_stats(a.episodes, a.seed, &a.offsets, &expert_config(a.expert.as_deref())?)?;
            print!("{}", stats.markdown(a.seed));
        }
    }
    Ok(())
}
