//! The env commands' work on files (`hilewm sim`, `replay`, `expert-stats`, `collect --expert`):
//! an action sequence simulated from one state, a dataset episode as a GIF, the scripted
//! expert's knobs from JSON and its statistics per goal offset.
use crate::env::pusht::expert::{expert_episode, offset_stats, ExpertConfig, OffsetStats};
use crate::env::pusht::{PushT, Renderer, State};
use crate::error::Within;
use crate::outfile::{check_output, require_extension};
use crate::{Error, Result};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::HashMap;
use std::path::Path;

/// The names of a state's 7 values, in order.
const STATE_NAMES: [&str; 7] = ["agent_x", "agent_y", "block_x", "block_y", "angle", "agent_vx", "agent_vy"];

/// A state from "agent_x,agent_y,block_x,block_y,angle,agent_vx,agent_vy" (`--state`).
pub fn parse_state(s: &str) -> Result<State> {
    let v: Vec<f64> = s.split(',').map(|x| x.trim().parse::<f64>().map_err(|_| Error::input(format!("--state: {x:?} is not a number")))).collect::<Result<_>>()?;
    if v.len() != 7 {
        return Err(Error::input(format!("--state needs 7 finite comma-separated values ({}), got {}", STATE_NAMES.join(","), v.len())));
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(Error::input(format!("--state value {} ({}) is {}: every value must be finite", i + 1, STATE_NAMES[i], v[i])));
    }
    Ok(State(v.try_into().expect("7 values")))
}

/// The `actions` tensor [T, 2] (f32 or f64) of a safetensors file.
pub fn read_actions(path: &Path) -> Result<Vec<[f32; 2]>> {
    let bad = |detail: String| Error::Format { path: path.display().to_string(), detail };
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let st = SafeTensors::deserialize(&bytes).map_err(|e| bad(format!("not a safetensors file ({e})")))?;
    let t = st.tensor("actions").map_err(|_| bad("no tensor \"actions\"".into()))?;
    if t.shape().len() != 2 || t.shape()[1] != 2 {
        return Err(bad(format!("\"actions\" has shape {:?}, expected [T, 2]", t.shape())));
    }
    let vals: Vec<f32> = match t.dtype() {
        Dtype::F32 => t.data().chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().expect("4 bytes"))).collect(),
        Dtype::F64 => t.data().chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")) as f32).collect(),
        d => return Err(bad(format!("\"actions\" is {d:?}, expected F32 or F64"))),
    };
    Ok(vals.chunks_exact(2).map(|a| [a[0], a[1]]).collect())
}

/// Writes `states` [T+1, 7] (f64; row 0 is the state right after `set_state`) of `actions`
/// from `start`, and with `frames` every state rendered at that size as `frames` [T+1,S,S,3];
/// returns the number of states.
pub fn simulate(start: &State, actions: &[[f32; 2]], frames: Option<usize>, out: &Path) -> Result<usize> {
    let mut env = PushT::new();
    env.set_state(start);
    let mut states = vec![env.state()];
    states.extend(actions.iter().map(|a| env.step(*a)));
    let flat: Vec<f64> = states.iter().flat_map(|s| s.0).collect();
    let sbytes: Vec<u8> = bytemuck::cast_slice(&flat).to_vec();
    let view = |dtype, shape, data| TensorView::new(dtype, shape, data).map_err(|e| Error::input(format!("{}: {e}", out.display())));
    let mut views = vec![("states".to_string(), view(Dtype::F64, vec![states.len(), 7], &sbytes)?)];
    let fbytes;
    if let Some(p) = frames {
        fbytes = Renderer::new(p)?.render_batch(&states);
        views.push(("frames".to_string(), view(Dtype::U8, vec![states.len(), p, p, 3], &fbytes)?));
    }
    let bytes = safetensors::serialize(views, None::<HashMap<String, String>>).map_err(|e| Error::input(format!("{}: {e}", out.display())))?;
    super::write_atomic(out, &bytes)?;
    Ok(states.len())
}

/// `hilewm sim`: the `actions` file simulated from the state written as `state` (see
/// [`parse_state`]) into `out` (see [`simulate`]); returns the number of states.
pub fn simulate_file(state: &str, actions: &Path, frames: Option<usize>, out: &Path) -> Result<usize> {
    check_output(out, &[("actions file", actions)]).within("--out")?;
    simulate(&parse_state(state)?, &read_actions(actions)?, frames, out)
}

/// `hilewm render`: the state written as `state` rendered at `size` pixels into the PNG `out`.
pub fn render_png(state: &str, size: usize, out: &Path) -> Result<()> {
    require_extension(out, "png", "render")?;
    check_output(out, &[]).within("--out")?;
    let s = parse_state(state)?;
    crate::outfile::write_png(out, &Renderer::new(size)?.render(&s), size, size)
}

/// `hilewm replay`: episode `episode` of `dataset` (rendered from its states) as the GIF `out`;
/// returns its frames.
pub fn replay_gif(dataset: &Path, episode: usize, size: usize, out: &Path) -> Result<usize> {
    require_extension(out, "gif", "replay")?;
    check_output(out, &[("dataset", dataset)]).within("--out")?;
    let ds = super::read_dataset(dataset)?;
    if episode >= ds.episodes() {
        return Err(Error::input(format!("{}: episode {episode} out of range (the dataset has {})", dataset.display(), ds.episodes())));
    }
    let (off, len) = (ds.ep_offset[episode], ds.ep_len[episode]);
    let renderer = Renderer::new(size)?;
    crate::outfile::write_gif(out, size, size, (off..off + len).map(|r| Ok(renderer.render(&ds.state(r)))))?;
    Ok(len)
}

