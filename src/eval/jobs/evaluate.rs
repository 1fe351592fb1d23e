//! `hilewm eval` as a library call: one cell (a preset's variant with overrides) run once per
//! seed, optionally into a results file (a one-row grid: the same header, lock, identity and
//! resume as a sweep's) and recording the executed episodes or the solves' probe plans.
use super::inputs::{weights_for, DataSource, RunInputs};
use super::recording::Recording;
use super::results::ResultsTarget;
use super::event::Event;
use crate::backend::select::Engine;
use crate::backend::{Precision, WorldModel};
use crate::env::pusht::Renderer;
use crate::eval::cell::{CellConfig, Variant};
use crate::eval::records::mean_std;
use crate::eval::presets;
use crate::eval::records::CellResult;
use crate::eval::run::{check_cell, run_cell, EvalData, Planner, Record, Recorded, RunSpec};
use crate::eval::sweep::{cell_key, check_seeds, Grid, GridCell, SweepRecord};
use crate::model::load::LoadedWeights;
use crate::{Error, Result, Within};
use std::path::{Path, PathBuf};

/// Which cell: a preset's variant, then a TOML file of overrides, then `sets`, then the fields
/// below (in that order, so a flag wins over the file).
#[derive(Clone, Debug)]
pub struct CellSpec {
    pub variant: Variant,
    /// A paper configuration, e.g. `pusht-d50` (`presets::names`).
    pub preset: String,
    /// A TOML file of overrides (any cell config field).
    pub config_file: Option<PathBuf>,
    /// `field=value` overrides, e.g. `low.cem.samples=64`.
    pub sets: Vec<String>,
    pub episodes: Option<usize>,
    /// Run the high level staged.
    pub staged: bool,
    /// Plan with PushT's own simulator as the world model (the planner's ceiling).
    pub simulator: bool,
    /// With `simulator`: score its end states by a LeWM's latent distance to the goal.
    pub latent_cost: bool,
    /// A reduced precision is recorded in the cell; f32 leaves it as the config says.
    pub precision: Precision,
}

impl CellSpec {
    /// The resolved, validated cell (its seed the config's).
    pub fn resolve(&self) -> Result<CellConfig> {
        let mut cfg = presets::find(&self.preset)?.cell(self.variant)?;
        if let Some(path) = &self.config_file {
            let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
            let t: toml::Table = toml::from_str(&text).map_err(|e| Error::Format { path: path.display().to_string(), detail: e.to_string() })?;
            cfg = cfg.with_overrides(&t)?;
        }
        cfg = cfg.with_overrides(&CellConfig::parse_sets(&self.sets)?)?;
        cfg.episodes = self.episodes.unwrap_or(cfg.episodes);
        cfg.staged |= self.staged;
        // Before the cell keys are made: the simulator is part of what a cell is.
        cfg.simulator = self.simulator;
        cfg.latent_cost = self.latent_cost;
        if self.precision != Precision::F32 {
            cfg.precision = self.precision;
        }
        cfg.validate()?;
        Ok(cfg)
    }

    /// The paper's success rate of this cell's preset and variant, where it has one.
    pub fn paper(&self) -> Option<f64> {
        presets::find(&self.preset).ok().and_then(|p| p.paper(self.variant))
    }
}

/// Where a run's trajectories are recorded (see [`Record`]).
#[derive(Clone, Debug, Default)]
pub struct Recordings {
    /// The executed episodes, as a dataset file: episode `k * E + i` is episode i of seed k.
    pub episodes: Option<PathBuf>,
    /// Every low-level solve's plan and `probes` of its candidates, simulated, as a dataset.
    pub probes: Option<PathBuf>,
    /// Candidates kept per solve besides its plan, with `probes`.
    pub probes_per_solve: usize,
    /// Pixels per side of the recorded frames (0: states and actions only).
    pub image_size: usize,
}

