//! Progress of a long run: a bar on a terminal; where stderr is not one (a redirect, nohup, a
//! Slurm log) the bar would draw nothing, so a plain line with the elapsed time and an ETA is
//! written every `HILEWM_PROGRESS_SECONDS` seconds (30 by default) instead.
use anyhow::{bail, Result};
use hilewm::eval::jobs::Event;
use indicatif::{ProgressBar, ProgressStyle};
use std::cell::RefCell;
use std::io::IsTerminal;
use std::time::{Duration, Instant};

/// Seconds between plain progress lines when stderr is not a terminal (0: at every update).
pub const EVERY_ENV: &str = "HILEWM_PROGRESS_SECONDS";

pub struct Progress {
    bar: ProgressBar,
    /// The interval of plain lines; None on a terminal (the bar draws).
    every: Option<Duration>,
    state: RefCell<State>,
}

#[derive(Default)]
struct State {
    prefix: String,
    len: u64,
    /// Episodes of the running cell (the "success k/n" of each update).
    episodes: usize,
    started: Option<Instant>,
    last_line: Option<Instant>,
}

impl Progress {
    pub fn new() -> Result<Self> {
        let bar = ProgressBar::new(0);
        bar.set_style(ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} steps, {msg}, eta {eta}").expect("static template"));
        let every = if std::io::stderr().is_terminal() { None } else { Some(interval()?) };
        Ok(Progress { bar, every, state: RefCell::default() })
    }

    /// A new stretch of `len` steps named `prefix` (a seed, a cell).
    pub fn start(&self, prefix: &str, len: u64) {
        self.bar.reset();
        self.bar.set_length(len);
        self.bar.set_prefix(prefix.to_string());
        *self.state.borrow_mut() = State { prefix: prefix.to_string(), len, episodes: 0, started: Some(Instant::now()), last_line: None };
    }

    /// At step `pos` of the stretch, with `msg` (e.g. the successes so far).
    pub fn update(&self, pos: u64, msg: String) {
        let Some(every) = self.every else {
            self.bar.set_position(pos);
            self.bar.set_message(msg);
            return;
        };
        let mut s = self.state.borrow_mut();
        let now = Instant::now();
        let started = *s.started.get_or_insert(now);
        if s.last_line.is_some_and(|t| now - t < every) || (s.last_line.is_none() && now - started < every) {
            return;
        }
        s.last_line = Some(now);
        eprintln!("{}", plain_line(&s.prefix, pos, s.len, &msg, now - started));
    }

    /// A line of output, printed without tearing the bar.
    pub fn println(&self, line: &str) {
        self.bar.suspend(|| println!("{line}"));
    }

    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }

    /// Draws a job's progress: `CellStart` starts a stretch named `prefix(index, of, label)`,
    /// `Step` moves it, a `Note` goes to stderr. Every other event is the command's to show,
    /// and is handed back.
    pub fn show<'a>(&self, ev: Event<'a>, prefix: &dyn Fn(usize, usize, &str) -> String) -> Option<Event<'a>> {
        match ev {
            Event::CellStart { index, of, label, budget, episodes } => {
                self.start(&prefix(index, of, label), budget as u64);
                self.state.borrow_mut().episodes = episodes;
            }
            Event::Step { step, successes, .. } => {
                let n = self.state.borrow().episodes;
                self.update(step as u64, format!("success {successes}/{n}"));
            }
            Event::Note(n) => self.bar.suspend(|| eprintln!("{n}")),
            other => return Some(other),
        }
        None
    }
}

fn interval() -> Result<Duration> {
    match std::env::var(EVERY_ENV) {
        Err(_) => Ok(Duration::from_secs(30)),
        Ok(v) => match v.trim().parse::<f64>() {
            Ok(s) if s.is_finite() && s >= 0.0 => Ok(Duration::from_secs_f64(s)),
            _ => bail!("{EVERY_ENV}={v:?}: expected seconds between progress lines (a number >= 0)"),
        },
    }
}

/// "PREFIX: 40/100 steps (40 %), MSG, 1 min 20 s elapsed, eta 2 min 0 s".
fn plain_line(prefix: &str, pos: u64, len: u64, msg: &str, elapsed: Duration) -> String {
    let pct = if len == 0 { 0 } else { pos * 100 / len };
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
