//! iCEM (Pinneri et al., "Sample-efficient Cross-Entropy Method for Real-time Planning", 2020),
//! batched over envs like Gaussian CEM. Per iteration i, every env draws `population(i)`
//! candidates `mean + std * noise`, where the noise of each coordinate is a colored sequence
//! along the horizon (power spectrum ~ 1 / f^beta), clipped to the bounds; then come the
//! carried elites (iteration 0: the last solve's kept elites shifted by the executed steps, their
//! new tail from a fresh sample; later iterations: the previous iteration's kept elites) and, in
//! the last iteration, the mean itself. The refit blends the elite mean and std (ddof 0) with
//! the old ones by `momentum`.
use super::cem::{check_costs, check_shape, elite_stats, elites, keep_best, shift_plan, PlanShape, Solution};
use super::config::IcemConfig;
use super::solver::{clip_bounds, configured, Bounds, CostFn, Solver};
use crate::{Error, Result};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;

/// Gaussian sequences of length `n` with power spectrum ~ 1 / f^beta (Timmer and Koenig's
/// method, as the `colorednoise` package draws them): random Fourier coefficients scaled by
/// f^(-beta/2), transformed back, normalized to unit variance of the non-constant part.
/// beta = 0 is white noise; beta = 2 is red (Brownian-like) noise.
#[derive(Clone, Debug)]
pub struct ColoredNoise {
    n: usize,
    /// Std of coefficient k (k = 0..=n/2).
    scales: Vec<f64>,
    sigma: f64,
}

impl ColoredNoise {
    pub fn new(beta: f32, n: usize) -> Result<Self> {
        if n == 0 || !beta.is_finite() || beta < 0.0 {
            return Err(Error::input(format!("colored noise needs a length >= 1 and beta >= 0, got {n} and {beta}")));
        }
        let fmin = 1.0 / n as f64;
        let scales: Vec<f64> = (0..=n / 2).map(|k| ((k as f64 / n as f64).max(fmin)).powf(-(beta as f64) / 2.0)).collect();
        let mut w2 = 0.0;
        for (k, s) in scales.iter().enumerate().skip(1) {
            // The Nyquist coefficient of an even length has no imaginary part: half the power.
            let f = if n.is_multiple_of(2) && k == n / 2 { 0.5 } else { 1.0 };
            w2 += (s * f).powi(2);
        }
        let sigma = 2.0 * w2.sqrt() / n as f64;
        Ok(ColoredNoise { n, scales, sigma })
    }

    pub fn len(&self) -> usize {
        self.n
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Fills `out` (length n) with one sequence. A length-1 sequence is one standard normal.
    pub fn sample(&self, rng: &mut ChaCha8Rng, out: &mut [f32]) {
        let n = self.n;
        if n == 1 {
            out[0] = rng.sample(StandardNormal);
            return;
        }
        let m = n / 2;
        let mut re = vec![0.0f64; m + 1];
        let mut im = vec![0.0f64; m + 1];
        for k in 0..=m {
            let (a, b): (f64, f64) = (rng.sample(StandardNormal), rng.sample(StandardNormal));
            re[k] = a * self.scales[k];
            im[k] = b * self.scales[k];
        }
        im[0] = 0.0;
        re[0] *= std::f64::consts::SQRT_2;
        let even = n.is_multiple_of(2);
        if even {
            im[m] = 0.0;
            re[m] *= std::f64::consts::SQRT_2;
        }
        // The inverse real DFT, summed directly (horizons are short).
        let last = if even { m - 1 } else { m };
        for (t, o) in out.iter_mut().enumerate().take(n) {
            let mut y = re[0];
            for k in 1..=last {
                let ang = std::f64::consts::TAU * (k * t) as f64 / n as f64;
                y += 2.0 * (re[k] * ang.cos() - im[k] * ang.sin());
            }
            if even {
                y += re[m] * if t % 2 == 0 { 1.0 } else { -1.0 };
            }
            *o = (y / n as f64 / self.sigma) as f32;
        }
    }
}

/// Rows carried into an iteration, `[E, count, per]`.
#[derive(Clone, Debug, Default)]
struct Carried {
    count: usize,
    rows: Vec<f32>,
    /// Leading values of each row that are real (the rest is filled from a fresh sample).
    valid: usize,
}

pub struct Icem {
    cfg: IcemConfig,
    shape: Option<PlanShape>,
    bounds: Option<Bounds>,
    /// The last solve's final mean and kept elites.
    last: Option<(Vec<f32>, Carried)>,
    warm: Option<(Vec<f32>, Carried)>,
}

impl Icem {
    pub fn new(cfg: IcemConfig) -> Self {
        Icem { cfg, shape: None, bounds: None, last: None, warm: None }
    }
}

impl Solver for Icem {
    fn name(&self) -> &'static str {
        "icem"
    }

    fn configure(&mut self, shape: PlanShape, bounds: Option<Bounds>) -> Result<()> {
        self.bounds = clip_bounds(shape, bounds, self.cfg.clip, "iCEM")?;
        self.shape = Some(shape);
        self.forget();
        Ok(())
    }