/// One `eval` run.
#[derive(Clone, Debug)]
pub struct EvalRequest {
    pub cell: CellSpec,
    /// One run of the cell per seed; empty: the config's seed.
    pub seeds: Vec<u64>,
    /// The model file; None: the shipped one of the variant (none with `simulator` alone).
    pub weights: Option<PathBuf>,
    pub data: DataSource,
    /// A results file, created or resumed: seeds already in it are not run again.
    pub out: Option<PathBuf>,
    pub record: Recordings,
    pub engine: Engine,
}

/// One seed's run.
#[derive(Clone, Debug)]
pub struct SeedRun {
    pub key: String,
    pub result: CellResult,
    /// Already in the results file (not run again).
    pub resumed: bool,
}

/// The seeds' runs, in seed order.
#[derive(Clone, Debug)]
pub struct EvalOutcome {
    pub runs: Vec<SeedRun>,
}

impl EvalOutcome {
    /// Mean and sample std of the seeds' success rates (%).
    pub fn success(&self) -> (f64, f64) {
        mean_std(&self.runs.iter().map(|r| r.result.summary.success_rate).collect::<Vec<_>>())
    }

    /// The closing line over every seed (`crate::eval::report::summary`; `random`: the
    /// weights were written by init-random, so no paper number); None without a run.
    pub fn summary(&self, preset: &str, random: bool) -> Option<String> {
        let rates: Vec<f64> = self.runs.iter().map(|r| r.result.summary.success_rate).collect();
        let (k, n) = self.runs.iter().fold((0, 0), |(k, n), r| (k + r.result.summary.successes, n + r.result.summary.episodes));
        self.runs.first().map(|first| crate::eval::report::summary(&first.result.config, preset, random, &rates, k, n))
    }
}

/// One seed's result in a line: its label, preset and seed, success, error and times.
pub fn seed_line(record: &SweepRecord, preset: &str) -> String {
    let (s, sm) = (record.result.config.seed, &record.result.summary);
    format!(
        "{} {preset} seed {s}: success {:.1}% ({}/{}), mean final pos error {:.1}, {:.3} s/step (overhead {:.2} ms/step), plan {:.1} s of {:.1} s, {} rollout steps per episode",
        crate::eval::report::label(&record.result.config),
        sm.success_rate,
        sm.successes,
        sm.episodes,
        sm.mean_final_pos_error,
        sm.wall_seconds_per_step,
        sm.overhead_seconds_per_step * 1e3,
        sm.plan_seconds,
        sm.wall_seconds,
        sm.low_rollout_steps + sm.high_rollout_steps
    )
}

impl EvalRequest {
    /// The line of a finished cell: "already in" first when it was resumed from the results
    /// file, then its [`seed_line`].
    pub fn cell_text(&self, record: &SweepRecord, resumed: bool) -> String {
        let seed = seed_line(record, &self.cell.preset);
        if !resumed {
            return seed;
        }
        let out = self.out.as_ref().map_or(String::new(), |p| p.display().to_string());
        format!("seed {}: already in {out} (delete the file or give another --out to run it again)\n{seed}", record.result.config.seed)
    }

    /// The closing line over every seed of `outcome` ([`EvalOutcome::summary`], with no paper
    /// number when the weights were written by init-random).
    pub fn summary_of(&self, outcome: &EvalOutcome) -> Option<String> {
        let random = self.weights.as_deref().is_some_and(crate::eval::identity::written_by_init_random);
        outcome.summary(&self.cell.preset, random)
    }

    /// The dry run: each resolved cell (one per seed, each with its own seed and key) as
    /// `# cell KEY` and its TOML.
    pub fn dry_run(&self) -> Result<String> {
        let mut t = String::new();
        for c in self.grid()?.cells {
            let toml = toml::to_string(&c.config).map_err(|e| Error::config(format!("cell {}: {e}", c.key)))?;
            t += &format!("# cell {}\n{toml}\n", c.key);
        }
        Ok(t)
    }

