//! Planning over codes (docs/planning.md section "VQ macro-actions", docs/solvers.md): the high
//! level of a VQ model searches code sequences, not continuous latents. Two sources of
//! candidates, both refit by the cross-entropy method over categorical distributions:
//!
//! - `codebook`: one categorical per high-level step over the K codes, uniform at a cold start;
//!   candidates draw each step's code independently.
//! - `bank`: one categorical over the distinct code sequences of the training bank (the
//!   empirical variant), starting at their frequencies in the bank; candidates draw whole
//!   sequences, so every plan is a sequence seen in training.
//!
//! Each iteration scores candidate 0 = the distributions' mode and `samples - 1` draws, keeps
//! the `topk` cheapest and refits every categorical to
//! `(1 - smoothing) * elite frequency + smoothing * previous`, so no option's probability
//! falls to zero in one step. The plan is the cheapest sequence seen (a categorical has no
//! mean), as the codebook rows the high predictor reads.
use super::cem::{check_costs, check_shape, elites, PlanShape, Solution};
use super::empirical::MacroBank;
use super::solver::{Bounds, CostFn, Solver};
use crate::model::vq::Codebook;
use crate::{Error, Result};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::Arc;

/// Where the discrete solver's candidates come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum CodeSource {
    /// Per-step categoricals over the codebook.
    #[default]
    Codebook,
    /// Code sequences of the training bank.
    Bank,
}

fn default_smoothing() -> f32 {
    0.3
}
fn default_bank_size() -> usize {
    4096
}
fn default_chunk_len() -> usize {
    5
}

/// The discrete high-level solver (`kind = "discrete"`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiscreteConfig {
    pub samples: usize,
    pub iterations: usize,
    pub topk: usize,
    /// Weight of the previous distribution in every refit, in [0, 1).
    #[serde(default = "default_smoothing")]
    pub smoothing: f32,
    #[serde(default)]
    pub source: CodeSource,
    /// Bank entries (`source = "bank"`).
    #[serde(default = "default_bank_size")]
    pub bank_size: usize,
    /// Block tokens per macro chunk of the bank (`source = "bank"`).
    #[serde(default = "default_chunk_len")]
    pub chunk_len: usize,
}

impl DiscreteConfig {
    pub fn new(samples: usize, iterations: usize, topk: usize, source: CodeSource) -> Self {
        DiscreteConfig { samples, iterations, topk, smoothing: default_smoothing(), source, bank_size: default_bank_size(), chunk_len: default_chunk_len() }
    }

    pub fn validate(&self, what: &str) -> Result<()> {
        if self.samples == 0 || self.iterations == 0 {
            return Err(Error::config(format!("{what}: samples ({}) and iterations ({}) must be >= 1", self.samples, self.iterations)));
        }
        if self.topk == 0 || self.topk > self.samples {
            return Err(Error::config(format!("{what}: top-k {} must be between 1 and samples {}", self.topk, self.samples)));
        }
        if !(0.0..1.0).contains(&self.smoothing) {
            return Err(Error::config(format!("{what}: smoothing must be in [0, 1) (1 would never refit), got {}", self.smoothing)));
        }
        if self.bank_size == 0 || self.chunk_len == 0 {
            return Err(Error::config(format!("{what}: bank_size ({}) and chunk_len ({}) must be >= 1", self.bank_size, self.chunk_len)));
        }
        Ok(())
    }
}

/// The distinct code sequences of a bank's leading `horizon` stages, in lexicographic order,
/// with how many entries hold each. Every bank value must be a codebook row exactly (a bank
/// encoded by the VQ model is).
pub fn bank_sequences(bank: &MacroBank, codebook: &Codebook, horizon: usize) -> Result<(Vec<Vec<u32>>, Vec<usize>)> {
    if bank.dim != codebook.dim {
        return Err(Error::input(format!("macro bank entries are {}-D, the codebook's codes {}-D", bank.dim, codebook.dim)));
    }
    if horizon > bank.stages {
        return Err(Error::config(format!("high-level horizon h_h {horizon} exceeds the bank's {} stages per entry", bank.stages)));
    }
    let mut seen: BTreeMap<Vec<u32>, usize> = BTreeMap::new();
    for e in 0..bank.entries {
        let seq = (0..horizon)
            .map(|k| {
                let z = bank.stage(e, k);
                let c = codebook.nearest(z);
                if codebook.code(c as usize) != z {
                    return Err(Error::input(format!(
                        "macro bank entry {e} stage {k} is not a codebook row: build the bank with the VQ model whose codes are planned over"
                    )));
                }
                Ok(c)
            })
            .collect::<Result<Vec<u32>>>()?;
        *seen.entry(seq).or_default() += 1;
    }
    Ok(seen.into_iter().unzip())
}

