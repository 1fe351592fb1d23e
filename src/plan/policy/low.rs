//! The low-level receding-horizon executor shared by every policy: a solver (CEM, iCEM or
//! MPPI) over action blocks toward a target latent, a buffer of de-normalized env actions, and
//! the warm start.
use crate::backend::{CandShape, Latents, WorldModel};
use crate::model::config::ActionStats;
use crate::plan::cem::PlanShape;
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
        })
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
        let mut cost = |c: &[f32], s: CandShape| {
            scored += (s.cands * s.horizon) as u64;
            wm.low_costs(ctx, target, c, s)
        };
        let sol = self.solver.solve(&mut self.rngs, &mut cost)?;
        self.solves += 1;
        self.rollout_steps += scored;
        let (r, fs, a) = (self.cfg.receding, self.frameskip, self.action_dim);
        self.steps = r * fs;
        self.cursor = 0;
        self.buffer = Vec::with_capacity(envs * self.steps * a);
        for e in 0..envs {
            // A block token is `frameskip` consecutive env actions, step-major.
            for (i, v) in sol.env(e)[..r * self.block].iter().enumerate() {
                let j = i % a;
                self.buffer.push(v * self.stats.std[j] + self.stats.mean[j]);
            }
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
