//! Progress of a long run: a bar on a terminal; where stderr is not one (a redirect, nohup, a
//! Slurm log) the bar would draw nothing, so a plain line with the elapsed time and an ETA is
//! written every `HILEWM_PROGRESS_SECONDS` seconds (30 by default) instead. The library's
//! `ProgressState` decides what is due; this draws it.
use anyhow::Result;
use hilewm::eval::jobs::event::{progress_interval, ProgressState, Shown, EVERY_ENV};
use hilewm::eval::jobs::Event;
use indicatif::{ProgressBar, ProgressStyle};
use std::cell::RefCell;
use std::io::IsTerminal;

pub struct Progress {
    bar: ProgressBar,
    state: RefCell<ProgressState>,
}

impl Progress {
    pub fn new() -> Result<Self> {
        let bar = ProgressBar::new(0);
        bar.set_style(ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} steps, {msg}, eta {eta}").expect("static template"));
        let every = if std::io::stderr().is_terminal() { None } else { Some(progress_interval(std::env::var(EVERY_ENV).ok().as_deref())?) };
        Ok(Progress { bar, state: RefCell::new(ProgressState::new(every)) })
    }

    /// A line of output, printed without tearing the bar.
    pub fn println(&self, line: &str) {
        self.bar.suspend(|| println!("{line}"));
    }

    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }

    /// Draws a job's progress (stretches named `prefix(index, of, label)`, see
    /// `ProgressState::see`); every other event is the command's to show, and is handed back.
    pub fn show<'a>(&self, ev: Event<'a>, prefix: &dyn Fn(usize, usize, &str) -> String) -> Option<Event<'a>> {
        let shown = self.state.borrow_mut().see(ev, prefix);
        match shown {
            Shown::Start { prefix, len } => {
                self.bar.reset();
                self.bar.set_length(len);
                self.bar.set_prefix(prefix);
            }
            Shown::Move { pos, msg } => {
                self.bar.set_position(pos);
                self.bar.set_message(msg);
            }
            Shown::Line(l) => eprintln!("{l}"),
            Shown::Note(n) => self.bar.suspend(|| eprintln!("{n}")),
            Shown::Nothing => {}
            Shown::Other(other) => return Some(other),
        }
        None
    }
}
