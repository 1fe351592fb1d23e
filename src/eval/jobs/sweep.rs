//! `hilewm sweep` as a library call: a grid's shard run cell by cell into an append-only
//! results file that a rerun resumes, whole or in parts of at most `chunk` episodes.
use super::inputs::{shipped_models, DataSource, RunInputs};
use super::results::ResultsTarget;
use super::event::Event;
use crate::backend::select::Engine;
use crate::backend::{Precision, WorldModel};
use crate::eval::cell::{CellConfig, Variant};
use crate::eval::inflight::Watch;
use crate::eval::slurm::ShardPlan;
use crate::eval::sweep::{self, check_chunk, Batching, Grid, GridCell, GridOptions, Models, Resume};
use crate::model::load::LoadedWeights;
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// One sweep run (or its plan, [`plan`]).
#[derive(Clone, Debug)]
pub struct SweepRequest {
    /// A built-in grid name (`BUILTIN_GRIDS`) or a TOML grid file.
    pub grid: String,
    /// What changes every cell (episodes, seeds, overrides).
    pub options: GridOptions,
    /// Model file of the hierarchical and oracle cells (and the flat ones without
    /// `flat_weights`); None with `flat_weights` None: the shipped ones.
    pub weights: Option<PathBuf>,
    pub flat_weights: Option<PathBuf>,
    pub data: DataSource,
    /// The results file appended to and resumed from (required to run; optional for a plan).
    pub out: Option<PathBuf>,
    /// Shard `(i, n)`: every n-th cell from the i-th, or the cells `plan` gives shard i.
    pub shard: (usize, usize),
    /// A shard plan (`hilewm slurm`'s plan.json): shards balanced by estimated FLOPs.
    pub plan: Option<PathBuf>,
    /// Run each cell in parts of at most this many episodes, kept as they finish.
    pub chunk: Option<usize>,
    pub engine: Engine,
}

/// The grid options of a sweep's flags (also what `hilewm slurm` plans with, so that its plan
/// names the grid its tasks load).
pub fn grid_options(episodes: Option<usize>, seeds: Vec<u64>, sets: &[String], precision: Precision) -> Result<GridOptions> {
    let mut overrides = CellConfig::parse_sets(sets)?;
    // A reduced precision is recorded in every cell (f32, the default, leaves the cells as
    // they are, so their keys stay those of f32 results).
    if precision != Precision::F32 {
        overrides.insert("precision".into(), toml::Value::String(precision.name().into()));
    }
    Ok(GridOptions { episodes, seeds: (!seeds.is_empty()).then_some(seeds), overrides })
}

/// Opens the given model files on `engine` (the flat cells may run on their own LeWM).
pub fn open_models(engine: &Engine, main: Option<&Path>, flat: Option<&Path>, on: &mut dyn FnMut(Event)) -> Result<Models> {
    let mut open = |p: Option<&Path>| -> Result<Option<Box<dyn WorldModel>>> {
        p.map(|p| engine.open(&LoadedWeights::load(p)?, &mut |n| on(Event::Note(n)))).transpose()
    };
    Ok(Models { main: open(main)?, flat: open(flat)? })
}

/// A cell of a sweep's plan and its state in the results file.
#[derive(Clone, Debug)]
pub struct PlannedCell {
    pub cell: GridCell,
    pub done: bool,
    /// Episodes of an unfinished cell already run in parts.
    pub in_parts: usize,
}

/// What a sweep would run: its grid, its shard's cells and what the results file holds.
#[derive(Clone, Debug)]
pub struct SweepPlan {
    pub grid: Grid,
    pub shard: (usize, usize),
    pub cells: Vec<PlannedCell>,
    /// Bytes of a partial last line (a killed run) a run cuts off.
    pub partial_tail: u64,
}

impl SweepPlan {
    pub fn todo(&self) -> usize {
        self.cells.iter().filter(|c| !c.done).count()
    }

    /// The grid, the shard and how many of its cells are left, in one line.
    pub fn summary(&self) -> String {
        let ((si, sn), g, cells, todo) = (self.shard, &self.grid, self.cells.len(), self.todo());
        format!("grid {} (hash {}): {} cells; shard {si}/{sn}: {cells} cells, {} done, {todo} to run", g.name, g.hash(), g.cells.len(), cells - todo)
    }

    /// The dry run's text: the summary line, then the listing, a line each.
    pub fn text(&self) -> String {
        std::iter::once(self.summary()).chain(self.listing()).map(|l| l + "\n").collect()
    }

