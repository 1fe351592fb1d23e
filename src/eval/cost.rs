//! The estimated model FLOPs of a cell: how many CEM solves its policy makes over the budget,
//! times the predictor rollouts each solve evaluates, times the FLOPs of one rollout (the
//! model `hilewm bench` reports GFLOP/s with: GEMM work after the CPU backend's exact savings).
//! Shards are balanced with it and cluster runs sized by it. Encoder passes, the macro bank
//! and the env are left out: on the published PushT models they are well under 1 % of a cell.
use super::bench::{high_rollout_flops, rollout_flops};
use super::cell::{CellConfig, Variant};
use crate::model::config::ModelConfig;
use crate::model::predictor::Savings;
use crate::plan::config::SolverConfig;
use crate::{Error, Result};

/// The solves one episode batch of a cell makes (every episode of the batch solves together).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Schedule {
    pub low_solves: usize,
    pub high_solves: usize,
}

/// The policy's planning schedule over the cell's budget. The policies plan on a schedule that
/// depends only on the step, never on what is observed, so this is exact (the counts a run
/// records in its summary): the low level replans when its buffer of `receding` blocks of
/// `frameskip` env steps runs out, and also at each stage change of staged execution (and at
/// each high-level replan with `follow_new_subgoal`); the high level plans every
/// `replan_every` steps online, once per episode staged, never for oracle subgoals.
pub fn schedule(cfg: &CellConfig, frameskip: usize) -> Schedule {
    let block_steps = (cfg.low.receding * frameskip).max(1);
    let (mut low, mut high) = (0, 0);
    let mut buffered = 0usize;
    let staged = cfg.staged || cfg.variant == Variant::Oracle;
    let stages = cfg.stages().max(1);
    let duration = cfg.stage_duration().max(1);
    let mut stage = 0;
    for step in 0..cfg.budget() {
        match (cfg.variant, &cfg.high) {
            (Variant::Flat, _) | (_, None) => {}
            (_, Some(h)) if !staged => {
                if step % h.replan_every.max(1) == 0 {
                    high += 1;
                    if h.follow_new_subgoal {
                        buffered = 0;
                    }
                }
            }
            (v, Some(_)) => {
                if step == 0 && v != Variant::Oracle {
                    high += 1;
                }
                let s = (step / duration).min(stages - 1);
                if s != stage {
                    stage = s;
                    buffered = 0;
                }
            }
        }
        if buffered == 0 {
            low += 1;
            buffered = block_steps;
        }
        buffered -= 1;
    }
    Schedule { low_solves: low, high_solves: high }
}

/// Candidate rollouts one solve scores: samples x iterations, or iCEM's decaying populations
/// plus the elites it carries from one iteration to the next.
fn candidates(s: &SolverConfig) -> f64 {
    let n = match s {
        SolverConfig::Gaussian(c) => c.samples * c.iterations,
        SolverConfig::Empirical(e) => e.samples * e.iterations,
        SolverConfig::Mppi(m) => m.samples * m.iterations,
        SolverConfig::Discrete(d) => d.samples * d.iterations,
        SolverConfig::Icem(c) => (0..c.iterations).map(|i| c.population(i) + if i > 0 { c.kept() } else { 0 }).sum(),
    };
    n as f64
}

/// FLOPs of a cell on a model with config `model` (its episodes x its solves x samples x
/// iterations x one rollout's FLOPs). Errors when a hierarchical cell meets a LeWM config.
pub fn cell_flops(cfg: &CellConfig, model: &ModelConfig) -> Result<f64> {
    let s = schedule(cfg, model.frameskip);
    let sv = Savings::ALL;
    let low = candidates(&cfg.low.solver_config()) * rollout_flops(model, cfg.low.horizon, sv);
    let high = match (&cfg.high, cfg.variant) {
        (Some(h), Variant::Hilewm | Variant::HilewmC) => {
            let per = high_rollout_flops(model, h.horizon, sv)
                .ok_or_else(|| Error::config(format!("variant {} needs a Hi-LeWM model: the model config has no high level", cfg.variant.name())))?;
            candidates(&h.solver) * per
        }
        _ => 0.0,
    };
    Ok(cfg.episodes as f64 * (s.low_solves as f64 * low + s.high_solves as f64 * high))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::presets;

    #[test]
    fn schedules_by_hand() {
        // Flat d = 25: 50 steps, r = 5 blocks of 5 steps -> a solve every 25 steps.
        let flat = presets::find("pusht-d25-flat-h5-r5").unwrap().cell(Variant::Flat).unwrap();
        assert_eq!(schedule(&flat, 5), Schedule { low_solves: 2, high_solves: 0 });
        // Staged d = 50 (h_h 2, 25-step stages, r_l 1 block): 100 steps; the stage change at
        // step 25 falls on a buffer boundary, so 20 low solves; one high solve.
        let staged = presets::find("pusht-d50-staged").unwrap().cell(Variant::Hilewm).unwrap();
        let r = staged.low.receding * 5;
        assert_eq!(schedule(&staged, 5), Schedule { low_solves: 100usize.div_ceil(r), high_solves: 1 });
        let mut oracle = presets::find("pusht-d50-staged").unwrap().cell(Variant::Oracle).unwrap();
        assert_eq!(schedule(&oracle, 5).high_solves, 0);
        // A stage change inside a block restarts the buffer: 7-step stages, 5-step blocks,
        // budget 14 -> solves at 0, 5, 7 (stage 2), 12.
        oracle.budget = Some(14);
        oracle.stage_duration = Some(7);
        oracle.low.receding = 1;
        assert_eq!(schedule(&oracle, 5).low_solves, 4);
    }

    #[test]
    fn online_high_replans_every_replan_every_steps() {
        let mut c = presets::find("pusht-d25").unwrap().cell(Variant::Hilewm).unwrap();
        c.budget = Some(20);
        c.low.receding = 2;
        let h = c.high.as_mut().unwrap();
        h.replan_every = 3;
        h.follow_new_subgoal = false;
        // High at 0, 3, ..., 18: 7; low buffer of 10 steps: solves at 0 and 10.
        assert_eq!(schedule(&c, 5), Schedule { low_solves: 2, high_solves: 7 });
        // Following each new subgoal clears the buffer at every high replan: low solves at
        // 0, 3, 6, 9, 12, 15, 18.
        c.high.as_mut().unwrap().follow_new_subgoal = true;
        assert_eq!(schedule(&c, 5), Schedule { low_solves: 7, high_solves: 7 });
    }

    #[test]
    fn cell_flops_is_episodes_times_solves_times_rollouts() {
        let m = ModelConfig::hilewm_pusht();
        let flat = presets::find("pusht-d25-flat-h5-r5").unwrap().cell(Variant::Flat).unwrap();
        let one = (flat.low.cem.samples * flat.low.cem.iterations) as f64 * rollout_flops(&m, flat.low.horizon, Savings::ALL);
        assert_eq!(cell_flops(&flat, &m).unwrap(), flat.episodes as f64 * 2.0 * one);
        let hier = presets::find("pusht-d50").unwrap().cell(Variant::Hilewm).unwrap();
        assert!(cell_flops(&hier, &m).unwrap() > 0.0);
        let err = cell_flops(&hier, &ModelConfig::lewm_pusht()).unwrap_err().to_string();
        assert!(err.contains("needs a Hi-LeWM model"), "{err}");
    }
}
