//! Gaussian CEM batched over envs (docs/planning.md section 2). Candidates are drawn on the
//! host from per-env seeded streams, so every backend sees the same candidates, and all envs
//! share one cost call per iteration.
use super::config::CemConfig;
use crate::backend::CandShape;
use crate::{Error, Result};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;

/// The decision variable of every env: `[horizon, dim]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlanShape {
    pub envs: usize,
    pub horizon: usize,
    pub dim: usize,
}

impl PlanShape {
    pub fn per_env(&self) -> usize {
        self.horizon * self.dim
    }
    pub fn len(&self) -> usize {
        self.envs * self.per_env()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn cands(&self, n: usize) -> CandShape {
        CandShape { envs: self.envs, cands: n, horizon: self.horizon, dim: self.dim }
    }
}

/// The result of one batched solve.
#[derive(Clone, Debug, PartialEq)]
pub struct Solution {
    pub shape: PlanShape,
    /// `[E, horizon, dim]`.
    pub plan: Vec<f32>,
    /// Lowest cost seen per env over all iterations (the returned mean itself is never scored).
    pub best_cost: Vec<f32>,
}

impl Solution {
    pub fn env(&self, e: usize) -> &[f32] {
        let n = self.shape.per_env();
        &self.plan[e * n..(e + 1) * n]
    }
}

/// Gaussian CEM. `init` is the starting mean `[E, horizon, dim]` (a warm start) or zeros;
/// the std starts at `var_scale` everywhere. `rngs` holds one stream per env. `cost` maps
/// candidates `[E, N, horizon, dim]` to costs `[E, N]`.
pub fn gaussian<F>(cfg: &CemConfig, shape: PlanShape, init: Option<&[f32]>, rngs: &mut [ChaCha8Rng], mut cost: F) -> Result<Solution>
where
    F: FnMut(&[f32], CandShape) -> Result<Vec<f32>>,
{
    cfg.validate("CEM")?;
    check_shape(shape, rngs.len())?;
    let per = shape.per_env();
    let n = cfg.samples;
    let mut mean = match init {
        Some(m) if m.len() == shape.len() => m.to_vec(),
        Some(m) => {
            return Err(Error::Shape { what: "CEM warm start".into(), expected: vec![shape.envs, shape.horizon, shape.dim], got: vec![m.len()] })
        }
        None => vec![0.0; shape.len()],
    };
    let mut std = vec![cfg.var_scale; shape.len()];
    let mut best = vec![0.0; shape.len()];
    let mut best_cost = vec![f32::INFINITY; shape.envs];
    let mut cands = vec![0.0f32; shape.envs * n * per];
    for _ in 0..cfg.iterations {
        cands
            .par_chunks_mut(n * per)
            .zip(rngs.par_iter_mut())
            .zip(mean.par_chunks(per).zip(std.par_chunks(per)))
            .for_each(|((c, rng), (m, s))| {
                c[..per].copy_from_slice(m);
                for cand in c[per..].chunks_mut(per) {
                    for j in 0..per {
                        let z: f32 = rng.sample(StandardNormal);
                        cand[j] = m[j] + s[j] * z;
                    }
                }
            });
        let costs = cost(&cands, shape.cands(n))?;
        check_costs(&costs, shape.envs, n)?;
        for e in 0..shape.envs {
            let ce = &costs[e * n..(e + 1) * n];
            let xe = &cands[e * n * per..(e + 1) * n * per];
            let idx = elites(ce, cfg.topk);
            keep_best(ce, xe, idx[0], &mut best_cost[e], &mut best[e * per..(e + 1) * per]);
            let (m, s) = (&mut mean[e * per..(e + 1) * per], &mut std[e * per..(e + 1) * per]);
            elite_stats(xe, per, &idx, 1, m, s);
            if let Some(floor) = cfg.min_std {
                s.iter_mut().for_each(|v| *v = v.max(floor));
            }
        }
    }
    let plan = if cfg.return_best { best } else { mean };
    Ok(Solution { shape, plan, best_cost })
}

pub(crate) fn check_shape(shape: PlanShape, streams: usize) -> Result<()> {
    if shape.envs == 0 || shape.horizon == 0 || shape.dim == 0 {
        return Err(Error::input(format!("empty CEM problem {shape:?}")));
    }
    if streams != shape.envs {
        return Err(Error::input(format!("CEM got {streams} random streams for {} envs", shape.envs)));
    }
    Ok(())
}

pub(crate) fn check_costs(costs: &[f32], envs: usize, n: usize) -> Result<()> {
    if costs.len() != envs * n {
        return Err(Error::Shape { what: "candidate costs".into(), expected: vec![envs, n], got: vec![costs.len()] });
    }
    if let Some(i) = costs.iter().position(|c| c.is_nan()) {
        return Err(Error::input(format!("cost of candidate {} of env {} is NaN", i % n, i / n)));
    }
    Ok(())
}

/// The elites of one env's candidates and their statistics.
#[derive(Clone, Debug, PartialEq)]
pub struct Elites {
    /// Candidate indices, lowest cost first.
    pub idx: Vec<usize>,
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

/// The refit step on its own: the `k` lowest-cost rows of `rows` (`[N, per]`) and their
/// per-coordinate mean and std with `ddof` (1 for Gaussian CEM, 0 for the empirical residual).
pub fn refit(rows: &[f32], costs: &[f32], per: usize, k: usize, ddof: usize) -> Result<Elites> {
    if per == 0 || rows.len() != costs.len() * per {
        return Err(Error::Shape { what: "refit rows".into(), expected: vec![costs.len(), per], got: vec![rows.len()] });
    }
    if k == 0 || k <= ddof || k > costs.len() {
        return Err(Error::input(format!("cannot refit {k} elites of {} candidates with ddof {ddof}", costs.len())));
    }
    check_costs(costs, 1, costs.len())?;
    let idx = elites(costs, k);
    let (mut mean, mut std) = (vec![0.0; per], vec![0.0; per]);
    elite_stats(rows, per, &idx, ddof, &mut mean, &mut std);
    Ok(Elites { idx, mean, std })
}

/// Keeps candidate `i` of one env's candidates `xe` (`[N, per]`) as its best when its cost
/// beats `best_cost`.
pub(crate) fn keep_best(costs: &[f32], xe: &[f32], i: usize, best_cost: &mut f32, best: &mut [f32]) {
    if costs[i] < *best_cost {
        let per = best.len();
        *best_cost = costs[i];
        best.copy_from_slice(&xe[i * per..(i + 1) * per]);
    }
}

/// Indices of the `k` lowest costs, lowest first; ties go to the lower index so the choice is
/// deterministic. Costs must be NaN-free (see `check_costs`).
pub(crate) fn elites(costs: &[f32], k: usize) -> Vec<usize> {
    let order = |a: &usize, b: &usize| costs[*a].total_cmp(&costs[*b]).then(a.cmp(b));
    let mut idx: Vec<usize> = (0..costs.len()).collect();
    if k < idx.len() {
        idx.select_nth_unstable_by(k, order);
        idx.truncate(k);
    }
    idx.sort_unstable_by(order);
    idx
}

/// Mean and std (with `ddof`) of the rows `idx` of `rows` (`[N, per]`), per coordinate.
pub(crate) fn elite_stats(rows: &[f32], per: usize, idx: &[usize], ddof: usize, mean: &mut [f32], std: &mut [f32]) {
    let k = idx.len() as f64;
    for j in 0..per {
        let m = idx.iter().map(|&i| rows[i * per + j] as f64).sum::<f64>() / k;
        let ss = idx.iter().map(|&i| (rows[i * per + j] as f64 - m).powi(2)).sum::<f64>();
        mean[j] = m as f32;
        std[j] = (ss / (k - ddof as f64)).sqrt() as f32;
    }
}

/// The previous plan `[E, horizon, dim]` shifted left by `by` steps and zero-padded: the warm
/// start of the next solve.
pub fn shift_plan(plan: &[f32], shape: PlanShape, by: usize) -> Vec<f32> {
    let per = shape.per_env();
    let keep = shape.horizon.saturating_sub(by) * shape.dim;
    let mut out = vec![0.0; plan.len()];
    for (o, p) in out.chunks_mut(per).zip(plan.chunks(per)) {
        o[..keep].copy_from_slice(&p[per - keep..]);
    }
    out
}
