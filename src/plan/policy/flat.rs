//! Flat LeWM (docs/planning.md section 3): CEM over h blocks toward the goal, execute r blocks
//! (r * frameskip env steps), replan.
use super::{check_goals, need_obs, Clock, Episodes, LowLevel, PlanCounts, Policy};
use crate::backend::{Latents, WorldModel};
use crate::{Error, Result};

pub struct Flat {
    low: LowLevel,
    goals: Option<Latents>,
    clock: Clock,
}

impl Flat {
    pub fn new(low: LowLevel) -> Self {
        Flat { low, goals: None, clock: Clock::default() }
    }
}

impl Policy for Flat {
    fn reset(&mut self, wm: &mut dyn WorldModel, ep: &Episodes) -> Result<()> {
        check_goals(wm, ep)?;
        self.low.reset(&ep.ids)?;
        self.goals = Some(ep.goals.clone());
        self.clock.reset();
        Ok(())
    }

    fn needs_observation(&self, _step: usize) -> bool {
        self.low.is_empty()
    }

    fn act(&mut self, wm: &mut dyn WorldModel, step: usize, obs: Option<&Latents>) -> Result<Vec<f32>> {
        self.clock.tick(step)?;
        let goals = self.goals.as_ref().ok_or_else(|| Error::input("policy used before reset"))?;
        if self.low.is_empty() {
            let o = need_obs(obs, goals.rows, step)?;
            self.low.replan(wm, o, goals)?;
        }
        self.low.pop()
    }

    fn low(&mut self) -> &mut LowLevel {
        &mut self.low
    }

    fn counts(&self) -> PlanCounts {
        PlanCounts { low_solves: self.low.solves(), high_solves: 0, low_rollout_steps: self.low.rollout_steps(), high_rollout_steps: 0 }
    }
}
