//! The batch runner: E envs stepping in lockstep through one policy for a budget of env
//! steps, observing through the model (or as true states), success tested after every step.
use super::retire::Retiring;
use crate::backend::{Frames, Latents, WorldModel};
use crate::plan::policy::{Episodes, PlanCounts, Policy, Probes};
use crate::{Error, Result};
use std::time::Instant;

/// A batch of envs stepping in lockstep, each with its own goal.
pub trait EnvBatch {
    fn envs(&self) -> usize;
    /// Current observations `[E, H, W, 3]` at the model's image size.
    fn observe(&mut self) -> Result<Frames>;
    /// The envs' true states as latents `[E, D]`, for a model whose latent is the state (the
    /// simulator model); envs that cannot say refuse.
    fn observe_states(&mut self) -> Result<Latents> {
        Err(Error::input("this env batch cannot hand out its states as latents"))
    }
    /// Steps env e with `actions[e * A..(e + 1) * A]`.
    fn step(&mut self, actions: &[f32]) -> Result<()>;
    /// Where every env stands against its goal.
    fn status(&self) -> Vec<GoalStatus>;
    /// Simulates each probe plan from its env's current state, leaving the envs as they are,
    /// and keeps the trajectories; envs marked in `skip` are left out. Envs that cannot branch
    /// refuse.
    fn probe(&mut self, _probes: &Probes, _skip: &[bool]) -> Result<()> {
        Err(Error::input("this env batch cannot simulate probe plans"))
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GoalStatus {
    pub success: bool,
    /// Distance of agent and block positions to the goal's (the success test's quantity).
    pub pos_error: f64,
    /// Wrapped block-angle difference, radians.
    pub angle_error: f64,
}

/// How one env of a batch ended.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EnvOutcome {
    /// Env steps taken when the success test first passed.
    pub first_success_step: Option<usize>,
    /// Status after the last step.
    pub last: GoalStatus,
}

/// Totals of one batch run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BatchTiming {
    pub steps: usize,
    pub plan_seconds: f64,
    pub encode_seconds: f64,
    pub env_seconds: f64,
    pub wall_seconds: f64,
    pub counts: PlanCounts,
}

/// How the policy's observations become latents.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Observe {
    /// Render the envs and encode the frames with the model (every learned model).
    #[default]
    Frames,
    /// The envs' true states are the latents (the simulator model).
    States,
}

/// Runs one batch of episodes for `budget` env steps: the policy plans when it says so, on
/// latents of freshly rendered observations; success is tested after every step.
/// `progress(step, successes)` is called after every step.
pub fn run_batch(
    wm: &mut dyn WorldModel,
    policy: &mut dyn Policy,
    env: &mut dyn EnvBatch,
    episodes: &Episodes,
    budget: usize,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<(Vec<EnvOutcome>, BatchTiming)> {
    run_batch_with(wm, policy, env, episodes, budget, RunOptions::default(), progress)
}

/// How a batch is run beyond its policy and budget.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RunOptions {
    pub observe: Observe,
    /// Stop planning an env once it has succeeded (`CellConfig::retire_solved`): its outcome
    /// is kept as it was at its first success.
    pub retire_solved: bool,
}

/// `run_batch` with the observations and retirement as `opts` says.
pub fn run_batch_with(
    wm: &mut dyn WorldModel,
    policy: &mut dyn Policy,
    env: &mut dyn EnvBatch,
    episodes: &Episodes,
    budget: usize,
    opts: RunOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<(Vec<EnvOutcome>, BatchTiming)> {
    let e = env.envs();
    if e != episodes.envs() {
        return Err(Error::input(format!("{e} envs for {} episodes", episodes.envs())));
    }
    let mut wm = Retiring::new(wm, e);
    let wall = Instant::now();
    let mut t = BatchTiming { steps: budget, ..Default::default() };
    let t0 = Instant::now();
    policy.reset(&mut wm, episodes)?;
    t.plan_seconds += t0.elapsed().as_secs_f64();
    let mut first: Vec<Option<usize>> = vec![None; e];
    let mut settled: Vec<Option<GoalStatus>> = vec![None; e];
    for step in 0..budget {
        let obs: Option<Latents> = if policy.needs_observation(step) {
            let t0 = Instant::now();
            let z = match opts.observe {
                Observe::Frames => wm.encode(&env.observe()?)?,
                Observe::States => env.observe_states()?,
            };
            t.encode_seconds += t0.elapsed().as_secs_f64();
            Some(z)
        } else {
            None
        };
        let t0 = Instant::now();
        let actions = policy.act(&mut wm, step, obs.as_ref())?;
        t.plan_seconds += t0.elapsed().as_secs_f64();
        let t0 = Instant::now();
        if let Some(p) = policy.low().take_probes() {
            let retired: Vec<bool> = settled.iter().map(Option::is_some).collect();
            env.probe(&p, &retired)?;
        }
        env.step(&actions)?;
        for (i, s) in env.status().into_iter().enumerate() {
            if s.success && first[i].is_none() {
                first[i] = Some(step + 1);
                if opts.retire_solved {
                    settled[i] = Some(s);
                    wm.retire(i);
                }
            }
        }
        t.env_seconds += t0.elapsed().as_secs_f64();
        progress(step + 1, first.iter().filter(|f| f.is_some()).count());
    }
    t.counts = policy.counts();
    if opts.retire_solved {
        // The work done, as a mean per episode (the policy counts every env's candidates).
        let mean = |total: u64| (total + e as u64 / 2) / e as u64;
        t.counts.low_rollout_steps = mean(wm.low_scored);
        t.counts.high_rollout_steps = mean(wm.high_scored);
    }
    t.wall_seconds = wall.elapsed().as_secs_f64();
    let out = first
        .into_iter()
        .zip(settled)
        .zip(env.status())
        .map(|((f, kept), s)| EnvOutcome { first_success_step: f, last: kept.unwrap_or(s) })
        .collect();
    Ok((out, t))
}

