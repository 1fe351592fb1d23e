//! The high level of Hi-LeWM: a solve over h_h macro latents toward the goal (Gaussian CEM,
//! iCEM, MPPI, empirical-macro CEM, or CEM over a VQ model's codes) and the p_hi rollout of a
//! plan into waypoint targets.
use crate::backend::{CandShape, Latents, WorldModel};
use crate::plan::cem::PlanShape;
use crate::plan::config::{HighConfig, SolverConfig};
use crate::plan::discrete;
use crate::plan::empirical::MacroBank;
use crate::plan::rng::{streams, Purpose};
use crate::plan::select::build;
use crate::plan::solver::Solver;
use crate::{Error, Result};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

pub struct HighLevel {
    cfg: HighConfig,
    seed: u64,
    macro_dim: usize,
    solver: Box<dyn Solver>,
    rngs: Vec<ChaCha8Rng>,
    solves: usize,
    /// Candidate macro steps scored per env since the reset (candidates x h_h).
    rollout_steps: u64,
}

impl HighLevel {
    /// `bank` is required by the empirical solver and must cover h_h stages of d_l-wide macros.
    pub fn new(wm: &dyn WorldModel, cfg: HighConfig, bank: Option<Arc<MacroBank>>, seed: u64) -> Result<Self> {
        cfg.validate("high-level planner")?;
        let high = wm.config().high.as_ref().ok_or_else(|| {
            Error::input("hierarchical planning needs high-level weights (p_hi and g): load a Hi-LeWM model file")
        })?;
        let macro_dim = high.macro_encoder.latent_dim;
        if let SolverConfig::Empirical(e) = &cfg.solver {
            let b = bank.as_ref().ok_or_else(|| Error::input("empirical-macro CEM needs a macro bank (build one from the training actions)"))?;
            if b.dim != macro_dim {
                return Err(Error::input(format!("macro bank entries are {}-D, the model's macros are {macro_dim}-D", b.dim)));
            }
            if cfg.horizon > b.stages {
                return Err(Error::config(format!("high-level horizon h_h {} exceeds the bank's {} stages per entry", cfg.horizon, b.stages)));
            }
            if e.chunk_len > high.macro_encoder.max_seq_len {
                return Err(Error::config(format!("chunk_len {} exceeds the macro encoder's max_seq_len {}", e.chunk_len, high.macro_encoder.max_seq_len)));
            }
        }
        let solver = match &cfg.solver {
            SolverConfig::Discrete(d) => discrete::build(d, wm.macro_codebook(), bank)?,
            _ => build(&cfg.solver, bank)?,
        };
        Ok(HighLevel { cfg, seed, macro_dim, solver, rngs: Vec::new(), solves: 0, rollout_steps: 0 })
    }

    pub fn config(&self) -> &HighConfig {
        &self.cfg
    }

    pub fn reset(&mut self, ids: &[u64]) -> Result<()> {
        self.rngs = streams(self.seed, Purpose::High, ids);
        // Macro latents are unbounded: no clipping at this level.
        self.solver.configure(PlanShape { envs: ids.len(), horizon: self.cfg.horizon, dim: self.macro_dim }, None)?;
        self.solves = 0;
        self.rollout_steps = 0;
        Ok(())
    }

    pub fn solves(&self) -> usize {
        self.solves
    }

    /// Candidate macro steps scored per env since the reset.
    pub fn rollout_steps(&self) -> u64 {
        self.rollout_steps
    }

    /// A macro plan `[E, h_h, d_l]` from `ctx` toward `goal`.
    pub fn plan(&mut self, wm: &mut dyn WorldModel, ctx: &Latents, goal: &Latents) -> Result<Vec<f32>> {
        let envs = self.rngs.len();
        if envs == 0 {
            return Err(Error::input("high-level planner used before reset"));
        }
        let mut scored = 0u64;
        let mut cost = |c: &[f32], s: CandShape| {
            scored += (s.cands * s.horizon) as u64;
            wm.high_costs(ctx, goal, c, s)
        };
        let sol = self.solver.solve(&mut self.rngs, &mut cost)?;
        // Empirical CEM ignores the shift: it has no warm start.
        if self.cfg.warm_start {
            self.solver.shift(self.cfg.warm_shift);
        }
        self.rollout_steps += scored;
        self.solves += 1;
        Ok(sol.plan)
    }

    /// The first `count` waypoints z_1^..z_count^ of `plan` rolled out by p_hi from `ctx`:
    /// element k holds `[E, D]`.
    pub fn waypoints(&self, wm: &mut dyn WorldModel, ctx: &Latents, plan: &[f32], count: usize) -> Result<Vec<Latents>> {
        let (envs, h, dl) = (ctx.rows, self.cfg.horizon, self.macro_dim);
        if count == 0 || count > h || plan.len() != envs * h * dl {
            return Err(Error::input(format!("cannot roll out {count} waypoints of a {}-value plan for {envs} envs x {h} macros", plan.len())));
        }
        let macros: Vec<f32> = plan.chunks(h * dl).flat_map(|p| p[..count * dl].iter().copied()).collect();
        let shape = CandShape { envs, cands: 1, horizon: count, dim: dl };
        let z = wm.high_rollout(ctx, &macros, shape)?;
        if z.rows != envs * count {
            return Err(Error::Shape { what: "high-level rollout".into(), expected: vec![envs * count, z.dim], got: vec![z.rows, z.dim] });
        }
        (0..count)
            .map(|k| {
                let data = (0..envs).flat_map(|e| z.row(e * count + k).iter().copied()).collect();
                Latents::new(envs, z.dim, data)
            })
            .collect()
    }
}
