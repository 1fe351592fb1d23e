//! Runs one cell on PushT: sample the episodes, encode goals (and oracle waypoints), build the
//! bank and the policy, run the batch, and collect records. One entry, [`run_cell`], with a
//! [`Planner`] (a model or the simulator) and a [`RunSpec`] (which episodes, what to record).
use super::batch::{run_batch_with, Observe, RunOptions};
use super::cell::{CellConfig, Variant};
use super::records::{summarize, CellResult, EpisodeRecord};
use super::pusht::{DatasetActions, PushtBatch};
use super::simulator::{latents, SimulatorModel};
use crate::backend::WorldModel;
use crate::data::{sample_eval_episodes, Dataset, EvalEpisode};
use crate::env::pusht::expert::Episode;
use crate::env::pusht::{Renderer, Snapshot, State};
use crate::model::config::ActionStats;
use crate::plan::config::SolverConfig;
use crate::plan::empirical::{build_bank, BankSpec, MacroBank};
use crate::plan::policy::{Episodes, Flat, HighLevel, LowLevel, Online, Policy, Staged, Targets};
use crate::plan::rng::{stream, Purpose};
use crate::{Error, Result};
use std::sync::Arc;

/// What a cell reads: the trajectories its episodes come from (starts, goals, oracle
/// waypoints) and those its empirical macro bank is built from. Held-out evaluation draws
/// episodes from trajectories never trained on and the bank from the training split, as the
/// bank stands for "macro-actions seen in training".
#[derive(Clone, Debug)]
pub struct EvalData {
    pub episodes: Dataset,
    bank: Option<Dataset>,
}

impl EvalData {
    /// Episodes and bank from one dataset.
    pub fn new(episodes: Dataset) -> Self {
        EvalData { episodes, bank: None }
    }

    pub fn with_bank(self, bank: Dataset) -> Self {
        EvalData { bank: Some(bank), ..self }
    }

    pub fn bank(&self) -> &Dataset {
        self.bank.as_ref().unwrap_or(&self.episodes)
    }
}

/// Checks the cell against the model and the data before any work starts.
pub fn check_cell(cfg: &CellConfig, wm: &dyn WorldModel, data: &EvalData) -> Result<Vec<EvalEpisode>> {
    check_planner(cfg, wm, data)?;
    let eps = sample_eval_episodes(&data.episodes, cfg.offset, cfg.episodes, cfg.seed, cfg.legacy_offset)?;
    super::memory::check_cell(cfg, wm)?;
    Ok(eps)
}

/// The checks of [`check_cell`] that need no episodes: the config, the model's precision and
/// levels, the bank's span (for a front that runs the cell's policy on its own envs).
pub fn check_planner(cfg: &CellConfig, wm: &dyn WorldModel, data: &EvalData) -> Result<()> {
    cfg.validate()?;
    if cfg.precision != wm.precision() {
        return Err(Error::config(format!(
            "the cell asks for precision {} but the backend runs {}: pass --precision {}",
            cfg.precision,
            wm.precision(),
            cfg.precision
        )));
    }
    if cfg.variant.needs_high_level() && wm.config().high.is_none() {
        return Err(Error::input(format!(
            "variant {} needs high-level weights (p_hi and g): the model file holds a LeWM only; load a Hi-LeWM file",
            cfg.variant.name()
        )));
    }
    if let (Some(h), Variant::HilewmC) = (&cfg.high, cfg.variant) {
        if let SolverConfig::Empirical(e) = &h.solver {
            let span = h.horizon * e.chunk_len * wm.config().frameskip;
            if data.bank().span_starts(span).is_empty() {
                return Err(Error::config(format!("h_h {} x chunk_len {} x frameskip: a {span}-step bank span is longer than every episode of the bank's dataset", h.horizon, e.chunk_len)));
            }
        }
    }
    Ok(())
}

pub fn dataset_stats(ds: &Dataset) -> Result<ActionStats> {
    let s = ds.action_stats()?;
    if s.std.iter().any(|v| v.is_nan() || *v <= 0.0) {
        return Err(Error::input("dataset actions have zero spread in some dimension: cannot z-score"));
    }
    Ok(ActionStats { mean: s.mean.to_vec(), std: s.std.to_vec() })
}

