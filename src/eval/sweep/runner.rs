//! Running a shard: the models of its variants, every cell checked before any runs, then one
//! cell at a time appended to the results file.
use super::grid::GridCell;
use super::results::{Appender, Resume, SweepRecord};
use crate::{Error, Result};
use crate::backend::WorldModel;
use crate::eval::cell::Variant;
use crate::eval::run::{check_cell, run_cell, EvalData};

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

/// Runs `cells` in order, appending each record as it finishes.
/// `progress(cell index, step, budget, successes)` after every env step; `done(index, record)`
/// after each cell.
pub fn run_cells(
    cells: &[GridCell],
    models: &mut Models,
    data: &EvalData,
    out: &mut Appender,
    progress: &mut dyn FnMut(usize, usize, usize, usize),
    done: &mut dyn FnMut(usize, &SweepRecord),
) -> Result<()> {
    for (i, c) in cells.iter().enumerate() {
        let wm = models.for_variant(c.config.variant)?;
        let result = run_cell(&c.config, wm, data, &mut |s, b, k| progress(i, s, b, k))?;
        let rec = SweepRecord { key: c.key.clone(), preset: c.preset.clone(), result };
        out.append(&rec)?;
        done(i, &rec);
    }
    Ok(())
}
