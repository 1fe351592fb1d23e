//! What a running job tells its front, as values: the front decides how to show them.
use crate::eval::sweep::{Part, SweepRecord};
use std::path::{Path, PathBuf};
use std::time::Duration;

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

    /// What became of the GIF, for people (`size`: the asked --video-size).
    pub fn text(&self, size: usize) -> String {
        let step = |s: &Option<usize>| s.map_or_else(|| "none".to_string(), |s| format!("at step {s}"));
        match self {
            Gif::Kept { path } => format!("{}: kept (already in --out-dir at --video-size {size})", path.display()),
            Gif::Written { path, first_success_step, final_pos_error, frames, recorded } => {
                let same = match (self.as_recorded(), recorded) {
                    (Some(true), _) => "as recorded".to_string(),
                    (_, Some((f, e))) => format!("recorded: first success {}, final pos error {e:.3}; the re-run differs", step(f)),
                    (_, None) => "no record".to_string(),
                };
                format!("{}: first success {}, final pos error {final_pos_error:.3} ({same}), {frames} frames", path.display(), step(first_success_step))
            }
        }
    }
}


/// Seconds between plain progress lines when stderr is not a terminal (0: at every update).
pub const EVERY_ENV: &str = "HILEWM_PROGRESS_SECONDS";

/// The interval of plain progress lines: `value` of [`EVERY_ENV`] in seconds, 30 when unset.
pub fn progress_interval(value: Option<&str>) -> crate::Result<Duration> {
    match value {
        None => Ok(Duration::from_secs(30)),
        Some(v) => match v.trim().parse::<f64>() {
            Ok(s) if s.is_finite() && s >= 0.0 => Ok(Duration::from_secs_f64(s)),
            _ => Err(crate::Error::input(format!("{EVERY_ENV}={v:?}: expected seconds between progress lines (a number >= 0)"))),
        },
    }
}

/// "PREFIX: 40/100 steps (40 %), MSG, 1 min 20 s elapsed, eta 2 min 0 s": progress where no
/// bar can draw (a redirect, a Slurm log).
pub fn plain_line(prefix: &str, pos: u64, len: u64, msg: &str, elapsed: Duration) -> String {
    let pct = (pos * 100).checked_div(len).unwrap_or(0);
    let eta = if pos == 0 { "unknown".to_string() } else { human(elapsed.mul_f64((len.saturating_sub(pos)) as f64 / pos as f64)) };
    format!("{prefix}: {pos}/{len} steps ({pct} %), {msg}, {} elapsed, eta {eta}", human(elapsed))
}

fn human(d: Duration) -> String {
    let s = d.as_secs();
    match s {
        0..60 => format!("{s} s"),
        60..3600 => format!("{} min {} s", s / 60, s % 60),
        _ => format!("{} h {} min", s / 3600, s % 3600 / 60),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plain_line_says_where_a_run_is_and_when_it_ends() {
        let l = plain_line("flat pusht-d25 seed 42", 40, 100, "success 1/10", Duration::from_secs(80));
        assert_eq!(l, "flat pusht-d25 seed 42: 40/100 steps (40 %), success 1/10, 1 min 20 s elapsed, eta 2 min 0 s");
        assert!(plain_line("x", 0, 10, "m", Duration::ZERO).ends_with("eta unknown"));
        assert_eq!(human(Duration::from_secs(7322)), "2 h 2 min");
    }
}
