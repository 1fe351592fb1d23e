//! Hi-LeWM with online high-level replanning (docs/planning.md section 4).
//!
//! The high level replans every `replan_every` env steps toward the goal and hands the low level
//! only z_1^, the p_hi rollout of its first macro. The low level replans toward the current
//! subgoal only when its buffer is empty and keeps its warm start across high-level replans.
//! Reference quirk, kept by default: a new subgoal is picked up only when the low-level buffer
//! empties, so with replan_every = 3 and r_l = 1 block (5 steps) some high-level plans are never
//! acted on. `follow_new_subgoal` clears the buffer at each high-level replan instead.
use super::{check_goals, need_obs, Clock, Episodes, HighLevel, LowLevel, PlanCounts, Policy};
use crate::backend::{Latents, WorldModel};
use crate::{Error, Result};

pub struct Online {
    high: HighLevel,
    low: LowLevel,
    goals: Option<Latents>,
    subgoal: Option<Latents>,
    clock: Clock,
}

impl Online {
    pub fn new(high: HighLevel, low: LowLevel) -> Self {
        Online { high, low, goals: None, subgoal: None, clock: Clock::default() }
    }

    fn high_due(&self, step: usize) -> bool {
        step.is_multiple_of(self.high.config().replan_every)
    }

    /// The subgoal the low level is currently handed (after the last high-level replan).
    pub fn subgoal(&self) -> Option<&Latents> {
        self.subgoal.as_ref()
    }
}

impl Policy for Online {
    fn reset(&mut self, wm: &mut dyn WorldModel, ep: &Episodes) -> Result<()> {
        check_goals(wm, ep)?;
        self.high.reset(&ep.ids)?;
        self.low.reset(&ep.ids)?;
        self.goals = Some(ep.goals.clone());
        self.subgoal = None;
        self.clock.reset();
        Ok(())
    }

    fn needs_observation(&self, step: usize) -> bool {
        self.high_due(step) || self.low.is_empty()
    }

    fn act(&mut self, wm: &mut dyn WorldModel, step: usize, obs: Option<&Latents>) -> Result<Vec<f32>> {
        self.clock.tick(step)?;
        let goals = self.goals.as_ref().ok_or_else(|| Error::input("policy used before reset"))?;
        if self.high_due(step) {
            let o = need_obs(obs, goals.rows, step)?;
            let plan = self.high.plan(wm, o, goals)?;
            self.subgoal = self.high.waypoints(wm, o, &plan, 1)?.pop();
            if self.high.config().follow_new_subgoal {
                self.low.clear_buffer();
            }
        }
        if self.low.is_empty() {
            let o = need_obs(obs, goals.rows, step)?;
            let target = self.subgoal.as_ref().ok_or_else(|| Error::input("no subgoal yet"))?;
            self.low.replan(wm, o, target)?;
        }
        self.low.pop()
    }

    fn low(&mut self) -> &mut LowLevel {
        &mut self.low
    }

    fn counts(&self) -> PlanCounts {
        PlanCounts { low_solves: self.low.solves(), high_solves: self.high.solves(), low_rollout_steps: self.low.rollout_steps(), high_rollout_steps: self.high.rollout_steps() }
    }
}