/// The discrete solver of `cfg` over `codebook`; `bank` is required by `source = "bank"`.
pub fn build(cfg: &DiscreteConfig, codebook: Option<Codebook>, bank: Option<Arc<MacroBank>>) -> Result<Box<dyn Solver>> {
    cfg.validate("discrete solver")?;
    let codebook = codebook.ok_or_else(|| {
        Error::input("the discrete solver plans over a VQ codebook: load a model whose macro encoder has one (latent_action_encoder.vq)")
    })?;
    let bank = match cfg.source {
        CodeSource::Codebook => None,
        CodeSource::Bank => Some(bank.ok_or_else(|| Error::input("the discrete solver's bank source needs a macro bank (build one from the training actions)"))?),
    };
    Ok(Box::new(DiscreteCem { cfg: cfg.clone(), codebook: Arc::new(codebook), bank, space: None, warm: None, last: None, codes: Vec::new() }))
}

/// What one categorical ranges over: `slots` categoricals of `options` each per env; a
/// candidate picks one option per slot, and `sequences` (bank source) maps its single option
/// to a code sequence.
#[derive(Clone, Debug)]
struct Space {
    shape: PlanShape,
    slots: usize,
    options: usize,
    sequences: Option<Vec<Vec<u32>>>,
    /// The cold-start distribution of one env, `[slots, options]`.
    prior: Vec<f64>,
}

impl Space {
    fn codes(&self, picks: &[u32]) -> Vec<u32> {
        match &self.sequences {
            None => picks.to_vec(),
            Some(s) => s[picks[0] as usize].clone(),
        }
    }
}

/// CEM over codes behind the `Solver` trait. Warm start (codebook source): the last solve's
/// final per-step distributions shifted by the executed steps, uniform after them. The bank
/// source restarts from the bank's frequencies every solve (a sequence cannot be shifted).
pub struct DiscreteCem {
    cfg: DiscreteConfig,
    codebook: Arc<Codebook>,
    bank: Option<Arc<MacroBank>>,
    space: Option<Space>,
    warm: Option<Vec<f64>>,
    last: Option<Vec<f64>>,
    codes: Vec<u32>,
}

impl DiscreteCem {
    /// The code sequences `[E, horizon]` of the last solve's plan.
    pub fn last_codes(&self) -> &[u32] {
        &self.codes
    }
}

impl Solver for DiscreteCem {
    fn name(&self) -> &'static str {
        "discrete"
    }

    fn configure(&mut self, shape: PlanShape, _bounds: Option<Bounds>) -> Result<()> {
        if shape.dim != self.codebook.dim {
            return Err(Error::input(format!("the plan's steps are {}-D, the codebook's codes {}-D", shape.dim, self.codebook.dim)));
        }
        let k = self.codebook.size;
        self.space = Some(match &self.bank {
            None => Space { shape, slots: shape.horizon, options: k, sequences: None, prior: vec![1.0 / k as f64; shape.horizon * k] },
            Some(b) => {
                let (seqs, counts) = bank_sequences(b, &self.codebook, shape.horizon)?;
                let prior = counts.iter().map(|&c| c as f64 / b.entries as f64).collect();
                Space { shape, slots: 1, options: seqs.len(), sequences: Some(seqs), prior }
            }
        });
        self.forget();
        Ok(())
    }

    fn solve(&mut self, rngs: &mut [ChaCha8Rng], cost: &mut CostFn<'_>) -> Result<Solution> {
        let space = self.space.as_ref().ok_or_else(|| Error::input("discrete solver used before configure"))?;
        let init = self.warm.take();
        let (picks, best_cost, probs) = categorical_cem(&self.cfg, space, init, rngs, |picks| {
            let codes: Vec<u32> = picks.chunks(space.slots).flat_map(|p| space.codes(p)).collect();
            cost(&self.codebook.rows(&codes), space.shape.cands(self.cfg.samples))
        })?;
        self.codes = picks.chunks(space.slots).flat_map(|p| space.codes(p)).collect();
        self.last = Some(probs);
        Ok(Solution { shape: space.shape, plan: self.codebook.rows(&self.codes), best_cost })
    }

    fn shift(&mut self, executed: usize) {
        if let (Some(last), Some(space)) = (&self.last, &self.space) {
            if space.sequences.is_none() {
                self.warm = Some(shift_probs(last, space, executed));
            }
        }
    }

    fn forget(&mut self) {
        self.warm = None;
        self.last = None;
    }
}

