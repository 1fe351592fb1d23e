//! Staged execution (docs/planning.md section 6) and oracle-subgoal acting (section 8).
//!
//! Targets are fixed for the whole episode: either planned once at step 0 by the high level
//! (z_1^..z_{h_h}^ of one p_hi rollout) or supplied with the episodes (the oracle: encoded
//! future dataset frames). The active target is `min(step / stage_duration, K - 1)`; the last
//! one stays active until the budget ends. At each stage change the low-level buffer and warm
//! start are cleared; within a stage the low level replans in closed loop when its buffer empties.
use super::{check_goals, need_obs, Clock, Episodes, HighLevel, LowLevel, PlanCounts, Policy};
use crate::backend::{Latents, WorldModel};
use crate::{Error, Result};

/// Where the stage targets come from.
pub enum Targets {
    /// Planned once per episode batch by the high level.
    Planned(HighLevel),
    /// `Episodes::waypoints`, given by the caller.
    Oracle,
}

pub struct Staged {
    source: Targets,
    low: LowLevel,
    stage_duration: usize,
    goals: Option<Latents>,
    targets: Vec<Latents>,
    stage: usize,
    clock: Clock,
}

impl Staged {
    /// `stage_duration` in env steps (see `config::default_stage_duration`).
    pub fn new(source: Targets, low: LowLevel, stage_duration: usize) -> Result<Self> {
        if stage_duration == 0 {
            return Err(Error::config("stage_duration must be >= 1 env step"));
        }
        Ok(Staged { source, low, stage_duration, goals: None, targets: Vec::new(), stage: 0, clock: Clock::default() })
    }

    /// The stage active at `step`, given `count` targets.
    pub fn stage_at(&self, step: usize, count: usize) -> usize {
        (step / self.stage_duration).min(count.saturating_sub(1))
    }

    fn stages(&self) -> usize {
        match &self.source {
            Targets::Planned(h) => h.config().horizon,
            Targets::Oracle => self.targets.len(),
        }
    }

    /// The stage targets of the current batch (empty before the first step of a planned batch).
    pub fn targets(&self) -> &[Latents] {
        &self.targets
    }
}

impl Policy for Staged {
    fn reset(&mut self, wm: &mut dyn WorldModel, ep: &Episodes) -> Result<()> {
        check_goals(wm, ep)?;
        self.targets.clear();
        match &mut self.source {
            Targets::Planned(h) => h.reset(&ep.ids)?,
            Targets::Oracle => {
                let w = ep.waypoints.as_ref().filter(|w| !w.is_empty()).ok_or_else(|| Error::input("oracle-subgoal acting needs waypoint latents with the episodes"))?;
                if let Some(bad) = w.iter().find(|l| l.rows != ep.envs() || l.dim != ep.goals.dim) {
                    return Err(Error::Shape { what: "oracle waypoints".into(), expected: vec![ep.envs(), ep.goals.dim], got: vec![bad.rows, bad.dim] });
                }
                self.targets = w.clone();
            }
        }
        self.low.reset(&ep.ids)?;
        self.goals = Some(ep.goals.clone());
        self.stage = 0;
        self.clock.reset();
        Ok(())
    }

    fn needs_observation(&self, step: usize) -> bool {
        let planned_start = step == 0 && matches!(self.source, Targets::Planned(_));
        planned_start || self.stage_at(step, self.stages()) != self.stage || self.low.is_empty()
    }

    fn act(&mut self, wm: &mut dyn WorldModel, step: usize, obs: Option<&Latents>) -> Result<Vec<f32>> {
        self.clock.tick(step)?;
        let goals = self.goals.as_ref().ok_or_else(|| Error::input("policy used before reset"))?;
        if step == 0 {
            if let Targets::Planned(high) = &mut self.source {
                let o = need_obs(obs, goals.rows, step)?;
                let plan = high.plan(wm, o, goals)?;
                self.targets = high.waypoints(wm, o, &plan, high.config().horizon)?;
            }
        }
        let stage = self.stage_at(step, self.targets.len());
        if stage != self.stage {
            self.low.clear();
            self.stage = stage;
        }
        if self.low.is_empty() {
            let o = need_obs(obs, goals.rows, step)?;
            self.low.replan(wm, o, &self.targets[stage])?;
        }
        self.low.pop()
    }

    fn low(&mut self) -> &mut LowLevel {
        &mut self.low
    }

    fn counts(&self) -> PlanCounts {
        let (high, high_steps) = match &self.source {
            Targets::Planned(h) => (h.solves(), h.rollout_steps()),
            Targets::Oracle => (0, 0),
        };
        PlanCounts { low_solves: self.low.solves(), high_solves: high, low_rollout_steps: self.low.rollout_steps(), high_rollout_steps: high_steps }
    }
}