    fn solve(&mut self, rngs: &mut [ChaCha8Rng], cost: &mut CostFn<'_>) -> Result<Solution> {
        let cfg = &self.cfg;
        cfg.validate("iCEM")?;
        let shape = configured(self.shape, "iCEM")?;
        check_shape(shape, rngs.len())?;
        let noise = ColoredNoise::new(cfg.beta, shape.horizon)?;
        let (mut mean, mut carried) = match self.warm.take() {
            Some((m, c)) => (m, if cfg.shift_elites { c } else { Carried::default() }),
            None => (vec![0.0; shape.len()], Carried::default()),
        };
        let mut std = vec![cfg.var_scale; shape.len()];
        let mut best = Best { plan: vec![0.0; shape.len()], cost: vec![f32::INFINITY; shape.envs] };
        for it in 0..cfg.iterations {
            let fresh = cfg.population(it);
            let with_mean = it + 1 == cfg.iterations && cfg.add_mean_last;
            let n = fresh + carried.count + with_mean as usize;
            let draw = Draw { shape, fresh, with_mean, bounds: self.bounds.as_ref(), noise: &noise };
            let cands = draw.candidates(rngs, &mean, &std, &carried);
            let costs = cost(&cands, shape.cands(n))?;
            check_costs(&costs, shape.envs, n)?;
            carried = refit(cfg, shape, n, &cands, &costs, (&mut mean, &mut std), &mut best);
        }
        let plan = if cfg.return_best { best.plan } else { mean.clone() };
        self.last = Some((mean, carried));
        Ok(Solution { shape, plan, best_cost: best.cost })
    }

    fn shift(&mut self, executed: usize) {
        let (Some((mean, elites)), Some(shape)) = (&self.last, self.shape) else { return };
        let kept = if executed >= shape.horizon || elites.count == 0 {
            Carried::default()
        } else {
            let valid = (shape.horizon - executed) * shape.dim;
            let rows = elites.rows.chunks(shape.per_env()).flat_map(|r| r[shape.per_env() - valid..].iter().copied().chain(std::iter::repeat_n(0.0, shape.per_env() - valid))).collect();
            Carried { count: elites.count, rows, valid }
        };
        self.warm = Some((shift_plan(mean, shape, executed), kept));
    }

    fn forget(&mut self) {
        self.last = None;
        self.warm = None;
    }
}

/// The lowest-cost candidate seen per env, and its cost.
struct Best {
    plan: Vec<f32>,
    cost: Vec<f32>,
}

/// How one iteration draws its candidates.
struct Draw<'a> {
    shape: PlanShape,
    /// Colored-noise samples around the mean.
    fresh: usize,
    /// The mean itself is the last candidate.
    with_mean: bool,
    bounds: Option<&'a Bounds>,
    noise: &'a ColoredNoise,
}

impl Draw<'_> {
    /// Every env's candidates, `[envs, n, per]`: the fresh samples, then the carried elites
    /// (each shifted elite's new tail from a fresh sample), then the mean when asked; clipped
    /// to the bounds.
    fn candidates(&self, rngs: &mut [ChaCha8Rng], mean: &[f32], std: &[f32], car: &Carried) -> Vec<f32> {
        let (shape, fresh, per) = (self.shape, self.fresh, self.shape.per_env());
        let n = fresh + car.count + self.with_mean as usize;
        let mut cands = vec![0.0f32; shape.envs * n * per];
        cands.par_chunks_mut(n * per).zip(rngs.par_iter_mut()).zip(mean.par_chunks(per).zip(std.par_chunks(per))).enumerate().for_each(|(e, ((c, rng), (m, s)))| {
            let (h, d) = (shape.horizon, shape.dim);
            let mut seq = vec![0.0f32; h];
            for row in c[..fresh * per].chunks_mut(per) {
                for j in 0..d {
                    self.noise.sample(rng, &mut seq);
                    for t in 0..h {
                        let q = t * d + j;
                        row[q] = m[q] + s[q] * seq[t];
                    }
                }
            }
            for r in 0..car.count {
                let o = (fresh + r) * per;
                // A shifted elite's new tail comes from fresh sample r.
                let src = (r % fresh.max(1)) * per;
                c.copy_within(src + car.valid..src + per, o + car.valid);
                let from = (e * car.count + r) * per;
                c[o..o + car.valid].copy_from_slice(&car.rows[from..from + car.valid]);
            }
            if self.with_mean {
                c[(n - 1) * per..].copy_from_slice(m);
            }
            if let Some(b) = self.bounds {
                c.chunks_mut(per).for_each(|row| b.clip(row));
            }
        });
        cands
    }
}

/// Refits every env's mean and std to its `topk` elites with momentum, keeps its best
/// candidate, and returns the elites carried into the next iteration.
fn refit(cfg: &IcemConfig, shape: PlanShape, n: usize, cands: &[f32], costs: &[f32], (mean, std): (&mut [f32], &mut [f32]), best: &mut Best) -> Carried {
    let (per, keep) = (shape.per_env(), cfg.kept());
    let (mut em, mut es) = (vec![0.0f32; per], vec![0.0f32; per]);
    let mut next = Carried { count: keep, rows: vec![0.0; shape.envs * keep * per], valid: per };
    for e in 0..shape.envs {
        let ce = &costs[e * n..(e + 1) * n];
        let xe = &cands[e * n * per..(e + 1) * n * per];
        let idx = elites(ce, cfg.topk);
        keep_best(ce, xe, idx[0], &mut best.cost[e], &mut best.plan[e * per..(e + 1) * per]);
        elite_stats(xe, per, &idx, 0, &mut em, &mut es);
        let a = cfg.momentum;
        let (m, s) = (&mut mean[e * per..(e + 1) * per], &mut std[e * per..(e + 1) * per]);
        for j in 0..per {
            m[j] = a * m[j] + (1.0 - a) * em[j];
            s[j] = a * s[j] + (1.0 - a) * es[j];
            if let Some(f) = cfg.min_std {
                s[j] = s[j].max(f);
            }
        }
        for (r, &i) in idx.iter().take(keep).enumerate() {
            let o = (e * keep + r) * per;
            next.rows[o..o + per].copy_from_slice(&xe[i * per..(i + 1) * per]);
        }
    }
    next
}