/// The statistics the model was trained with when its file carries them (an evaluation
/// split's own statistics differ slightly), else the dataset's.
pub fn action_stats(wm: &dyn WorldModel, ds: &Dataset) -> Result<ActionStats> {
    match &wm.config().action_stats {
        Some(s) => Ok(s.clone()),
        None => dataset_stats(ds),
    }
}

/// Builds the cell's policy; `bank` only for hilewm-c.
fn policy(cfg: &CellConfig, wm: &dyn WorldModel, stats: ActionStats, bank: Option<Arc<MacroBank>>) -> Result<Box<dyn Policy>> {
    let low = LowLevel::new(wm, cfg.low.clone(), stats, cfg.seed)?;
    let high = || -> Result<HighLevel> {
        let h = cfg.high.clone().ok_or_else(|| Error::config("missing [high] config"))?;
        HighLevel::new(wm, h, bank.clone(), cfg.seed)
    };
    Ok(match (cfg.variant, cfg.staged) {
        (Variant::Flat, _) => Box::new(Flat::new(low)),
        (Variant::Oracle, _) => Box::new(Staged::new(Targets::Oracle, low, cfg.stage_duration())?),
        (_, true) => Box::new(Staged::new(Targets::Planned(high()?), low, cfg.stage_duration())?),
        (_, false) => Box::new(Online::new(high()?, low)),
    })
}

/// The policy and episode batch of `eps` (some or all of the cell's episodes; `ids` their
/// positions in the cell's start list, which key their random streams): the bank for
/// hilewm-c, goal latents, oracle waypoints.
pub fn prepare(cfg: &CellConfig, wm: &mut dyn WorldModel, data: &EvalData, eps: &[EvalEpisode], ids: Vec<u64>) -> Result<(Box<dyn Policy>, Episodes)> {
    let ds = &data.episodes;
    let policy = cell_policy(cfg, wm, data)?;
    let renderer = Renderer::new(wm.config().encoder.image_size())?;
    let goals: Vec<_> = eps.iter().map(|e| e.goal).collect();
    let goal_z = wm.encode(&PushtBatch::render(&renderer, &goals))?;
    let mut episodes = Episodes::new(goal_z, ids)?;
    if cfg.variant == Variant::Oracle {
        let w = oracle_states(cfg, ds, eps).iter().map(|states| wm.encode(&PushtBatch::render(&renderer, states))).collect::<Result<_>>()?;
        episodes.waypoints = Some(w);
    }
    Ok((policy, episodes))
}

/// The cell's policy, with the action statistics and (hilewm-c) macro bank `eval` gives it:
/// also for a front that runs it on its own envs (the Python `Planner`).
pub fn cell_policy(cfg: &CellConfig, wm: &mut dyn WorldModel, data: &EvalData) -> Result<Box<dyn Policy>> {
    let stats = action_stats(wm, &data.episodes)?;
    let bank = cell_bank(cfg, wm, data, &stats)?;
    policy(cfg, wm, stats, bank)
}

/// The empirical macro bank of a hilewm-c cell (None for the other variants), drawn from the
/// bank's trajectories with the cell's seed: also for a front's own empirical-macro solver.
pub fn cell_bank(cfg: &CellConfig, wm: &mut dyn WorldModel, data: &EvalData, stats: &ActionStats) -> Result<Option<Arc<MacroBank>>> {
    let Some(h) = &cfg.high else { return Ok(None) };
    let Some((entries, chunk_len)) = h.solver.macro_bank() else { return Ok(None) };
    if matches!(h.solver, SolverConfig::Empirical(_)) && cfg.variant != Variant::HilewmC {
        return Ok(None);
    }
    let spec = BankSpec { entries, stages: h.horizon, chunk_len, frameskip: wm.config().frameskip };
    let mut rng = stream(cfg.seed, Purpose::Bank, 0);
    Ok(Some(Arc::new(build_bank(wm, &DatasetActions(data.bank()), spec, stats, &mut rng)?)))
}

