//! `collect`: scripted-expert episodes into a dataset, one file or a resumable folder of shards.
//!
//! Episode `e` is generated from its own seed (derived from the run seed and `e`), so content
//! does not depend on sharding or threads. A folder holds `collect.json` (the parameters,
//! written first), `shard-NNNNN.safetensors` (each written atomically) and `index.json`
//! (written last, atomically): readers accept a folder only once `index.json` exists. Re-running
//! with the same parameters keeps the valid shards and makes the missing ones; different
//! parameters are refused.
use std::collections::HashMap;
use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::dataset::{ActionStats, Dataset, Frames};
use super::index::{CollectParams, Index};
use super::io::{read_dataset_file, write_atomic, write_dataset, FORMAT, VERSION};
use crate::env::pusht::expert::{expert_episode, ExpertConfig};
use crate::env::pusht::{Renderer, State};
use crate::{Error, Result};

#[derive(Clone, Debug)]
pub struct CollectOptions {
    pub episodes: usize,
    pub seed: u64,
    pub image_size: Option<usize>,
    pub shard_episodes: usize,
    pub expert: ExpertConfig,
    pub progress: bool,
}

#[derive(Clone, Debug)]
pub struct CollectReport {
    pub episodes: usize,
    pub rows: usize,
    pub shards_written: usize,
    pub shards_reused: usize,
    pub action_stats: ActionStats,
}

impl CollectReport {
    /// The collection in one line: episodes, rows, shards, action statistics.
    pub fn summary(&self, out: &std::path::Path) -> String {
        let (m, s) = (&self.action_stats.mean, &self.action_stats.std);
        format!(
            "{} episodes, {} rows -> {} ({} shards written, {} reused); action mean [{:.6}, {:.6}] std [{:.6}, {:.6}]",
            self.episodes, self.rows, out.display(), self.shards_written, self.shards_reused, m[0], m[1], s[0], s[1]
        )
    }
}

/// The seed of episode `e` of a run.
pub fn episode_seed(seed: u64, e: usize) -> u64 {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(e as u64 + 1);
    rng.random()
}

fn make_episodes(opts: &CollectOptions, range: std::ops::Range<usize>, bar: &indicatif::ProgressBar) -> Result<Dataset> {
    let eps = range
        .clone()
        .into_par_iter()
        .map(|e| {
            let ep = expert_episode(episode_seed(opts.seed, e), &opts.expert);
            bar.inc(1);
            ep
        })
        .collect::<Result<Vec<_>>>()?;
    let mut ds = Dataset::default();
    for (e, ep) in range.zip(&eps) {
        ds.push_episode(e, ep);
    }
    if let Some(p) = opts.image_size {
        let r = Renderer::new(p)?;
        let states: Vec<State> = (0..ds.rows()).map(|i| ds.state(i)).collect();
        ds.frames = Some(Frames { size: p, data: r.render_batch(&states) });
    }
    Ok(ds)
}

fn params(opts: &CollectOptions) -> Result<CollectParams> {
    if opts.episodes == 0 || opts.shard_episodes == 0 {
        return Err(Error::input("collect needs at least one episode and one episode per shard"));
    }
    Ok(CollectParams {
        format: FORMAT.into(),
        version: VERSION.into(),
        episodes: opts.episodes,
        seed: opts.seed,
        image_size: opts.image_size,
        shard_episodes: opts.shard_episodes,
        expert: serde_json::to_value(&opts.expert).map_err(|e| Error::config(e.to_string()))?,
    })
}

fn meta(p: &CollectParams, shard: usize) -> HashMap<String, String> {
    HashMap::from([
        ("collect".to_string(), serde_json::to_string(p).unwrap_or_default()),
        ("shard".to_string(), shard.to_string()),
    ])
}

fn bar(opts: &CollectOptions, len: usize) -> indicatif::ProgressBar {
    if !opts.progress {
        return indicatif::ProgressBar::hidden();
    }
    let b = indicatif::ProgressBar::new(len as u64);
    if let Ok(style) = indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} episodes {elapsed} eta {eta}") {
        b.set_style(style);
    }
    b
}

