//! PushT subcommands: sim, render, collect, replay, expert-stats.
use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use hilewm::data::{self, CollectOptions};
use hilewm::env::pusht::expert::{expert_episode, offset_stats, ExpertConfig};
use hilewm::env::pusht::{PushT, Renderer, State};
use hilewm::outfile::{check_output, require_extension, write_png as save_png};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};

#[derive(clap::Subcommand)]
pub enum EnvCmd {
    /// Replay actions (safetensors `actions` [T,2]) from a state; write `states` [T+1,7] (f64;
    /// row 0 = right after set_state, extra substep included) and optionally `frames`.
    Sim {
        /// "agent_x,agent_y,block_x,block_y,angle,agent_vx,agent_vy"
        #[arg(long, allow_hyphen_values = true)]
        state: String,
        #[arg(long)]
        actions: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Also render every state at this size into `frames` [T+1,S,S,3] u8.
        #[arg(long)]
        frames: Option<usize>,
    },
    /// Render one state to a PNG.
    Render {
        #[arg(long, allow_hyphen_values = true)]
        state: String,
        #[arg(long, default_value_t = 224)]
        size: usize,
        #[arg(long)]
        out: PathBuf,
    },
    /// Collect scripted-expert episodes: one `.safetensors` file, or a resumable folder of shards.
    Collect {
        #[arg(long)]
        episodes: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Store frames at this size (omit to store states only).
        #[arg(long)]
        image_size: Option<usize>,
        /// Episodes per shard (default 200, fewer with large frames: shards stay near 512 MB).
        #[arg(long)]
        shard_episodes: Option<usize>,
        /// The expert's knobs as JSON, inline (`--expert '{"explore": 0.5}'`) or in a file: any
        /// subset of the fields of docs/pusht.md's scripted expert; omitted fields and no
        /// --expert mean the defaults.
        #[arg(long)]
        expert: Option<PathBuf>,
        #[arg(long)]
        out: PathBuf,
    },
    /// Write one dataset episode as an animated GIF (rendered from its states).
    Replay {
        dataset: PathBuf,
        /// Position of the episode in the dataset (0-based).
        #[arg(long)]
        episode: usize,
        #[arg(long, default_value_t = 224)]
        size: usize,
        #[arg(long)]
        out: PathBuf,
    },
    /// Statistics of the scripted expert: block motion per goal offset, episode lengths.
    ExpertStats {
        #[arg(long, default_value_t = 300)]
        episodes: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long, value_delimiter = ',', default_value = "25,50,75")]
        offsets: Vec<usize>,
        /// As `collect --expert`.
        #[arg(long)]
        expert: Option<PathBuf>,
    },
}

/// The expert's knobs from `--expert FILE` or inline `--expert '{...}'` (JSON; omitted fields
/// are the defaults).
fn expert_config(path: Option<&std::path::Path>) -> anyhow::Result<ExpertConfig> {
    let Some(path) = path else { return Ok(ExpertConfig::default()) };
    let inline = path.to_str().filter(|t| t.trim_start().starts_with('{'));
    let text = match inline {
        Some(t) => t.to_string(),
        None => std::fs::read_to_string(path).with_context(|| format!("--expert {} (a JSON file, or inline JSON starting with '{{')", path.display()))?,
    };
    let bad = || format!("--expert {}: not a scripted-expert config", path.display());
    // Read by field names only: serde would also take a JSON array positionally, and a
    // reordered or shortened array would silently set other knobs.
    let v: serde_json::Value = serde_json::from_str(&text).with_context(bad)?;
    if !v.is_object() {
        anyhow::bail!("{}: give a JSON object of named fields (e.g. {{\"noise_std\": 0.1}}), not {}", bad(), if v.is_array() { "an array" } else { "a single value" });
    }
    let cfg: ExpertConfig = serde_json::from_value(v).with_context(bad)?;
    cfg.validate().with_context(bad)?;
    Ok(cfg)
}

