//! What a running job tells its front, as values: the front decides how to show them.
use crate::eval::sweep::{Part, SweepRecord};
use std::path::{Path, PathBuf};

/// What a running job reports to its front.
#[derive(Debug)]
pub enum Event<'a> {
    /// A message for the user: a capped thread count, `auto`'s fallback to the CPU, a partial
    /// line cut off a results file.
    Note(String),
    /// Cell `index` of `of` (in the job's run order) starts; `label` names it for a person.
    CellStart { index: usize, of: usize, label: &'a str, budget: usize, episodes: usize },
    /// After env step `step` of `budget` of cell `index`, `successes` of its episodes solved.
    Step { index: usize, step: usize, budget: usize, successes: usize },
    /// A part (of at most `--chunk` episodes) of cell `index` is on disk.
    PartDone { index: usize, of: usize, part: &'a Part, episodes: usize },
    /// Cell `index` of `of` is finished; `resumed` when it was already in the results file.
    CellDone { index: usize, of: usize, record: &'a SweepRecord, resumed: bool },
    /// A recording file was rewritten and now holds `episodes` episodes of `rows` rows.
    Recorded { path: &'a Path, what: &'a str, episodes: usize, rows: usize },
    /// The backend a benchmark runs on is open.
    Opened { backend: &'a str, device: &'a str, precision: crate::backend::Precision },
    /// A benchmark figure is measured.
    Figure(&'a crate::eval::bench::Figure),
    /// A report's GIF is in its folder (kept, or re-run and written).
    Gif(&'a Gif),
}

/// A callback that drops every event (a caller that wants only the result).
pub fn ignore(_: Event) {}

/// A GIF of the report.
#[derive(Clone, Debug, PartialEq)]
pub enum Gif {
    /// Already in the folder at the asked size; not re-run.
    Kept { path: PathBuf },
    /// Re-run and written.
    Written { path: PathBuf, first_success_step: Option<usize>, final_pos_error: f64, frames: usize, recorded: Option<(Option<usize>, f64)> },
}

impl Gif {
    /// Whether a written GIF's episode ended as its record says.
    pub fn as_recorded(&self) -> Option<bool> {
        match self {
            Gif::Written { first_success_step: f, final_pos_error: e, recorded: Some((rf, re)), .. } => Some(f == rf && (re - e).abs() <= 1e-6 * re.abs().max(1.0)),
            _ => None,
        }
    }
}

