//! Running a shard: the models of its variants, every cell checked before any runs, then one
//! cell at a time appended to the results file (whole, or in parts).
use super::grid::GridCell;
use super::parts::{merge, Part, Parts};
use super::results::{Appender, Resume, SweepRecord};
use crate::{Error, Result};
use crate::backend::WorldModel;
use crate::eval::cell::Variant;
use crate::eval::records::CellResult;
use crate::eval::run::{check_cell, run_cell, EvalData, Planner, RunSpec};

/// The backends of a sweep: the flat cells may run on their own (LeWM) model.
pub struct Models {
    pub main: Option<Box<dyn WorldModel>>,
    pub flat: Option<Box<dyn WorldModel>>,
}

impl Models {
    /// "cpu" or "gpu": the backend the models run on.
    pub fn backend_kind(&self) -> String {
        self.main.as_ref().or(self.flat.as_ref()).map_or_else(|| "none".into(), |m| m.describe().backend)
    }

    /// The precision the models run in (both open at the same one).
    pub fn precision(&self) -> crate::backend::Precision {
        self.main.as_ref().or(self.flat.as_ref()).map_or(crate::backend::Precision::F32, |m| m.precision())
    }

    pub fn for_variant(&mut self, v: Variant) -> Result<&mut (dyn WorldModel + 'static)> {
        let m = if v == Variant::Flat && self.flat.is_some() { &mut self.flat } else { &mut self.main };
        match m {
            Some(b) => Ok(b.as_mut()),
            None => Err(Error::input(format!("no model for variant {} (give --weights)", v.name()))),
        }
    }
}

/// The cells of `cells` not yet in `resume`, in grid order.
pub fn pending(cells: &[GridCell], resume: &Resume) -> Vec<GridCell> {
    cells.iter().filter(|c| !resume.done.contains(&c.key)).cloned().collect()
}

/// Checks every cell against its model and the dataset before any work starts.
pub fn check_all(cells: &[GridCell], models: &mut Models, data: &EvalData) -> Result<()> {
    for c in cells {
        let wm = models.for_variant(c.config.variant)?;
        check_cell(&c.config, wm, data).map_err(|e| Error::config(format!("cell {} (preset {}): {e}", c.key, c.preset)))?;
    }
    Ok(())
}

/// How a sweep runs its cells: each as one batch, or in parts of at most `chunk` episodes
/// kept in `parts` as they finish, `part_done(cell index, part)` after each is on disk.
pub enum Batching<'a> {
    Whole,
    Parts { chunk: usize, parts: &'a mut Parts, part_done: &'a mut dyn FnMut(usize, &Part) },
}

/// Runs `cells` in order, appending each record as it finishes.
/// `progress(cell index, step, budget, successes)` after every env step (successes of the
/// whole cell so far); `done(index, record)` after each cell.
pub fn run_cells(
    cells: &[GridCell],
    models: &mut Models,
    data: &EvalData,
    out: &mut Appender,
    mut batching: Batching,
    progress: &mut dyn FnMut(usize, usize, usize, usize),
    done: &mut dyn FnMut(usize, &SweepRecord),
) -> Result<()> {
    for (i, c) in cells.iter().enumerate() {
        let wm = models.for_variant(c.config.variant)?;
        let result = match &mut batching {
            Batching::Whole => run_cell(&c.config, Planner::Model(wm), data, &RunSpec::default(), &mut |s, b, k| progress(i, s, b, k))?.0,
            Batching::Parts { chunk, parts, part_done } => run_in_parts(c, wm, data, *chunk, parts, &mut |s, b, k| progress(i, s, b, k), &mut |p| part_done(i, p))?,
        };
        let rec = SweepRecord { key: c.key.clone(), preset: c.preset.clone(), result };
        out.append(&rec)?;
        if let Batching::Parts { parts, .. } = &mut batching {
            parts.forget(&c.key)?;
        }
        done(i, &rec);
    }
    Ok(())
}

/// Refuses a part size of 0 episodes.
pub fn check_chunk(chunk: usize) -> Result<()> {
    if chunk == 0 {
        return Err(Error::input("--chunk 0: a part needs at least one episode"));
    }
    Ok(())
}

/// Runs the parts of cell `c` that `parts` lacks, keeping each as it ends, and merges them.
fn run_in_parts(
    c: &GridCell,
    wm: &mut dyn WorldModel,
    data: &EvalData,
    chunk: usize,
    parts: &mut Parts,
    progress: &mut dyn FnMut(usize, usize, usize),
    part_done: &mut dyn FnMut(&Part),
) -> Result<CellResult> {
    check_chunk(chunk)?;
    if let Some(p) = parts.of(&c.key).iter().find(|p| p.result.config != c.config) {
        return Err(Error::Format {
            path: parts.path().display().to_string(),
            detail: format!("the part of cell {} at episode {} was run with another config than the cell's", c.key, p.first),
        });
    }
    let n = c.config.episodes;
    let mut first = parts.covered(&c.key)?;
    if first > n {
        return Err(Error::Format { path: parts.path().display().to_string(), detail: format!("parts of cell {} cover {first} episodes, the cell has {n}", c.key) });
    }
    let mut before = parts.of(&c.key).iter().flat_map(|p| &p.result.records).filter(|r| r.success).count();
    while first < n {
        let end = (first + chunk).min(n);
        let (result, _) = run_cell(&c.config, Planner::Model(&mut *wm), data, &RunSpec::part(first..end), &mut |s, b, k| progress(s, b, before + k))?;
        before += result.summary.successes;
        let part = Part { key: c.key.clone(), first, result };
        parts.append(part.clone())?;
        part_done(&part);
        first = end;
    }
    Ok(merge(&c.config, &parts.of(&c.key)))
}