/// The oracle's stage targets as dataset states, one list per stage: stage k's target is the
/// state k stage durations after the start along the episode's own trajectory, capped at the
/// goal (so the last stage of a schedule that spans d aims at the goal itself).
pub fn oracle_states(cfg: &CellConfig, ds: &Dataset, eps: &[EvalEpisode]) -> Vec<Vec<State>> {
    let dur = cfg.stage_duration();
    (1..=cfg.stages()).map(|k| eps.iter().map(|e| ds.state((e.row + k * dur).min(e.goal_row))).collect()).collect()
}

/// What plans a cell: a learned model, or PushT's own simulator (the planner's ceiling: the
/// latents are the true states, goals and oracle waypoints included, and actions are z-scored
/// with the episodes' dataset statistics), its end states scored by `scorer`'s latent distance
/// when the cell has `latent_cost`. The simulator has no p_hi: flat or oracle only (the
/// oracle's waypoints are the dataset's states, `oracle_states`).
pub enum Planner<'a> {
    Model(&'a mut dyn WorldModel),
    Simulator { scorer: Option<Box<dyn WorldModel>> },
}

/// How a cell runs: which of its episodes, and what it records besides its results.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RunSpec {
    /// Positions in the cell's start list; None: all of them. A part of a cell (`sweep
    /// --chunk`) plans each episode with the random streams of its position, so as in the
    /// whole cell's batch (the backend's sums may differ in the last bits with the batch
    /// size); its record's `episode` is its position.
    pub episodes: Option<std::ops::Range<usize>>,
    pub record: Record,
}

impl RunSpec {
    /// Episodes `range` of the cell, recording nothing.
    pub fn part(range: std::ops::Range<usize>) -> Self {
        RunSpec { episodes: Some(range), record: Record::default() }
    }

    /// The whole cell, recording what `record` asks for.
    pub fn recording(record: Record) -> Self {
        RunSpec { episodes: None, record }
    }

    /// The episodes of `all` (the cell's start list) this run takes, with their positions.
    fn pick(&self, all: &[EvalEpisode]) -> Result<(Vec<EvalEpisode>, Vec<u64>)> {
        let range = self.episodes.clone().unwrap_or(0..all.len());
        if range.is_empty() || range.end > all.len() {
            return Err(Error::input(format!("episodes {}..{} of a cell of {} episodes", range.start, range.end, all.len())));
        }
        Ok((all[range.clone()].to_vec(), range.map(|i| i as u64).collect()))
    }
}

/// What a run keeps besides its results.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Record {
    /// The episodes' executed trajectories (states from the start, the actions the planner
    /// sent), in episode order.
    pub executed: bool,
    /// Per low-level solve and env still planning, the trajectories of its plan and of this
    /// many of its candidates (see `plan::policy::Probes`), simulated from the state it
    /// planned from (0: none).
    pub probes: usize,
}

/// The trajectories a run kept (see [`Record`]).
#[derive(Clone, Debug, Default)]
pub struct Recorded {
    pub executed: Vec<Episode>,
    pub probes: Vec<Episode>,
}

/// Runs the cell's episodes that `spec` names on `planner` as one batch, and the trajectories
/// it asks for. `progress(step, budget, successes)` after every env step.
pub fn run_cell(cfg: &CellConfig, planner: Planner, data: &EvalData, spec: &RunSpec, progress: &mut dyn FnMut(usize, usize, usize)) -> Result<(CellResult, Recorded)> {
    match planner {
        Planner::Model(wm) => on_model(cfg, wm, data, spec, progress),
        Planner::Simulator { scorer } => on_simulator(cfg, scorer, data, spec, progress),
    }
}

fn on_model(cfg: &CellConfig, wm: &mut dyn WorldModel, data: &EvalData, spec: &RunSpec, progress: &mut dyn FnMut(usize, usize, usize)) -> Result<(CellResult, Recorded)> {
    let setup = std::time::Instant::now();
    if cfg.simulator {
        return Err(Error::config("this cell plans with the simulator model (simulator = true): run it on Planner::Simulator (hilewm eval --simulator)"));
    }
    let (eps, ids) = spec.pick(&check_cell(cfg, wm, data)?)?;
    let (policy, episodes) = prepare(cfg, wm, data, &eps, ids)?;
    execute(cfg, wm, Prepared { policy, episodes, eps, observe: Observe::Frames, setup, record: spec.record }, progress)
}

