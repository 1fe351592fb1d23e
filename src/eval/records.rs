//! What a cell run leaves: one record per episode, the summary of a batch, the outcome the
//! records hold, and the cell's result as a results file keeps it.
use super::batch::BatchTiming;
use super::cell::CellConfig;
use serde::{Deserialize, Serialize};

/// One episode's result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// Position in the cell's start list (also its random-stream id).
    pub episode: usize,
    /// Dataset row of the start state.
    pub start_row: usize,
    pub success: bool,
    /// Env steps taken when the success test first passed.
    pub first_success_step: Option<usize>,
    pub final_pos_error: f64,
    pub final_angle_error: f64,
    /// This episode's share of the batch's planning time (policy plus observation encoding),
    /// seconds: the batch plans all episodes together, so the time is split evenly.
    pub plan_seconds: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CellResult {
    pub config: CellConfig,
    pub records: Vec<EpisodeRecord>,
    pub summary: Summary,
    /// Building the bank and encoding goals / waypoints, before the first env step.
    pub setup_seconds: f64,
}

impl CellResult {
    /// The outcome its episode records hold (what reports show; never the summary's copy).
    pub fn outcome(&self) -> Outcome {
        Outcome::of(&self.records)
    }

    /// Why its summary does not describe its records (episode count, successes), or why a
    /// record contradicts itself (`success` without a first success step, or the reverse):
    /// an edited or corrupted line, which a reader refuses rather than reports.
    pub fn disagreement(&self) -> Option<String> {
        if let Some(r) = self.records.iter().find(|r| r.success != r.first_success_step.is_some()) {
            return Some(format!("episode {} says success = {} but its first success step is {:?}", r.episode, r.success, r.first_success_step));
        }
        let (o, s) = (self.outcome(), &self.summary);
        if s.episodes != o.episodes {
            return Some(format!("its summary says {} episodes, its per-episode records are {}", s.episodes, o.episodes));
        }
        (s.successes != o.successes).then(|| format!("its summary says {} successes, its per-episode records hold {}", s.successes, o.successes))
    }
}

/// The summary of a cell's records.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub episodes: usize,
    pub successes: usize,
    /// Percent.
    pub success_rate: f64,
    /// Mean first-success step over successful episodes.
    pub mean_first_success_step: Option<f64>,
    pub mean_final_pos_error: f64,
    /// Policy time (CEM solves) plus observation encoding, seconds.
    pub plan_seconds: f64,
    pub encode_seconds: f64,
    /// Env stepping and success tests, seconds.
    pub env_seconds: f64,
    pub wall_seconds: f64,
    /// Wall time per env step of the whole batch (all episodes advance together).
    pub wall_seconds_per_step: f64,
    /// Wall time per env step outside planning and encoding (env, rendering, bookkeeping).
    pub overhead_seconds_per_step: f64,
    pub low_solves: usize,
    pub high_solves: usize,
    /// Candidate block steps the low level scored per episode (candidates x horizon over all
    /// solves): model work, x frameskip env steps for the simulator model.
    #[serde(default)]
    pub low_rollout_steps: u64,
    /// Candidate macro steps the high level scored per episode.
    #[serde(default)]
    pub high_rollout_steps: u64,
    /// Env steps the batch ran (summed over parts; 0 in records written before it was kept).
    #[serde(default)]
    pub steps: usize,
    /// Parts the cell ran in (`hilewm sweep --chunk`), absent when it ran as one batch.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub parts: Option<usize>,
}

/// What a cell's episode records say of its outcome: the numbers a report shows, computed
/// from the records themselves (a summary is only their copy, and may have been edited).
#[derive(Clone, Debug, PartialEq)]
pub struct Outcome {
    pub episodes: usize,
    pub successes: usize,
    /// Percent.
    pub success_rate: f64,
    pub mean_first_success_step: Option<f64>,
    pub mean_final_pos_error: f64,
}

impl Outcome {
    pub fn of(records: &[EpisodeRecord]) -> Self {
        let n = records.len();
        // An episode succeeded when its success test passed at some step (`success` is set
        // from the same, and the results reader refuses a record where the two disagree).
        let succ: Vec<usize> = records.iter().filter_map(|r| r.first_success_step).collect();
        Outcome {
            episodes: n,
            successes: succ.len(),
            success_rate: if n == 0 { 0.0 } else { 100.0 * succ.len() as f64 / n as f64 },
            mean_first_success_step: (!succ.is_empty()).then(|| succ.iter().sum::<usize>() as f64 / succ.len() as f64),
            mean_final_pos_error: if n == 0 { 0.0 } else { records.iter().map(|r| r.final_pos_error).sum::<f64>() / n as f64 },
        }
    }
}

pub fn summarize(records: &[EpisodeRecord], timing: &BatchTiming) -> Summary {
    let per_step = |t: f64| if timing.steps == 0 { 0.0 } else { t / timing.steps as f64 };
    let o = Outcome::of(records);
    Summary {
        episodes: o.episodes,
        successes: o.successes,
        success_rate: o.success_rate,
        mean_first_success_step: o.mean_first_success_step,
        mean_final_pos_error: o.mean_final_pos_error,
        plan_seconds: timing.plan_seconds + timing.encode_seconds,
        encode_seconds: timing.encode_seconds,
        env_seconds: timing.env_seconds,
        wall_seconds: timing.wall_seconds,
        wall_seconds_per_step: per_step(timing.wall_seconds),
        overhead_seconds_per_step: per_step((timing.wall_seconds - timing.plan_seconds - timing.encode_seconds).max(0.0)),
        low_solves: timing.counts.low_solves,
        high_solves: timing.counts.high_solves,
        low_rollout_steps: timing.counts.low_rollout_steps,
        high_rollout_steps: timing.counts.high_rollout_steps,
        steps: timing.steps,
        parts: None,
    }
}

/// Mean and sample std (ddof 1; 0 for a single value) of per-seed success rates.
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    if values.is_empty() {
        return (0.0, 0.0);
    }
    let m = values.iter().sum::<f64>() / n;
    let s = if values.len() < 2 { 0.0 } else { (values.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt() };
    (m, s)
}