fn parse_state(s: &str) -> anyhow::Result<State> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>().with_context(|| format!("--state: {x:?} is not a number")))
        .collect::<anyhow::Result<_>>()?;
    const NAMES: [&str; 7] = ["agent_x", "agent_y", "block_x", "block_y", "angle", "agent_vx", "agent_vy"];
    if v.len() != 7 {
        bail!("--state needs 7 finite comma-separated values ({}), got {}", NAMES.join(","), v.len());
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        bail!("--state value {} ({}) is {}: every value must be finite", i + 1, NAMES[i], v[i]);
    }
    Ok(State(v.try_into().unwrap()))
}

fn read_actions(path: &Path) -> anyhow::Result<Vec<[f32; 2]>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let st = SafeTensors::deserialize(&bytes).with_context(|| format!("{}: not a safetensors file", path.display()))?;
    let t = st.tensor("actions").with_context(|| format!("{}: no tensor \"actions\"", path.display()))?;
    if t.shape().len() != 2 || t.shape()[1] != 2 {
        bail!("{}: \"actions\" has shape {:?}, expected [T, 2]", path.display(), t.shape());
    }
    let vals: Vec<f32> = match t.dtype() {
        Dtype::F32 => t.data().chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect(),
        Dtype::F64 => t.data().chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().unwrap()) as f32).collect(),
        d => bail!("{}: \"actions\" is {d:?}, expected F32 or F64", path.display()),
    };
    Ok(vals.chunks_exact(2).map(|a| [a[0], a[1]]).collect())
}

/// Refuses an output whose extension is not `ext` (the one format the writer produces),
/// before anything is computed or written.
pub fn run(cmd: EnvCmd) -> anyhow::Result<()> {
    match cmd {
        EnvCmd::Sim { state, actions, out, frames } => sim(&state, &actions, &out, frames),
        EnvCmd::Render { state, size, out } => {
            require_extension(&out, "png", "render")?;
            check_output(&out, &[]).context("--out")?;
            let s = parse_state(&state)?;
            Ok(save_png(&out, &Renderer::new(size)?.render(&s), size, size)?)
        }
        EnvCmd::Collect { episodes, seed, image_size, shard_episodes, expert, out } => collect(episodes, seed, image_size, shard_episodes, expert.as_deref(), &out),
        EnvCmd::Replay { dataset, episode, size, out } => replay(&dataset, episode, size, &out),
        EnvCmd::ExpertStats { episodes, seed, offsets, expert } => expert_stats(episodes, seed, &offsets, expert.as_deref()),
    }
}

/// `hilewm sim`: the states (and frames) of an action sequence from one state.
fn sim(state: &str, actions: &Path, out: &Path, frames: Option<usize>) -> anyhow::Result<()> {
    check_output(out, &[("actions file", actions)]).context("--out")?;
    let s0 = parse_state(state)?;
    let acts = read_actions(actions)?;
    let mut env = PushT::new();
    env.set_state(&s0);
    let mut states = vec![env.state()];
    states.extend(acts.iter().map(|a| env.step(*a)));
    let flat: Vec<f64> = states.iter().flat_map(|s| s.0).collect();
    let sbytes: Vec<u8> = bytemuck::cast_slice(&flat).to_vec();
    let mut views = vec![("states".to_string(), TensorView::new(Dtype::F64, vec![states.len(), 7], &sbytes)?)];
    let fbytes;
    if let Some(p) = frames {
        fbytes = Renderer::new(p)?.render_batch(&states);
        views.push(("frames".to_string(), TensorView::new(Dtype::U8, vec![states.len(), p, p, 3], &fbytes)?));
    }
    let bytes = safetensors::serialize(views, None::<HashMap<String, String>>)?;
    data::write_atomic(out, &bytes)?;
    println!("{} states -> {}", states.len(), out.display());
    Ok(())
}