fn on_simulator(cfg: &CellConfig, scorer: Option<Box<dyn WorldModel>>, data: &EvalData, spec: &RunSpec, progress: &mut dyn FnMut(usize, usize, usize)) -> Result<(CellResult, Recorded)> {
    let setup = std::time::Instant::now();
    let cfg = &CellConfig { simulator: true, ..cfg.clone() };
    if cfg.variant.needs_high_level() {
        return Err(Error::config(format!(
            "the simulator model has no high level (no p_hi, no macro encoder): variant {} cannot run on it; use flat, or oracle for staged execution toward the dataset's own states",
            cfg.variant.name()
        )));
    }
    let ds = &data.episodes;
    let stats = dataset_stats(ds)?;
    let mut sim = SimulatorModel::new(stats.clone())?;
    sim = match (cfg.latent_cost, scorer) {
        (true, Some(e)) => sim.with_latent_cost(e)?,
        (false, None) => sim,
        (true, None) => return Err(Error::config("this cell scores the simulator with a model's latent cost (latent_cost = true): give the model (hilewm eval --simulator --latent-cost --weights W)")),
        (false, Some(_)) => return Err(Error::config("a model was given to score the simulator, but the cell has latent_cost = false")),
    };
    let (eps, ids) = spec.pick(&check_cell(cfg, &sim, data)?)?;
    // Targets are states at rest: a dataset row records no carried block motion.
    let at_rest = |states: &[State]| latents(states.iter().map(|&state| Snapshot { state, carried: [0.0; 3] }));
    let mut episodes = Episodes::new(at_rest(&eps.iter().map(|e| e.goal).collect::<Vec<_>>())?, ids)?;
    if cfg.variant == Variant::Oracle {
        episodes.waypoints = Some(oracle_states(cfg, ds, &eps).iter().map(|s| at_rest(s)).collect::<Result<_>>()?);
    }
    let pol = policy(cfg, &sim, stats, None)?;
    execute(cfg, &mut sim, Prepared { policy: pol, episodes, eps, observe: Observe::States, setup, record: spec.record }, progress)
}

/// A cell ready to run: its policy, episodes and goals, how the policy observes, and when its
/// setup began (the setup time is part of the record).
struct Prepared {
    policy: Box<dyn Policy>,
    episodes: Episodes,
    eps: Vec<EvalEpisode>,
    observe: Observe,
    setup: std::time::Instant,
    record: Record,
}

/// Runs a prepared cell and collects its records.
fn execute(cfg: &CellConfig, wm: &mut dyn WorldModel, p: Prepared, progress: &mut dyn FnMut(usize, usize, usize)) -> Result<(CellResult, Recorded)> {
    let Prepared { mut policy, episodes, eps, observe, setup, record } = p;
    let mut env = PushtBatch::new(&eps, wm.config().encoder.image_size())?;
    if record.executed {
        env.record();
    }
    if record.probes > 0 {
        policy.low().set_probes(record.probes);
        env.keep_probes();
    }
    let budget = cfg.budget();
    let setup_seconds = setup.elapsed().as_secs_f64();
    let opts = RunOptions { observe, retire_solved: cfg.retire_solved };
    let (res, timing) = run_batch_with(wm, policy.as_mut(), &mut env, &episodes, budget, opts, &mut |s, k| progress(s, budget, k))?;
    let share = (timing.plan_seconds + timing.encode_seconds) / eps.len() as f64;
    let records: Vec<EpisodeRecord> = res
        .into_iter()
        .zip(&eps)
        .zip(&episodes.ids)
        .map(|((o, ep), &id)| EpisodeRecord {
            episode: id as usize,
            start_row: ep.row,
            success: o.first_success_step.is_some(),
            first_success_step: o.first_success_step,
            final_pos_error: o.last.pos_error,
            final_angle_error: o.last.angle_error,
            plan_seconds: share,
        })
        .collect();
    let summary = summarize(&records, &timing);
    let kept = Recorded { executed: env.take_recorded(), probes: env.take_probed() };
    Ok((CellResult { config: cfg.clone(), records, summary, setup_seconds }, kept))
}