/// Per env, the slots' distributions moved `by` slots earlier; the freed tail is the prior.
fn shift_probs(probs: &[f64], space: &Space, by: usize) -> Vec<f64> {
    let per = space.slots * space.options;
    let keep = space.slots.saturating_sub(by) * space.options;
    let mut out = Vec::with_capacity(probs.len());
    for p in probs.chunks(per) {
        out.extend_from_slice(&p[per - keep..]);
        out.extend_from_slice(&space.prior[keep..]);
    }
    out
}

/// One batched solve: the cheapest picks `[E, slots]` seen, their costs and the final
/// distributions `[E, slots, options]`. `score` maps picks `[E, N, slots]` to costs `[E, N]`.
fn categorical_cem<F>(cfg: &DiscreteConfig, space: &Space, init: Option<Vec<f64>>, rngs: &mut [ChaCha8Rng], mut score: F) -> Result<(Vec<u32>, Vec<f32>, Vec<f64>)>
where
    F: FnMut(&[u32]) -> Result<Vec<f32>>,
{
    let (envs, slots, m, n) = (space.shape.envs, space.slots, space.options, cfg.samples);
    check_shape(space.shape, rngs.len())?;
    let per = slots * m;
    let mut probs = init.unwrap_or_else(|| space.prior.repeat(envs));
    let mut best = vec![0u32; envs * slots];
    let mut best_cost = vec![f32::INFINITY; envs];
    let mut picks = vec![0u32; envs * n * slots];
    for _ in 0..cfg.iterations {
        picks.par_chunks_mut(n * slots).zip(rngs.par_iter_mut()).zip(probs.par_chunks(per)).for_each(|((c, rng), p)| {
            for (s, ps) in p.chunks(m).enumerate() {
                c[s] = mode(ps);
                let cdf = cumulative(ps);
                for cand in 1..n {
                    c[cand * slots + s] = draw(&cdf, rng.random::<f64>());
                }
            }
        });
        let costs = score(&picks)?;
        check_costs(&costs, envs, n)?;
        for e in 0..envs {
            let ce = &costs[e * n..(e + 1) * n];
            let pe = &picks[e * n * slots..(e + 1) * n * slots];
            let idx = elites(ce, cfg.topk);
            if ce[idx[0]] < best_cost[e] {
                best_cost[e] = ce[idx[0]];
                best[e * slots..(e + 1) * slots].copy_from_slice(&pe[idx[0] * slots..(idx[0] + 1) * slots]);
            }
            refit(&mut probs[e * per..(e + 1) * per], pe, slots, &idx, cfg.smoothing as f64);
        }
    }
    Ok((best, best_cost, probs))
}

/// The most probable option, ties to the lower index.
fn mode(p: &[f64]) -> u32 {
    let mut best = 0;
    for (i, &v) in p.iter().enumerate() {
        if v > p[best] {
            best = i;
        }
    }
    best as u32
}

fn cumulative(p: &[f64]) -> Vec<f64> {
    p.iter()
        .scan(0.0, |acc, &v| {
            *acc += v;
            Some(*acc)
        })
        .collect()
}

/// The option whose cumulative interval holds `u` (in [0, 1)), scaled to the total mass so
/// rounding in the sums never draws past the last option.
fn draw(cdf: &[f64], u: f64) -> u32 {
    let total = cdf.last().copied().unwrap_or(1.0);
    cdf.partition_point(|&c| c <= u * total).min(cdf.len() - 1) as u32
}

/// `p <- (1 - smoothing) * elite frequency + smoothing * p`, per slot.
fn refit(p: &mut [f64], picks: &[u32], slots: usize, elites: &[usize], smoothing: f64) {
    let m = p.len() / slots;
    let share = (1.0 - smoothing) / elites.len() as f64;
    p.iter_mut().for_each(|v| *v *= smoothing);
    for &i in elites {
        for s in 0..slots {
            p[s * m + picks[i * slots + s] as usize] += share;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refit_by_hand() {
        // Two slots of three options, uniform; elites picked (0, 2) and (0, 1); smoothing 0.5.
        let mut p = vec![1.0 / 3.0; 6];
        refit(&mut p, &[0, 2, 9, 9, 0, 1], 2, &[0, 2], 0.5);
        let third = 1.0 / 6.0;
        let want = [third + 0.5, third, third, third, third + 0.25, third + 0.25];
        p.iter().zip(want).for_each(|(a, b)| assert!((a - b).abs() < 1e-12, "{p:?}"));
    }

    #[test]
    fn draws_follow_the_cumulative_mass() {
        let cdf = cumulative(&[0.25, 0.0, 0.75]);
        assert_eq!([0.0, 0.2, 0.25, 0.5, 0.999_999].map(|u| draw(&cdf, u)), [0, 0, 2, 2, 2]);
        assert_eq!(mode(&[0.2, 0.4, 0.4]), 1);
    }
}