/// `hilewm collect`: the scripted expert's episodes as a dataset.
fn collect(episodes: usize, seed: u64, image_size: Option<usize>, shard_episodes: Option<usize>, expert: Option<&Path>, out: &Path) -> anyhow::Result<()> {
    if out.extension().is_some_and(|e| e == "safetensors") {
        check_output(out, &[]).context("--out")?;
    }
    // ~151 rows per episode on average (docs/pusht.md).
    let per_episode = image_size.map_or(0, |p| 151 * p * p * 3);
    let shard_episodes = shard_episodes.unwrap_or_else(|| (512usize << 20).checked_div(per_episode).unwrap_or(200).clamp(1, 200));
    let expert = expert_config(expert)?;
    let opts = CollectOptions { episodes, seed, image_size, shard_episodes, expert, progress: true };
    let r = data::collect(out, &opts)?;
    println!(
        "{} episodes, {} rows -> {} ({} shards written, {} reused); action mean [{:.6}, {:.6}] std [{:.6}, {:.6}]",
        r.episodes, r.rows, out.display(), r.shards_written, r.shards_reused, r.action_stats.mean[0], r.action_stats.mean[1], r.action_stats.std[0], r.action_stats.std[1]
    );
    Ok(())
}

/// `hilewm replay`: one dataset episode as a GIF.
fn replay(dataset: &Path, episode: usize, size: usize, out: &Path) -> anyhow::Result<()> {
    require_extension(out, "gif", "replay")?;
    check_output(out, &[("dataset", dataset)]).context("--out")?;
    let ds = data::read_dataset(dataset)?;
    if episode >= ds.episodes() {
        bail!("{}: episode {episode} out of range (the dataset has {})", dataset.display(), ds.episodes());
    }
    let (off, len) = (ds.ep_offset[episode], ds.ep_len[episode]);
    let renderer = Renderer::new(size)?;
    hilewm::outfile::write_gif(out, size, size, (off..off + len).map(|r| Ok(renderer.render(&ds.state(r)))))?;
    println!("episode {episode}: {len} frames -> {}", out.display());
    Ok(())
}

/// `hilewm expert-stats`: how far the expert moves the block in d steps, as a markdown table.
fn expert_stats(episodes: usize, seed: u64, offsets: &[usize], expert: Option<&Path>) -> anyhow::Result<()> {
    if episodes == 0 {
        bail!("--episodes 0: expert-stats needs at least one episode");
    }
    let cfg = expert_config(expert)?;
    let eps: Vec<_> = {
        use rayon::prelude::*;
        (0..episodes)
            .into_par_iter()
            .map(|e| expert_episode(data::episode_seed(seed, e), &cfg))
            .collect::<Result<_, _>>()?
    };
    let lens: Vec<usize> = eps.iter().map(|e| e.states.len()).collect();
    let mean = lens.iter().sum::<usize>() as f64 / lens.len().max(1) as f64;
    println!(
        "{episodes} episodes (seed {seed}), rows per episode: min {} mean {mean:.1} max {}",
        lens.iter().min().unwrap_or(&0),
        lens.iter().max().unwrap_or(&0)
    );
    println!("| offset | pairs | block disp. mean / median / p90 (px) | rotation mean / median / p90 (deg) | already solved |");
    println!("|---|---|---|---|---|");
    let refs: Vec<&[State]> = eps.iter().map(|e| e.states.as_slice()).collect();
    for &d in offsets {
        let s = offset_stats(&refs, d)?;
        println!(
            "| {} | {} | {:.1} / {:.1} / {:.1} | {:.1} / {:.1} / {:.1} | {:.1} % |",
            d, s.pairs, s.disp_mean, s.disp_median, s.disp_p90, s.rot_mean_deg, s.rot_median_deg, s.rot_p90_deg, 100.0 * s.already_success
        );
    }
    Ok(())
}
