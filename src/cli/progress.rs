//! Progress of a long run: a bar on a terminal; where stderr is not one (a redirect, nohup, a
//! Slurm log) the bar would draw nothing, so a plain line with the elapsed time and an ETA is
//! written every `HILEWM_PROGRESS_SECONDS` seconds (30 by default) instead.
use anyhow::Result;
use hilewm::eval::jobs::event::{plain_line, progress_interval, EVERY_ENV};
use hilewm::eval::jobs::Event;
use indicatif::{ProgressBar, ProgressStyle};
use std::cell::RefCell;
use std::io::IsTerminal;
use std::time::{Duration, Instant};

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
    Ok(progress_interval(std::env::var(EVERY_ENV).ok().as_deref())?)
}