    /// The dry run's listing after the summary: a partial last line of the results file, then
    /// a line per cell with its state.
    pub fn listing(&self) -> Vec<String> {
        let mut lines = Vec::new();
        if self.partial_tail > 0 {
            lines.push(format!("the results file ends in a partial line ({} bytes, a killed run): a run cuts it off and reruns its cell", self.partial_tail));
        }
        for c in &self.cells {
            let state = if c.done { "done" } else { "todo" };
            let ran = if c.in_parts > 0 { format!(" ({} of {} episodes in parts)", c.in_parts, c.cell.config.episodes) } else { String::new() };
            lines.push(format!("{state} {} {} {}{ran}", c.cell.key, c.cell.preset, crate::eval::report::describe(&c.cell.config)));
        }
        lines
    }
}

/// Cell `index` of `of` finished, in a line: key, preset, label, success, times, and the run's
/// `elapsed` seconds so far.
pub fn cell_line(index: usize, of: usize, rec: &sweep::SweepRecord, elapsed: f64) -> String {
    let sm = &rec.result.summary;
    format!(
        "[{}/{of}] {} ({}; {}): success {:.1}% ({}/{}), {:.3} s/step, {:.0} s; {elapsed:.0} s elapsed",
        index + 1,
        rec.key,
        rec.preset,
        crate::eval::report::label(&rec.result.config),
        sm.success_rate,
        sm.successes,
        sm.episodes,
        sm.wall_seconds_per_step,
        sm.wall_seconds
    )
}

/// What a sweep run did.
#[derive(Clone, Debug)]
pub struct SweepOutcome {
    /// Cells the run appended (0: every cell of the shard was already in the file).
    pub appended: usize,
    pub out: PathBuf,
}

impl SweepOutcome {
    /// What the run did to its results file, in a line.
    pub fn summary(&self) -> String {
        match self.appended {
            0 => format!("nothing to run: every cell of this shard is in {}", self.out.display()),
            n => format!("{n} cells appended to {}", self.out.display()),
        }
    }
}

/// The built-in grids with what each holds, a line each (`hilewm sweep --list`).
pub fn builtin_grids_text() -> String {
    crate::eval::sweep::BUILTIN_GRIDS.iter().map(|(n, what)| format!("{n}: {what}\n")).collect()
}

impl SweepRequest {
    /// The grid and the shard's cells.
    fn cells(&self) -> Result<(Grid, Vec<GridCell>)> {
        if let Some(chunk) = self.chunk {
            check_chunk(chunk)?;
        }
        let g = sweep::load(&self.grid, &self.options)?;
        let (si, sn) = self.shard;
        let cells = match &self.plan {
            Some(p) => ShardPlan::read(p)?.cells(&g, si, sn, p)?,
            None => g.shard(si, sn)?,
        };
        Ok((g, cells))
    }
}

/// The plan of the request: its cells and their state in `out` (when given); runs nothing.
pub fn plan(req: &SweepRequest) -> Result<SweepPlan> {
    let (grid, cells) = req.cells()?;
    let resume = match &req.out {
        Some(p) => sweep::inspect(p, &grid)?,
        None => Resume::default(),
    };
    plan_of(req, grid, cells, &resume)
}

fn plan_of(req: &SweepRequest, grid: Grid, cells: Vec<GridCell>, resume: &Resume) -> Result<SweepPlan> {
    let parts = match &req.out {
        Some(p) => sweep::read_parts(p)?,
        None => Vec::new(),
    };
    let cells = cells
        .into_iter()
        .map(|cell| {
            let done = resume.done.contains(&cell.key);
            let in_parts = match (done, &req.out) {
                (false, Some(p)) => sweep::covered(&parts, &cell.key, &sweep::parts_path(p))?,
                _ => 0,
            };
            Ok(PlannedCell { cell, done, in_parts })
        })
        .collect::<Result<_>>()?;
    Ok(SweepPlan { grid, shard: req.shard, cells, partial_tail: resume.partial_tail })
}

