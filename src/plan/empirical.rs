//! Empirical-macro CEM (Hi-LeWM-C, docs/planning.md section 5): a bank of macro sequences
//! encoded by g from real training spans, and a CEM that only learns a residual around anchors
//! redrawn from the bank every iteration.
use super::cem::{check_costs, check_shape, elite_stats, elites, PlanShape, Solution};
use super::config::{BankSampling, EmpiricalConfig};
use crate::backend::{CandShape, ChunkShape, WorldModel};
use crate::model::config::ActionStats;
use crate::{Error, Result};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;

/// The residual std never refits below this (the reference's clamp).
pub const MIN_RESIDUAL_STD: f32 = 1e-3;

/// Raw (un-normalized) env actions of training episodes. The dataset type implements this;
/// `EpisodeActions` is a plain owned form.
pub trait ActionEpisodes {
    fn action_dim(&self) -> usize;
    fn episode_count(&self) -> usize;
    /// `[len, action_dim]` actions of episode `i`.
    fn episode_actions(&self, i: usize) -> &[f32];
}

/// A concatenated action stream with the start offset (in steps) of every episode.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeActions {
    pub action_dim: usize,
    pub actions: Vec<f32>,
    pub episode_starts: Vec<usize>,
}

impl EpisodeActions {
    pub fn new(action_dim: usize, actions: Vec<f32>, episode_starts: Vec<usize>) -> Result<Self> {
        if action_dim == 0 || !actions.len().is_multiple_of(action_dim) {
            return Err(Error::input(format!("{} action values do not split into rows of {action_dim}", actions.len())));
        }
        let steps = actions.len() / action_dim;
        if episode_starts.first().is_some_and(|&s| s != 0) || episode_starts.windows(2).any(|w| w[0] >= w[1]) || episode_starts.last().is_some_and(|&s| s >= steps) {
            return Err(Error::input("episode starts must begin at 0, increase strictly and stay inside the stream"));
        }
        Ok(EpisodeActions { action_dim, actions, episode_starts })
    }
}

impl ActionEpisodes for EpisodeActions {
    fn action_dim(&self) -> usize {
        self.action_dim
    }
    fn episode_count(&self) -> usize {
        self.episode_starts.len()
    }
    fn episode_actions(&self, i: usize) -> &[f32] {
        let steps = self.actions.len() / self.action_dim;
        let end = self.episode_starts.get(i + 1).copied().unwrap_or(steps);
        &self.actions[self.episode_starts[i] * self.action_dim..end * self.action_dim]
    }
}

/// Macro sequences `[entries, stages, dim]`.
#[derive(Clone, Debug, PartialEq)]
pub struct MacroBank {
    pub entries: usize,
    pub stages: usize,
    pub dim: usize,
    pub data: Vec<f32>,
}

impl MacroBank {
    pub fn new(entries: usize, stages: usize, dim: usize, data: Vec<f32>) -> Result<Self> {
        if entries == 0 || stages == 0 || dim == 0 || data.len() != entries * stages * dim {
            return Err(Error::Shape { what: "macro bank".into(), expected: vec![entries, stages, dim], got: vec![data.len()] });
        }
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            return Err(Error::input(format!("macro bank value {i} is not finite")));
        }
        Ok(MacroBank { entries, stages, dim, data })
    }
    pub fn stage(&self, entry: usize, stage: usize) -> &[f32] {
        let o = (entry * self.stages + stage) * self.dim;
        &self.data[o..o + self.dim]
    }
}

/// What to cut from the action stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BankSpec {
    pub entries: usize,
    /// h_h chunks per entry.
    pub stages: usize,
    /// Block tokens per chunk.
    pub chunk_len: usize,
    /// Env actions per block token.
    pub frameskip: usize,
}

impl BankSpec {
    /// Env steps of one span.
    pub fn span(&self) -> usize {
        self.stages * self.chunk_len * self.frameskip
    }
}

/// Chunks encoded per `encode_macros` call, to bound the backend's activation memory.
const ENCODE_BATCH: usize = 4096;

