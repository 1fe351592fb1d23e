//! Receding-horizon policies over E envs stepping in lockstep: every env step asks the policy
//! for E env actions.
//!
//! Observations are pulled, not pushed: before each step the caller asks
//! [`Policy::needs_observation`]; only when it says yes does the caller render and encode the
//! current frames and hand the latents `[E, D]` to [`Policy::act`]. Encoding every step would
//! waste an encoder pass on the steps that merely pop a buffered action. The answer depends only
//! on the step and the policy's own schedule, never on the observation, so it is stable.
mod flat;
mod high;
mod low;
mod online;
mod staged;

pub use flat::Flat;
pub use high::HighLevel;
pub use low::{LowLevel, Probes};
pub use online::Online;
pub use staged::{Staged, Targets};

use crate::backend::{Latents, WorldModel};
use crate::{Error, Result};

/// A batch of episodes starting together.
#[derive(Clone, Debug)]
pub struct Episodes {
    /// Goal latents `[E, D]`.
    pub goals: Latents,
    /// A stable id per episode (e.g. its index in the evaluation's start list): it keys the
    /// episode's random streams, so results do not depend on how episodes are batched.
    pub ids: Vec<u64>,
    /// Oracle targets for the oracle-subgoal policy: stage k's latents `[E, D]` for each k.
    pub waypoints: Option<Vec<Latents>>,
}

impl Episodes {
    pub fn new(goals: Latents, ids: Vec<u64>) -> Result<Self> {
        if goals.rows == 0 || ids.len() != goals.rows {
            return Err(Error::input(format!("{} episode ids for {} goal latents", ids.len(), goals.rows)));
        }
        Ok(Episodes { goals, ids, waypoints: None })
    }
    pub fn envs(&self) -> usize {
        self.goals.rows
    }
}

/// Counts of the planning work done since the last reset.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PlanCounts {
    pub low_solves: usize,
    pub high_solves: usize,
    /// Candidate block steps the low level scored per env (candidates x horizon, summed over
    /// solves): the unit of model work (predictor steps, or simulator blocks).
    pub low_rollout_steps: u64,
    /// Candidate macro steps the high level scored per env.
    pub high_rollout_steps: u64,
}

/// A receding-horizon controller of E envs stepping in lockstep: flat planning, the online
/// and staged hierarchies and the oracle are policies over one or two [`LowLevel`] /
/// [`HighLevel`] solvers.
///
/// Why this grain: the evaluation loop owns the envs, the renderer and the encoder, and a policy
/// owns only its schedule (when to replan, which subgoal is current, what is buffered). The loop
/// asks `needs_observation(step)`, encodes frames only then, and calls `act` for every env step;
/// the policy reaches the model only through the `WorldModel` it is handed, so the same policy
/// runs on the CPU, the GPU or PushT's own simulator. Latents are `[E, D]`, actions `[E, A]` in
/// env units. `Send`, so a front can run it off its caller's thread (the Python `Planner`).
pub trait Policy: Send {
    /// Starts a new batch of episodes; drops every buffer and warm start.
    fn reset(&mut self, wm: &mut dyn WorldModel, episodes: &Episodes) -> Result<()>;
    /// Whether `act(step)` will plan and therefore needs the current observation's latents.
    fn needs_observation(&self, step: usize) -> bool;
    /// Env actions `[E, action_dim]` (de-normalized, not clipped) for env step `step`. Steps
    /// run 0, 1, 2, ... after each reset; `obs` must be given when `needs_observation(step)`.
    fn act(&mut self, wm: &mut dyn WorldModel, step: usize, obs: Option<&Latents>) -> Result<Vec<f32>>;
    fn counts(&self) -> PlanCounts;
    /// The low level every policy executes through (e.g. to keep its probes).
    fn low(&mut self) -> &mut LowLevel;
}

/// Shared step bookkeeping: steps must come in order, and observations when asked for.
#[derive(Clone, Debug, Default)]
struct Clock {
    next: Option<usize>,
}

impl Clock {
    fn reset(&mut self) {
        self.next = Some(0);
    }
    fn tick(&mut self, step: usize) -> Result<()> {
        match self.next {
            None => Err(Error::input("policy asked for an action before reset")),
            Some(n) if n != step => Err(Error::input(format!("policy asked for step {step}, expected step {n}"))),
            Some(n) => {
                self.next = Some(n + 1);
                Ok(())
            }
        }
    }
}

fn need_obs(obs: Option<&Latents>, envs: usize, step: usize) -> Result<&Latents> {
    let o = obs.ok_or_else(|| Error::input(format!("the policy replans at step {step} and needs the current observation")))?;
    if o.rows != envs {
        return Err(Error::Shape { what: "observation latents".into(), expected: vec![envs, o.dim], got: vec![o.rows, o.dim] });
    }
    Ok(o)
}

fn check_goals(wm: &dyn WorldModel, ep: &Episodes) -> Result<()> {
    let d = wm.config().latent_dim();
    if ep.goals.dim != d {
        return Err(Error::Shape { what: "goal latents".into(), expected: vec![ep.envs(), d], got: vec![ep.goals.rows, ep.goals.dim] });
    }
    Ok(())
}
