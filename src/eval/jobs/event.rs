//! What a running job tells its front, as values: the front decides how to show them.
use crate::eval::sweep::{Part, SweepRecord};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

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

/// Where a job's progress stands, for a front that draws it: which stretch of steps runs (a
/// seed, a cell) and how far it is, and, where no bar can draw, when the next plain line is
/// due. It keeps the state only; the front draws (the CLI with a bar, or the lines it hands
/// back as text).
#[derive(Debug)]
pub struct ProgressState {
    /// The interval of plain lines; None where a bar draws.
    every: Option<Duration>,
    prefix: String,
    len: u64,
    /// Episodes of the running cell (the "success k/n" of each step).
    episodes: usize,
    started: Option<Instant>,
    last_line: Option<Instant>,
}

/// What a front draws for one event, as [`ProgressState::see`] reads it.
#[derive(Debug)]
pub enum Shown<'a> {
    /// A new stretch of `len` steps named `prefix` starts.
    Start { prefix: String, len: u64 },
    /// The bar moves to step `pos`, with `msg` (the successes so far).
    Move { pos: u64, msg: String },
    /// A plain progress line is due (no bar draws).
    Line(String),
    /// A note for the user.
    Note(String),
    /// Nothing to draw now (a plain line is not due yet).
    Nothing,
    /// Not a progress event: the front's to show.
    Other(Event<'a>),
}

impl ProgressState {
    /// `every`: the interval of plain lines where no bar draws, None where one does.
    pub fn new(every: Option<Duration>) -> Self {
        ProgressState { every, prefix: String::new(), len: 0, episodes: 0, started: None, last_line: None }
    }

    /// Reads `ev`: `CellStart` starts a stretch named `prefix(index, of, label)`, `Step` moves
    /// it, a `Note` is a note; every other event is handed back.
    pub fn see<'a>(&mut self, ev: Event<'a>, prefix: &dyn Fn(usize, usize, &str) -> String) -> Shown<'a> {
        match ev {
            Event::CellStart { index, of, label, budget, episodes } => {
                let prefix = prefix(index, of, label);
                *self = ProgressState { every: self.every, prefix: prefix.clone(), len: budget as u64, episodes, started: Some(Instant::now()), last_line: None };
                Shown::Start { prefix, len: budget as u64 }
            }
            Event::Step { step, successes, .. } => self.step(step as u64, format!("success {successes}/{}", self.episodes)),
            Event::Note(n) => Shown::Note(n),
            other => Shown::Other(other),
        }
    }

    /// At step `pos` of the stretch: the bar's move, or a plain line once `every` has passed
    /// since the last one (or the start).
    fn step<'a>(&mut self, pos: u64, msg: String) -> Shown<'a> {
        let Some(every) = self.every else { return Shown::Move { pos, msg } };
        let now = Instant::now();
        let started = *self.started.get_or_insert(now);
        if now - self.last_line.unwrap_or(started) < every {
            return Shown::Nothing;
        }
        self.last_line = Some(now);
        Shown::Line(plain_line(&self.prefix, pos, self.len, &msg, now - started))
    }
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

    /// A cell of 4 steps over 2 episodes, then its first step, seen by `p`.
    fn first_step(p: &mut ProgressState) -> String {
        let start = p.see(Event::CellStart { index: 1, of: 3, label: "k", budget: 4, episodes: 2 }, &|i, n, l| format!("[{}/{n}] {l}", i + 1));
        assert!(matches!(start, Shown::Start { ref prefix, len: 4 } if prefix == "[2/3] k"), "{start:?}");
        format!("{:?}", p.see(Event::Step { index: 1, step: 1, budget: 4, successes: 1 }, &|_, _, l| l.into()))
    }

    #[test]
    fn progress_moves_a_bar_or_writes_a_plain_line_when_one_is_due() {
        assert_eq!(first_step(&mut ProgressState::new(None)), r#"Move { pos: 1, msg: "success 1/2" }"#);
        let line = first_step(&mut ProgressState::new(Some(Duration::ZERO)));
        assert!(line.starts_with(r#"Line("[2/3] k: 1/4 steps (25 %), success 1/2, 0 s elapsed"#), "{line}");
        assert_eq!(first_step(&mut ProgressState::new(Some(Duration::from_secs(3600)))), "Nothing");
        let note = ProgressState::new(None).see(Event::Note("n".into()), &|_, _, l| l.into());
        assert!(matches!(note, Shown::Note(ref n) if n == "n"));
    }
}