/// Samples `spec.entries` spans uniformly over all start positions whose span stays inside one
/// episode (with replacement, in draw order), z-scores them with `stats`, cuts each into
/// `stages` chunks of `chunk_len` block tokens and encodes every chunk with g.
pub fn build_bank(wm: &mut dyn WorldModel, source: &dyn ActionEpisodes, spec: BankSpec, stats: &ActionStats, rng: &mut ChaCha8Rng) -> Result<MacroBank> {
    let cfg = wm.config();
    let high = cfg.high.as_ref().ok_or_else(|| Error::input("the macro bank needs a model with a high level (load a Hi-LeWM file)"))?;
    let (d_l, max_len) = (high.macro_encoder.latent_dim, high.macro_encoder.max_seq_len);
    let a = source.action_dim();
    if spec.entries == 0 || spec.stages == 0 || spec.chunk_len == 0 || spec.frameskip == 0 {
        return Err(Error::input(format!("empty macro bank spec {spec:?}")));
    }
    if a != cfg.action_dim || spec.frameskip != cfg.frameskip {
        return Err(Error::input(format!(
            "training actions are {a}-D with frameskip {}, the model expects {}-D with frameskip {}",
            spec.frameskip, cfg.action_dim, cfg.frameskip
        )));
    }
    if spec.chunk_len > max_len {
        return Err(Error::config(format!("chunk_len {} exceeds the macro encoder's max_seq_len {max_len}", spec.chunk_len)));
    }
    if stats.mean.len() != a || stats.std.len() != a {
        return Err(Error::input(format!("action stats have {} means / {} stds for {a}-D actions", stats.mean.len(), stats.std.len())));
    }
    let span = spec.span();
    // Valid starts per episode, as a running total to map a uniform draw to (episode, start).
    let mut totals = Vec::with_capacity(source.episode_count());
    let mut total = 0usize;
    for i in 0..source.episode_count() {
        let len = source.episode_actions(i).len() / a;
        total += (len + 1).saturating_sub(span);
        totals.push(total);
    }
    if total == 0 {
        return Err(Error::input(format!(
            "no training episode has {span} steps (h_h {} x chunk_len {} x frameskip {}): the bank span is longer than every episode",
            spec.stages, spec.chunk_len, spec.frameskip
        )));
    }
    let mut chunks = Vec::with_capacity(spec.entries * span * a);
    for _ in 0..spec.entries {
        let u = rng.random_range(0..total);
        let ep = totals.partition_point(|&t| t <= u);
        let start = u - if ep == 0 { 0 } else { totals[ep - 1] };
        let acts = &source.episode_actions(ep)[start * a..(start + span) * a];
        for (j, v) in acts.iter().enumerate() {
            if !v.is_finite() {
                return Err(Error::input(format!("training action {} of episode {ep} is not finite", start + j / a)));
            }
            chunks.push((v - stats.mean[j % a]) / stats.std[j % a]);
        }
    }
    // Each span is [stages, chunk_len, frameskip * a] row-major already: one chunk per stage.
    let block = spec.frameskip * a;
    let n_chunks = spec.entries * spec.stages;
    let per_chunk = spec.chunk_len * block;
    let mut data = Vec::with_capacity(n_chunks * d_l);
    for first in (0..n_chunks).step_by(ENCODE_BATCH) {
        let b = ENCODE_BATCH.min(n_chunks - first);
        let lens = vec![spec.chunk_len as u32; b];
        let shape = ChunkShape { batch: b, max_len: spec.chunk_len, dim: block };
        let out = wm.encode_macros(&chunks[first * per_chunk..(first + b) * per_chunk], &lens, shape)?;
        if out.len() != b * d_l {
            return Err(Error::Shape { what: "encoded macros".into(), expected: vec![b, d_l], got: vec![out.len()] });
        }
        data.extend_from_slice(&out);
    }
    MacroBank::new(spec.entries, spec.stages, d_l, data)
}

/// Empirical-macro CEM over `shape.horizon` stages (the bank's leading stages). Returns the
/// best candidate seen over all iterations; there is no warm start.
pub fn empirical<F>(cfg: &EmpiricalConfig, bank: &MacroBank, shape: PlanShape, rngs: &mut [ChaCha8Rng], mut cost: F) -> Result<Solution>
where
    F: FnMut(&[f32], CandShape) -> Result<Vec<f32>>,
{
    cfg.validate("empirical CEM")?;
    check_shape(shape, rngs.len())?;
    if shape.dim != bank.dim {
        return Err(Error::input(format!("macro bank entries are {}-D, the planner searches {}-D macros", bank.dim, shape.dim)));
    }
    if shape.horizon > bank.stages {
        return Err(Error::config(format!("high-level horizon h_h {} exceeds the bank's {} stages per entry", shape.horizon, bank.stages)));
    }
    let (per, n, dim) = (shape.per_env(), cfg.samples, shape.dim);
    let mut mean = vec![0.0f32; shape.len()];
    let mut std = vec![cfg.lambda_res; shape.len()];
    let mut best = vec![0.0f32; shape.len()];
    let mut best_cost = vec![f32::INFINITY; shape.envs];
    let mut cands = vec![0.0f32; shape.envs * n * per];
    let mut resid = vec![0.0f32; shape.envs * n * per];
    for _ in 0..cfg.iterations {
        let sampling = cfg.sampling;
        cands
            .par_chunks_mut(n * per)
            .zip(resid.par_chunks_mut(n * per))
            .zip(rngs.par_iter_mut())
            .zip(mean.par_chunks(per).zip(std.par_chunks(per)))
            .for_each(|(((ce, re), rng), (m, s))| {
                for c in 0..n {
                    let o = c * per;
                    let mut entry = rng.random_range(0..bank.entries);
                    for k in 0..shape.horizon {
                        if k > 0 && sampling == BankSampling::Independent {
                            entry = rng.random_range(0..bank.entries);
                        }
                        let anchor = bank.stage(entry, k);
                        for (j, &a) in anchor.iter().enumerate() {
                            let q = k * dim + j;
                            let r = if c == 0 { 0.0 } else { m[q] + s[q] * rng.sample::<f32, _>(StandardNormal) };
                            re[o + q] = r;
                            ce[o + q] = a + r;
                        }
                    }
                }
            });
        let costs = cost(&cands, shape.cands(n))?;
        check_costs(&costs, shape.envs, n)?;
        for e in 0..shape.envs {
            let ce = &costs[e * n..(e + 1) * n];
            let idx = elites(ce, cfg.topk);
            if ce[idx[0]] < best_cost[e] {
                best_cost[e] = ce[idx[0]];
                let o = (e * n + idx[0]) * per;
                best[e * per..(e + 1) * per].copy_from_slice(&cands[o..o + per]);
            }
            let (m, s) = (&mut mean[e * per..(e + 1) * per], &mut std[e * per..(e + 1) * per]);
            elite_stats(&resid[e * n * per..(e + 1) * n * per], per, &idx, 0, m, s);
            s.iter_mut().for_each(|v| *v = v.max(MIN_RESIDUAL_STD));
        }
    }
    Ok(Solution { shape, plan: best, best_cost })
}