/// The expert's knobs from `--expert`: a JSON file, or inline JSON starting with '{' (omitted
/// fields are the defaults; no `--expert` means all of them).
pub fn expert_config(arg: Option<&Path>) -> Result<ExpertConfig> {
    let Some(path) = arg else { return Ok(ExpertConfig::default()) };
    let inline = path.to_str().filter(|t| t.trim_start().starts_with('{'));
    let text = match inline {
        Some(t) => t.to_string(),
        None => std::fs::read_to_string(path).map_err(|e| Error::input(format!("--expert {} (a JSON file, or inline JSON starting with '{{'): {e}", path.display())))?,
    };
    let bad = |why: String| Error::input(format!("--expert {}: not a scripted-expert config: {why}", path.display()));
    // Read by field names only: serde would also take a JSON array positionally, and a
    // reordered or shortened array would silently set other knobs.
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
    if !v.is_object() {
        return Err(bad(format!("give a JSON object of named fields (e.g. {{\"noise_std\": 0.1}}), not {}", if v.is_array() { "an array" } else { "a single value" })));
    }
    let cfg: ExpertConfig = serde_json::from_value(v).map_err(|e| bad(e.to_string()))?;
    cfg.validate().map_err(|e| bad(e.to_string()))?;
    Ok(cfg)
}

/// The expert's episodes of `expert-stats`: their lengths (rows) and the block motion per offset.
pub struct ExpertStats {
    pub lengths: Vec<usize>,
    pub offsets: Vec<OffsetStats>,
}

impl ExpertStats {
    /// The episode lengths in a line, then a markdown table of the block motion per offset.
    pub fn markdown(&self, seed: u64) -> String {
        let lens = &self.lengths;
        let mean = lens.iter().sum::<usize>() as f64 / lens.len().max(1) as f64;
        let (min, max) = (lens.iter().min().unwrap_or(&0), lens.iter().max().unwrap_or(&0));
        let mut t = format!("{} episodes (seed {seed}), rows per episode: min {min} mean {mean:.1} max {max}\n", lens.len());
        t += "| offset | pairs | block disp. mean / median / p90 (px) | rotation mean / median / p90 (deg) | already solved |\n|---|---|---|---|---|\n";
        for s in &self.offsets {
            t += &format!(
                "| {} | {} | {:.1} / {:.1} / {:.1} | {:.1} / {:.1} / {:.1} | {:.1} % |\n",
                s.offset, s.pairs, s.disp_mean, s.disp_median, s.disp_p90, s.rot_mean_deg, s.rot_median_deg, s.rot_p90_deg, 100.0 * s.already_success
            );
        }
        t
    }
}

/// `episodes` expert episodes of `seed` (in parallel; episode e's seed is `episode_seed(seed, e)`).
pub fn expert_stats(episodes: usize, seed: u64, offsets: &[usize], cfg: &ExpertConfig) -> Result<ExpertStats> {
    use rayon::prelude::*;
    if episodes == 0 {
        return Err(Error::input("--episodes 0: expert-stats needs at least one episode"));
    }
    let eps: Vec<_> = (0..episodes).into_par_iter().map(|e| expert_episode(super::episode_seed(seed, e), cfg)).collect::<Result<_>>()?;
    let refs: Vec<&[State]> = eps.iter().map(|e| e.states.as_slice()).collect();
    let offsets = offsets.iter().map(|&d| offset_stats(&refs, d)).collect::<Result<_>>()?;
    Ok(ExpertStats { lengths: eps.iter().map(|e| e.states.len()).collect(), offsets })
}

/// `hilewm collect`: `episodes` scripted-expert episodes of `seed` into `out` (a
/// `.safetensors` file, or a resumable folder of shards of `shard_episodes`, by default
/// [`default_shard_episodes`]), with the expert's knobs of `expert` (see [`expert_config`]).
pub fn collect_expert(out: &Path, episodes: usize, seed: u64, image_size: Option<usize>, shard_episodes: Option<usize>, expert: Option<&Path>) -> Result<super::CollectReport> {
    if out.extension().is_some_and(|e| e == "safetensors") {
        check_output(out, &[]).within("--out")?;
    }
    let shard_episodes = shard_episodes.unwrap_or_else(|| default_shard_episodes(image_size));
    let opts = super::CollectOptions { episodes, seed, image_size, shard_episodes, expert: expert_config(expert)?, progress: true };
    super::collect(out, &opts)
}

/// Episodes per shard of `collect` when not given: 200, fewer with large frames, so that a
/// shard stays near 512 MB (an episode is ~151 rows on average, docs/pusht.md).
pub fn default_shard_episodes(image_size: Option<usize>) -> usize {
    let per_episode = image_size.map_or(0, |p| 151 * p * p * 3);
    (512usize << 20).checked_div(per_episode).unwrap_or(200).clamp(1, 200)
}