/// What a collection holds at once, at the expert's longest episodes: every episode for a
/// single file; one shard's episodes plus every episode's actions and states (kept for the
/// action statistics) for a folder.
fn needs(opts: &CollectOptions, single: bool) -> Vec<crate::memory::Need> {
    use crate::memory::Need;
    let steps = opts.expert.max_steps as u128 + 1;
    let frame = opts.image_size.map_or(0, |s| 3 * (s as u128).saturating_mul(s as u128));
    let episode = steps.saturating_mul(frame.saturating_add(7 * 4 + 2 * 4));
    let sizes = format!("expert max_steps = {}, image size {}", opts.expert.max_steps, opts.image_size.map_or("none".into(), |s| s.to_string()));
    if single {
        return vec![Need { what: format!("{} episodes in one file ({sizes})", opts.episodes), bytes: episode.saturating_mul(opts.episodes as u128) }];
    }
    vec![
        Need { what: format!("one shard of {} episodes ({sizes})", opts.shard_episodes), bytes: episode.saturating_mul(opts.shard_episodes as u128) },
        Need { what: format!("the actions and states of {} episodes", opts.episodes), bytes: steps.saturating_mul(36).saturating_mul(opts.episodes as u128) },
    ]
}

/// Collects `opts.episodes` expert episodes into `out`: a single file if it ends in
/// `.safetensors`, otherwise a folder of shards (resumable).
pub fn collect(out: &Path, opts: &CollectOptions) -> Result<CollectReport> {
    let p = params(opts)?;
    let single = out.extension().is_some_and(|e| e == "safetensors");
    crate::memory::check_needs("this collection", &needs(opts, single), crate::memory::available_bytes())?;
    if single {
        // Only a dataset is ever replaced (never, say, a model file of the same extension).
        if out.is_file() {
            read_dataset_file(out).map_err(|e| Error::input(format!("{} exists and is not a readable hilewm dataset ({e}): refusing to replace it", out.display())))?;
        }
        let b = bar(opts, opts.episodes);
        let ds = make_episodes(opts, 0..opts.episodes, &b)?;
        b.finish_and_clear();
        write_dataset(out, &ds, &meta(&p, 0))?;
        return Ok(CollectReport { episodes: ds.episodes(), rows: ds.rows(), shards_written: 1, shards_reused: 0, action_stats: ds.action_stats()? });
    }
    let pfile = out.join("collect.json");
    // A folder of something else is never filled with shards.
    if out.is_dir() && !pfile.exists() && std::fs::read_dir(out).map_err(|e| Error::io(out, e))?.next().is_some() {
        return Err(Error::input(format!("{} is a folder that holds files but no collect.json (not a collection): give a new or empty folder", out.display())));
    }
    if out.exists() && !out.is_dir() {
        return Err(Error::input(format!("{} exists and is not a folder (a single-file dataset needs a .safetensors name)", out.display())));
    }
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let ptext = serde_json::to_string_pretty(&p).map_err(|e| Error::config(e.to_string()))?;
    match std::fs::read_to_string(&pfile) {
        Ok(old) => {
            let old: CollectParams = serde_json::from_str(&old).map_err(|e| Error::Format { path: pfile.display().to_string(), detail: e.to_string() })?;
            if old != p {
                return Err(Error::input(format!(
                    "{} holds a collection with different parameters ({}); use another folder or delete it",
                    out.display(),
                    pfile.display()
                )));
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => write_atomic(&pfile, ptext.as_bytes())?,
        Err(e) => return Err(Error::io(&pfile, e)),
    }
    let n_shards = opts.episodes.div_ceil(opts.shard_episodes);
    let b = bar(opts, opts.episodes);
    let (mut written, mut reused, mut rows) = (0, 0, 0);
    let mut actions = Dataset::default();
    let mut shards = Vec::new();
    for i in 0..n_shards {
        let name = format!("shard-{i:05}.safetensors");
        let path = out.join(&name);
        let range = i * opts.shard_episodes..((i + 1) * opts.shard_episodes).min(opts.episodes);
        // A shard from an earlier run counts only if it reads back whole and is this shard.
        let old = read_dataset_file(&path).ok().filter(|(ds, m)| {
            m.get("shard") == Some(&i.to_string())
                && m.get("collect").and_then(|c| serde_json::from_str::<CollectParams>(c).ok()).as_ref() == Some(&p)
                && ds.episodes() == range.len()
        });
        let ds = match old {
            Some((ds, _)) => {
                reused += 1;
                b.inc(range.len() as u64);
                ds
            }
            None => {
                let ds = make_episodes(opts, range, &b)?;
                write_dataset(&path, &ds, &meta(&p, i))?;
                written += 1;
                ds
            }
        };
        rows += ds.rows();
        actions.actions.extend_from_slice(&ds.actions);
        shards.push(name);
    }
    b.finish_and_clear();
    let stats = actions.action_stats()?;
    let index = Index { params: p, shards, rows, episodes: opts.episodes, action_stats: stats };
    let text = serde_json::to_string_pretty(&index).map_err(|e| Error::config(e.to_string()))?;
    write_atomic(&out.join("index.json"), text.as_bytes())?;
    Ok(CollectReport { episodes: opts.episodes, rows, shards_written: written, shards_reused: reused, action_stats: stats })
}
