//! The low-level receding-horizon executor shared by every policy: Gaussian CEM over action
//! blocks toward a target latent, a buffer of de-normalized env actions, and the warm start.
use crate::backend::{Latents, WorldModel};
use crate::model::config::ActionStats;
use crate::plan::cem::{gaussian, shift_plan, PlanShape};
use crate::plan::config::LowConfig;
use crate::plan::rng::{streams, Purpose};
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
    /// `[E, steps, action_dim]` env actions of the executed prefix of the last plan.
    buffer: Vec<f32>,
    steps: usize,
    cursor: usize,
    warm: Option<Vec<f32>>,
    solves: usize,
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
        Ok(LowLevel {
            cfg,
            seed,
            stats,
            frameskip: mc.frameskip,
            action_dim: a,
            block: mc.block_dim(),
            rngs: Vec::new(),
            buffer: Vec::new(),
            steps: 0,
            cursor: 0,
            warm: None,
            solves: 0,
        })
    }

    pub fn config(&self) -> &LowConfig {
        &self.cfg
    }

    pub fn reset(&mut self, ids: &[u64]) {
        self.rngs = streams(self.seed, Purpose::Low, ids);
        self.clear();
        self.solves = 0;
    }

    pub fn is_empty(&self) -> bool {
        self.cursor >= self.steps
    }

    /// Drops the buffered actions and the warm start (a stage change).
    pub fn clear(&mut self) {
        self.clear_buffer();
        self.warm = None;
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
        let shape = PlanShape { envs, horizon: self.cfg.horizon, dim: self.block };
        let sol = gaussian(&self.cfg.cem, shape, self.warm.as_deref(), &mut self.rngs, |c, s| wm.low_costs(ctx, target, c, s))?;
        self.solves += 1;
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
        self.warm = if self.cfg.warm_start { Some(shift_plan(&sol.plan, shape, r)) } else { None };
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
