//! The low-level receding-horizon executor shared by every policy: a solver (CEM, iCEM or
//! MPPI) over action blocks toward a target latent, a buffer of de-normalized env actions, and
//! the warm start.
use crate::backend::{CandShape, Latents, WorldModel};
use crate::model::config::ActionStats;
use crate::plan::cem::{elites, PlanShape};
use crate::plan::config::LowConfig;
use crate::plan::rng::{streams, Purpose};
use crate::plan::select::build;
use crate::plan::solver::{Bounds, Solver};
use crate::{Error, Result};
use rand_chacha::ChaCha8Rng;

pub struct LowLevel {
    cfg: LowConfig,
    seed: u64,
    stats: ActionStats,
    frameskip: usize,
    action_dim: usize,
    block: usize,
    rngs: Vec<ChaCha8Rng>,
    solver: Box<dyn Solver>,
    /// The action box in normalized units, per coordinate of a block.
    bounds: Bounds,
    /// `[E, steps, action_dim]` env actions of the executed prefix of the last plan.
    buffer: Vec<f32>,
    steps: usize,
    cursor: usize,
    solves: usize,
    /// Candidate block steps scored per env since the reset (candidates x horizon).
    rollout_steps: u64,
    /// How many of each solve's candidates to keep as probes (0: none).
    probe_count: usize,
    /// The last solve's probes, until taken.
    probes: Option<Probes>,
}

/// Plans a solve produced or scored, kept so that what they really do can be simulated and set
/// against what the model predicted of them (the data that shows a model where a planner
/// exploits it). Per env: the returned plan first, then the lowest-cost candidate of evenly
/// spaced solver iterations (the last one always), as env actions.
#[derive(Clone, Debug, PartialEq)]
pub struct Probes {
    /// Plans per env.
    pub per_env: usize,
    /// Env steps per plan (horizon x frameskip).
    pub steps: usize,
    pub action_dim: usize,
    /// `[E, per_env, steps, action_dim]` de-normalized env actions.
    pub actions: Vec<f32>,
}

impl Probes {
    pub fn envs(&self) -> usize {
        self.actions.len() / (self.per_env * self.steps * self.action_dim).max(1)
    }
    /// Plan `p` of env `e`: `[steps, action_dim]`.
    pub fn plan(&self, e: usize, p: usize) -> &[f32] {
        let n = self.steps * self.action_dim;
        let o = (e * self.per_env + p) * n;
        &self.actions[o..o + n]
    }
}

/// Appends a normalized plan's env actions to `out`. A block token is `frameskip` consecutive
/// env actions, step-major, so coordinate `i` of a plan is action coordinate `i % action_dim`.
fn denormalize(stats: &ActionStats, plan: &[f32], out: &mut Vec<f32>) {
    let a = stats.mean.len();
    out.extend(plan.iter().enumerate().map(|(i, v)| v * stats.std[i % a] + stats.mean[i % a]));
}

/// `k` indices evenly spaced over `0..n`, the last always included (all of them when k >= n).
fn spaced(n: usize, k: usize) -> Vec<usize> {
    match (n, k) {
        (0, _) | (_, 0) => Vec::new(),
        _ if k >= n => (0..n).collect(),
        (_, 1) => vec![n - 1],
        _ => (0..k).map(|i| (i * (n - 1) + (k - 1) / 2) / (k - 1)).collect(),
    }
}

impl LowLevel {
    /// `stats` are the dataset's action statistics, used to map plans back to env actions.
    pub fn new(wm: &dyn WorldModel, cfg: LowConfig, stats: ActionStats, seed: u64) -> Result<Self> {
        cfg.validate("low-level planner")?;
        let mc = wm.config();
        let a = mc.action_dim;
        if stats.mean.len() != a || stats.std.len() != a {
            return Err(Error::input(format!("action stats have {} means / {} stds, the model's actions are {a}-D", stats.mean.len(), stats.std.len())));
        }
        if stats.std.iter().chain(&stats.mean).any(|v| !v.is_finite()) {
            return Err(Error::input("action stats must be finite"));
        }
        if stats.std.iter().any(|s| *s <= 0.0) {
            return Err(Error::input("action stats must have std > 0 in every dimension"));
        }
        // The env-unit box mapped through the z-scoring, for every coordinate of a block.
        let [lo, hi] = cfg.action_bounds;
        let block = mc.block_dim();
        let lo_n = (0..block).map(|i| (lo - stats.mean[i % a]) / stats.std[i % a]).collect();
        let hi_n = (0..block).map(|i| (hi - stats.mean[i % a]) / stats.std[i % a]).collect();
        let bounds = Bounds::new(lo_n, hi_n)?;
        let solver = build(&cfg.solver_config(), None)?;
        Ok(LowLevel {
            cfg,
            seed,
            stats,
            frameskip: mc.frameskip,
            action_dim: a,
            block,
            rngs: Vec::new(),
            solver,
            bounds,
            buffer: Vec::new(),
            steps: 0,
            cursor: 0,
            solves: 0,
            rollout_steps: 0,
            probe_count: 0,
            probes: None,
        })
    }

