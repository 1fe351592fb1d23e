//! MPPI (model predictive path integral control, Williams et al. 2017) as an iterated
//! sampling solver batched over envs. Iteration i scores the current mean (candidate 0) and
//! `samples - 1` perturbations `mean + var_scale * noise_decay^i * N(0, 1)`, clipped to the
//! bounds; the new mean is the average of the `topk` lowest-cost candidates weighted by
//! exp(-(c - c_min) / lambda), with the costs first rescaled to [0, 1] when `normalize`.
use super::cem::{check_costs, check_shape, elites, keep_best, PlanShape, Solution};
use super::config::MppiConfig;
use super::solver::{clip_bounds, configured, Bounds, CostFn, Solver, WarmStart};
use crate::Result;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;

pub struct Mppi {
    cfg: MppiConfig,
    shape: Option<PlanShape>,
    bounds: Option<Bounds>,
    warm: WarmStart,
}

impl Mppi {
    pub fn new(cfg: MppiConfig) -> Self {
        Mppi { cfg, shape: None, bounds: None, warm: WarmStart::default() }
    }
}

/// The exp(-(c - c_min) / (lambda * scale)) weights of `costs` (lowest first), normalized.
pub fn mppi_weights(costs: &[f32], lambda: f32, normalize: bool) -> Vec<f64> {
    let lo = costs.iter().copied().fold(f32::INFINITY, f32::min) as f64;
    let hi = costs.iter().copied().fold(f32::NEG_INFINITY, f32::max) as f64;
    let scale = if normalize && hi > lo && (hi - lo).is_finite() { hi - lo } else { 1.0 };
    let w: Vec<f64> = costs.iter().map(|&c| (-(c as f64 - lo) / (scale * lambda as f64)).exp()).collect();
    let total: f64 = w.iter().sum();
    w.into_iter().map(|v| v / total).collect()
}

impl Solver for Mppi {
    fn name(&self) -> &'static str {
        "mppi"
    }

    fn configure(&mut self, shape: PlanShape, bounds: Option<Bounds>) -> Result<()> {
        self.bounds = clip_bounds(shape, bounds, self.cfg.clip, "MPPI")?;
        self.shape = Some(shape);
        self.forget();
        Ok(())
    }

    fn solve(&mut self, rngs: &mut [ChaCha8Rng], cost: &mut CostFn<'_>) -> Result<Solution> {
        let cfg = &self.cfg;
        cfg.validate("MPPI")?;
        let shape = configured(self.shape, "MPPI")?;
        check_shape(shape, rngs.len())?;
        let (per, envs, n) = (shape.per_env(), shape.envs, cfg.samples);
        let mut mean = self.warm.take().unwrap_or_else(|| vec![0.0; shape.len()]);
        let mut best = vec![0.0; shape.len()];
        let mut best_cost = vec![f32::INFINITY; envs];
        let mut cands = vec![0.0f32; envs * n * per];
        for it in 0..cfg.iterations {
            let sigma = cfg.var_scale * cfg.noise_decay.powi(it as i32);
            let bounds = self.bounds.as_ref();
            cands.par_chunks_mut(n * per).zip(rngs.par_iter_mut()).zip(mean.par_chunks(per)).for_each(|((c, rng), m)| {
                c[..per].copy_from_slice(m);
                for row in c[per..].chunks_mut(per) {
                    for (x, mu) in row.iter_mut().zip(m) {
                        let z: f32 = rng.sample(StandardNormal);
                        *x = mu + sigma * z;
                    }
                }
                if let Some(b) = bounds {
                    c.chunks_mut(per).for_each(|row| b.clip(row));
                }
            });
            let costs = cost(&cands, shape.cands(n))?;
            check_costs(&costs, envs, n)?;
            for e in 0..envs {
                let ce = &costs[e * n..(e + 1) * n];
                let xe = &cands[e * n * per..(e + 1) * n * per];
                let idx = elites(ce, cfg.topk);
                keep_best(ce, xe, idx[0], &mut best_cost[e], &mut best[e * per..(e + 1) * per]);
                let sel: Vec<f32> = idx.iter().map(|&i| ce[i]).collect();
                let w = mppi_weights(&sel, cfg.lambda, cfg.normalize);
                let m = &mut mean[e * per..(e + 1) * per];
                for (j, mj) in m.iter_mut().enumerate() {
                    *mj = idx.iter().zip(&w).map(|(&i, wi)| wi * xe[i * per + j] as f64).sum::<f64>() as f32;
                }
            }
        }
        let plan = if cfg.return_best { best } else { mean.clone() };
        self.warm.record(mean);
        Ok(Solution { shape, plan, best_cost })
    }

    fn shift(&mut self, executed: usize) {
        self.warm.shift(self.shape, executed);
    }

    fn forget(&mut self) {
        self.warm.forget();
    }
}
