//! The evaluation protocol's (start, goal) sampling (docs/pusht.md section 7).
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::dataset::Dataset;
use crate::env::pusht::{Renderer, State};
use crate::{Error, Result};

/// One evaluation episode: start at `row`, reach the state `goal_row` holds within `budget`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EvalEpisode {
    pub row: usize,
    pub goal_row: usize,
    /// The dataset's episode index (`episode_idx`) and step of the start row.
    pub episode: usize,
    pub step: usize,
    pub start: State,
    pub goal: State,
    /// Env steps allowed: 2 d.
    pub budget: usize,
}

/// Valid starts are rows with `step_idx <= ep_len - d - 1`; `n` distinct ones are drawn with
/// `seed` (ChaCha8; not numpy's stream) and sorted. The goal is `d` rows later (`d - 1` with
/// `legacy_offset`, stable-worldmodel 0.0.x's off-by-one), always within the same episode.
pub fn sample_eval_episodes(ds: &Dataset, d: usize, n: usize, seed: u64, legacy_offset: bool) -> Result<Vec<EvalEpisode>> {
    if d == 0 {
        return Err(Error::input("goal offset d must be at least 1"));
    }
    let mut valid = Vec::new();
    for (&off, &len) in ds.ep_offset.iter().zip(&ds.ep_len) {
        if len > d {
            valid.extend(off..off + len - d);
        }
    }
    if valid.len() < n {
        return Err(Error::input(format!(
            "only {} rows of the dataset can start an episode with goal offset {d}; {n} requested",
            valid.len()
        )));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut picked: Vec<usize> = rand::seq::index::sample(&mut rng, valid.len(), n).into_iter().map(|i| valid[i]).collect();
    picked.sort_unstable();
    let k = if legacy_offset { d - 1 } else { d };
    Ok(picked
        .into_iter()
        .map(|row| EvalEpisode {
            row,
            goal_row: row + k,
            episode: ds.episode_idx[row],
            step: ds.step_idx[row],
            start: ds.state(row),
            goal: ds.state(row + k),
            budget: 2 * d,
        })
        .collect())
}

/// Start and goal observations `[E, size, size, 3]`, rendered from the states.
pub fn eval_frames(episodes: &[EvalEpisode], renderer: &Renderer) -> (Vec<u8>, Vec<u8>) {
    let starts: Vec<State> = episodes.iter().map(|e| e.start).collect();
    let goals: Vec<State> = episodes.iter().map(|e| e.goal).collect();
    (renderer.render_batch(&starts), renderer.render_batch(&goals))
}