    /// Keep `k` candidates of every solve besides its plan as [`Probes`] (0: stop keeping).
    pub fn set_probes(&mut self, k: usize) {
        self.probe_count = k;
        self.probes = None;
    }

    /// The last solve's probes, once (None when not keeping probes or already taken).
    pub fn take_probes(&mut self) -> Option<Probes> {
        self.probes.take()
    }

    pub fn config(&self) -> &LowConfig {
        &self.cfg
    }

    pub fn reset(&mut self, ids: &[u64]) -> Result<()> {
        self.rngs = streams(self.seed, Purpose::Low, ids);
        let shape = PlanShape { envs: ids.len(), horizon: self.cfg.horizon, dim: self.block };
        self.solver.configure(shape, Some(self.bounds.clone()))?;
        self.clear();
        self.solves = 0;
        self.rollout_steps = 0;
        Ok(())
    }

    pub fn is_empty(&self) -> bool {
        self.cursor >= self.steps
    }

    /// Drops the buffered actions and the warm start (a stage change).
    pub fn clear(&mut self) {
        self.clear_buffer();
        self.solver.forget();
    }

    /// Drops the buffered actions only, keeping the warm start.
    pub fn clear_buffer(&mut self) {
        self.buffer.clear();
        self.steps = 0;
        self.cursor = 0;
    }

    pub fn solves(&self) -> usize {
        self.solves
    }

    /// Candidate block steps scored per env since the reset: the model work of this level.
    pub fn rollout_steps(&self) -> u64 {
        self.rollout_steps
    }

    fn envs(&self) -> usize {
        self.rngs.len()
    }

    /// Solves toward `target` `[E, D]` from `ctx` `[E, D]` and buffers the first `receding`
    /// blocks as env actions.
    pub fn replan(&mut self, wm: &mut dyn WorldModel, ctx: &Latents, target: &Latents) -> Result<()> {
        let envs = self.envs();
        if envs == 0 {
            return Err(Error::input("low-level planner used before reset"));
        }
        if target.rows != envs || ctx.rows != envs {
            return Err(Error::input(format!("low-level planner has {envs} envs, got {} contexts and {} targets", ctx.rows, target.rows)));
        }
        let mut scored = 0u64;
        let keep = self.probe_count > 0;
        // With probes: every iteration's lowest-cost candidate per env, `[E, horizon * block]`.
        let mut bests: Vec<Vec<f32>> = Vec::new();
        let mut cost = |c: &[f32], s: CandShape| {
            scored += (s.cands * s.horizon) as u64;
            let costs = wm.low_costs(ctx, target, c, s)?;
            if keep && costs.len() == s.envs * s.cands {
                let per = s.horizon * s.dim;
                let mut best = Vec::with_capacity(s.envs * per);
                for e in 0..s.envs {
                    let ce = &costs[e * s.cands..(e + 1) * s.cands];
                    let o = (e * s.cands + elites(ce, 1)[0]) * per;
                    best.extend_from_slice(&c[o..o + per]);
                }
                bests.push(best);
            }
            Ok(costs)
        };
        let sol = self.solver.solve(&mut self.rngs, &mut cost)?;
        self.solves += 1;
        self.rollout_steps += scored;
        if keep {
            let per = sol.shape.per_env();
            let picked = spaced(bests.len(), self.probe_count);
            let mut actions = Vec::with_capacity(envs * (1 + picked.len()) * per);
            for e in 0..envs {
                for plan in std::iter::once(sol.env(e)).chain(picked.iter().map(|&k| &bests[k][e * per..(e + 1) * per])) {
                    denormalize(&self.stats, plan, &mut actions);
                }
            }
            let steps = self.cfg.horizon * self.frameskip;
            self.probes = Some(Probes { per_env: 1 + picked.len(), steps, action_dim: self.action_dim, actions });
        }
        let (r, fs, a) = (self.cfg.receding, self.frameskip, self.action_dim);
        self.steps = r * fs;
        self.cursor = 0;
        self.buffer = Vec::with_capacity(envs * self.steps * a);
        for e in 0..envs {
            denormalize(&self.stats, &sol.env(e)[..r * self.block], &mut self.buffer);
        }
        if self.cfg.warm_start {
            self.solver.shift(r);
        }
        Ok(())
    }

    /// The next buffered env action of every env, `[E, action_dim]`.
    pub fn pop(&mut self) -> Result<Vec<f32>> {
        if self.is_empty() {
            return Err(Error::input("low-level action buffer is empty: replan first"));
        }
        let (a, t) = (self.action_dim, self.cursor);
        let out = (0..self.envs()).flat_map(|e| {
            let o = (e * self.steps + t) * a;
            self.buffer[o..o + a].iter().copied()
        });
        let out = out.collect();
        self.cursor += 1;
        Ok(out)
    }
}