    /// The resolved cells, one per seed, each with its seed and key: a one-row grid.
    pub fn grid(&self) -> Result<Grid> {
        let cfg = self.cell.resolve()?;
        let seeds = if self.seeds.is_empty() { vec![cfg.seed] } else { self.seeds.clone() };
        check_seeds(&seeds).within("--seeds")?;
        let cells = seeds
            .iter()
            .map(|&seed| {
                let config = CellConfig { seed, ..cfg.clone() };
                GridCell { key: cell_key(&config), preset: self.cell.preset.clone(), config }
            })
            .collect();
        Ok(Grid { name: format!("eval-{}-{}", self.cell.variant.name(), self.cell.preset), cells })
    }

    /// The model file the run loads: None when it plans with the simulator alone.
    fn model_file(&self) -> Result<Option<PathBuf>> {
        let c = &self.cell;
        if c.simulator && !c.latent_cost && self.weights.is_some() {
            return Err(Error::input("--simulator plans without a model; --weights goes with it only to score end states (--latent-cost)"));
        }
        Ok(match (c.simulator, c.latent_cost) {
            (true, false) => None,
            (true, true) => Some(weights_for(self.weights.clone(), Variant::Flat)?),
            (false, _) => Some(weights_for(self.weights.clone(), c.variant)?),
        })
    }

    /// Checks the recording paths against the inputs, the results file and each other.
    fn check_recordings(&self, inputs: &RunInputs) -> Result<()> {
        let r = &self.record;
        for (path, flag) in [(&r.episodes, "--record-episodes"), (&r.probes, "--record-probes")] {
            if let Some(path) = path {
                inputs.check_output(path).within(flag)?;
                if self.out.as_ref().is_some_and(|o| o == path) {
                    return Err(Error::input(format!("{flag} and --out name the same file {}", path.display())));
                }
            }
        }
        if r.episodes.is_some() && r.episodes == r.probes {
            return Err(Error::input("--record-episodes and --record-probes name the same file"));
        }
        Ok(())
    }
}

/// The models of a run: the planning model (None plans with the simulator) and, with
/// `latent_cost`, the file whose encoder scores the simulator's end states.
struct Models {
    model: Option<Box<dyn WorldModel>>,
    scorer: Option<LoadedWeights>,
}