/// Runs the shard's pending cells, each appended to `out` as it finishes. `plan_ready`
/// receives the plan before any cell runs (what is done, what is left).
pub fn run(req: &SweepRequest, plan_ready: &mut dyn FnMut(&SweepPlan), on: &mut dyn FnMut(Event)) -> Result<SweepOutcome> {
    let (grid, cells) = req.cells()?;
    let out = req.out.clone().ok_or_else(|| Error::input("--out RESULTS.jsonl is required (the file the sweep appends to and resumes from)"))?;
    let (weights, flat_weights) = shipped_models(req.weights.clone(), req.flat_weights.clone());
    let (dataset, bank) = req.data.paths()?;
    let grid_file = Path::new(&req.grid).is_file().then(|| ("grid file", PathBuf::from(&req.grid)));
    let inputs = RunInputs { weights, flat_weights, dataset, bank, others: grid_file.into_iter().collect() };
    // One writer per results file: held until this run ends.
    let target = ResultsTarget::open(&out, "--out", &grid, &inputs)?;
    let todo = sweep::pending(&cells, &target.resume);
    let total = cells.len();
    plan_ready(&plan_of(req, grid.clone(), cells, &target.resume)?);
    // Also ends a whole last record that lacks its newline (kept, never rerun).
    sweep::cut_tail(&out, &target.resume)?;
    if target.resume.partial_tail > 0 {
        on(Event::Note(format!("cut off a partial line ({} bytes, the last a killed run wrote) from {}: its cell reruns", target.resume.partial_tail, out.display())));
    }
    if todo.is_empty() {
        return Ok(SweepOutcome { appended: 0, out });
    }
    let mut models = open_for(req, &inputs, &todo, on)?;
    let data = req.data.load()?;
    let header = target.header(&grid, inputs.identity(&models.backend_kind(), models.precision())?)?;
    sweep::check_all(&todo, &mut models, &data)?;
    let mut parts = sweep::Parts::open(&out, &header, &target.resume.done)?;
    if req.chunk.is_none() && !parts.is_empty() {
        return Err(Error::input(format!(
            "{} holds finished parts of cells (a run with --chunk): resume with --chunk N, or move the file away to rerun those cells whole",
            parts.path().display()
        )));
    }
    let mut app = target.appender(&header)?;
    let n = todo.len();
    let (si, sn) = req.shard;
    let watch = Watch::start(&out, &if sn > 1 { format!("shard {si}/{sn}") } else { String::new() }, total - n, total, req.chunk.is_some())?;
    // The runner's callbacks each report through `on`; a cell is one borrow of it at a time.
    let on = std::cell::RefCell::new(on);
    let mut part_done = |i: usize, p: &sweep::Part| {
        watch.part_finished();
        (*on.borrow_mut())(Event::PartDone { index: i, of: n, part: p, episodes: todo[i].config.episodes });
    };
    let batching = match req.chunk {
        Some(chunk) => Batching::Parts { chunk, parts: &mut parts, part_done: &mut part_done },
        None => Batching::Whole,
    };
    let mut progress = |i: usize, step: usize, budget: usize, successes: usize| {
        watch.step(&todo[i].key, step, budget);
        if step == 1 {
            let c = &todo[i];
            (*on.borrow_mut())(Event::CellStart { index: i, of: n, label: &c.key, budget, episodes: c.config.episodes });
        }
        (*on.borrow_mut())(Event::Step { index: i, step, budget, successes });
    };
    let mut done = |i: usize, rec: &sweep::SweepRecord| {
        watch.finished();
        (*on.borrow_mut())(Event::CellDone { index: i, of: n, record: rec, resumed: false });
    };
    sweep::run_cells(&todo, &mut models, &data, &mut app, batching, &mut progress, &mut done)?;
    Ok(SweepOutcome { appended: n, out })
}

/// The models the pending cells need: the main one unless every pending cell is flat and a
/// flat file is given; the flat one when given and a pending cell is flat.
fn open_for(req: &SweepRequest, inputs: &RunInputs, todo: &[GridCell], on: &mut dyn FnMut(Event)) -> Result<Models> {
    let (weights, flat_weights) = (inputs.weights.as_deref(), inputs.flat_weights.as_deref());
    let needs_main = |c: &&GridCell| c.config.variant != Variant::Flat || flat_weights.is_none();
    let need_main = todo.iter().any(|c| needs_main(&c));
    let need_flat = flat_weights.is_some() && todo.iter().any(|c| c.config.variant == Variant::Flat);
    let models = open_models(&req.engine, weights.filter(|_| need_main), flat_weights.filter(|_| need_flat), on)?;
    if need_main && models.main.is_none() {
        return Err(Error::input(format!("--weights is required: {} pending cells need it", todo.iter().filter(needs_main).count())));
    }
    Ok(models)
}

/// `--shard i/n` as `(i, n)`; None: the whole grid.
pub fn shard_of(flag: Option<&str>) -> Result<(usize, usize)> {
    flag.map_or(Ok((0, 1)), sweep::parse_shard)
}