/// Runs the request: each seed not already in the results file, appended as it finishes.
pub fn run(req: &EvalRequest, on: &mut dyn FnMut(Event)) -> Result<EvalOutcome> {
    let grid = req.grid()?;
    let weights = req.model_file()?;
    let (dataset, bank) = req.data.paths()?;
    let others = req.cell.config_file.iter().map(|c| ("config file", c.clone())).collect();
    let inputs = RunInputs { weights: weights.clone(), flat_weights: None, dataset, bank, others };
    req.check_recordings(&inputs)?;
    let recording = req.record.episodes.is_some() || req.record.probes.is_some();
    let renderer = match (recording, req.record.image_size) {
        (true, n) if n > 0 => Some(Renderer::new(n).within("--record-image-size")?),
        _ => None,
    };
    let target = req.out.as_deref().map(|p| ResultsTarget::open(p, "--out", &grid, &inputs)).transpose()?;
    let data = req.data.load()?;
    let loaded = weights.as_deref().map(LoadedWeights::load).transpose()?;
    let mut planner = Models { model: None, scorer: None };
    match loaded {
        Some(w) if !req.cell.simulator => {
            let model = req.engine.open(&w, &mut |n| on(Event::Note(n)))?;
            for c in &grid.cells {
                check_cell(&c.config, model.as_ref(), &data)?;
            }
            planner.model = Some(model);
        }
        w => planner.scorer = w,
    }
    let mut appender = match &target {
        Some(t) => {
            let (kind, precision) = planner.model.as_ref().map_or_else(|| ("simulator".to_string(), Precision::F32), |b| (b.describe().backend, b.precision()));
            Some(t.appender(&t.header(&grid, inputs.identity(&kind, precision)?)?)?)
        }
        None => None,
    };
    let mut recordings = open_recordings(req, &grid, target.as_ref(), renderer.as_ref())?;
    let source = format!("hilewm eval --variant {} --preset {}, seeds {:?}", req.cell.variant.name(), req.cell.preset, grid.cells.iter().map(|c| c.config.seed).collect::<Vec<_>>());
    let mut runs = Vec::new();
    let of = grid.cells.len();
    for (index, cell) in grid.cells.iter().enumerate() {
        let done = target.as_ref().and_then(|t| t.resume.records.iter().find(|r| r.key == cell.key));
        let (record, resumed) = match done {
            Some(rec) => (rec.clone(), true),
            None => {
                let (result, kept) = run_seed(req, index, of, cell, &mut planner, &data, on)?;
                let record = SweepRecord { key: cell.key.clone(), preset: cell.preset.clone(), result };
                if let Some(a) = appender.as_mut() {
                    a.append(&record)?;
                }
                for (rec, eps) in recordings.iter_mut().zip([&kept.executed, &kept.probes]) {
                    if let Some(rec) = rec {
                        let (episodes, rows) = rec.add(&cell.key, eps, renderer.as_ref(), &source)?;
                        on(Event::Recorded { path: rec.path(), what: rec.what(), episodes, rows });
                    }
                }
                (record, false)
            }
        };
        on(Event::CellDone { index, of, record: &record, resumed });
        runs.push(SeedRun { key: record.key, result: record.result, resumed });
    }
    Ok(EvalOutcome { runs })
}

/// The recordings the request asks for; each is written as each seed finishes, and a rerun
/// resumes the ones the results file already holds.
fn open_recordings(req: &EvalRequest, grid: &Grid, target: Option<&ResultsTarget>, renderer: Option<&Renderer>) -> Result<Vec<Option<Recording>>> {
    let done: Vec<String> = target.map_or(Vec::new(), |t| grid.cells.iter().filter(|c| t.is_done(&c.key)).map(|c| c.key.clone()).collect());
    let out_name = req.out.as_deref().map_or(String::new(), |p: &Path| p.display().to_string());
    let r = &req.record;
    let whats = [(&r.episodes, "executed episodes".to_string()), (&r.probes, format!("probe plans ({} per solve besides its plan)", r.probes_per_solve))];
    whats.into_iter().map(|(path, what)| path.as_ref().map(|p| Recording::open(p, what, &done, renderer, &out_name)).transpose()).collect()
}

/// Runs one seed's cell on the planner.
fn run_seed(req: &EvalRequest, index: usize, of: usize, cell: &GridCell, planner: &mut Models, data: &EvalData, on: &mut dyn FnMut(Event)) -> Result<(CellResult, Recorded)> {
    let c = &cell.config;
    let label = format!("{} {} seed {}", req.cell.variant.name(), req.cell.preset, c.seed);
    on(Event::CellStart { index, of, label: &label, budget: c.budget(), episodes: c.episodes });
    let record = Record { executed: req.record.episodes.is_some(), probes: if req.record.probes.is_some() { req.record.probes_per_solve } else { 0 } };
    // The simulator's scoring model is opened afresh for each seed: the run consumes it.
    let encoder = match planner.model {
        Some(_) => None,
        None => planner.scorer.as_ref().map(|w| req.engine.open(w, &mut |n| on(Event::Note(n)))).transpose()?,
    };
    let mut tick = |step: usize, budget: usize, successes: usize| on(Event::Step { index, step, budget, successes });
    let planner = match planner.model.as_mut() {
        Some(model) => Planner::Model(model.as_mut()),
        None => Planner::Simulator { scorer: encoder },
    };
    run_cell(c, planner, data, &RunSpec::recording(record), &mut tick)
}
