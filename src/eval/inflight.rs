//! The cell a running sweep has in flight: a small marker file beside the results file (what
//! `hilewm sweep-status` reads), and a clean stop on SIGTERM / SIGINT / SIGHUP (a closed
//! terminal or ssh session stops a sweep as cleanly as scancel does).
//!
//! A cluster stops a task with SIGTERM (scancel, preemption, the warning before a time limit)
//! and kills it a grace period later. A cell can take far longer than that, so the cell in
//! flight is abandoned: the process exits at once, writing nothing for it (it reruns on
//! resume), unless its record is being appended right then, in which case it exits as soon as
//! the record is on disk. Finished cells are never lost and never written twice.
use crate::outfile::write_atomic;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
use signal_hook::iterator::{Handle, Signals};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// How often the marker is rewritten while a cell runs (and at each cell's first step).
const MARKER_EVERY: Duration = Duration::from_secs(2);

/// Test builds only (debug assertions; a release build never reads it): `HILEWM_TEST_HOLD=N`
/// holds the sweep at the first env step after this process has written N records (cells or
/// parts), with that cell in flight, so a test can signal it there instead of racing a cell
/// that may finish first. The held process writes `OUT.held` (the marker's content) and waits
/// until `OUT.release` exists, a signal ends it, or `HOLD_LIMIT` passes; it does not hold when
/// `OUT.release` is already there (a requeued task runs through).
pub const TEST_HOLD_ENV: &str = "HILEWM_TEST_HOLD";

/// A held sweep goes on after this long, so a test that never releases it cannot hang CI.
const HOLD_LIMIT: Duration = Duration::from_secs(600);

/// `path` with `suffix` appended to its file name.
fn beside(path: &Path, suffix: &str) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(suffix);
    PathBuf::from(s)
}

/// The hold a test asked for with `HILEWM_TEST_HOLD` (None in a release build or when unset).
fn test_hold() -> Result<Option<usize>> {
    if !cfg!(debug_assertions) {
        return Ok(None);
    }
    match std::env::var(TEST_HOLD_ENV) {
        Err(_) => Ok(None),
        Ok(v) => v.parse().map(Some).map_err(|_| Error::input(format!("{TEST_HOLD_ENV}={v:?}: expected a number of records to hold after"))),
    }
}

/// The marker's content.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InFlight {
    pub key: String,
    pub step: usize,
    pub budget: usize,
    pub pid: u32,
    pub host: String,
    /// Seconds since the Unix epoch of the last update.
    pub updated: u64,
}

/// The marker of results file `out`: `out` + `.inflight`.
pub fn marker_path(out: &Path) -> PathBuf {
    beside(out, ".inflight")
}

/// The marker of `out`, if one is there (None also when it cannot be parsed: a marker is
/// advisory and rewritten by the next run).
pub fn read_marker(out: &Path) -> Option<InFlight> {
    let text = std::fs::read_to_string(marker_path(out)).ok()?;
    serde_json::from_str(&text).ok()
}

/// This machine's host name ("" when it cannot be read).
pub fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname").map(|s| s.trim().to_string()).unwrap_or_default()
}

/// Whether the process that wrote `m` still runs: Some only when it ran on this host.
pub fn writer_alive(m: &InFlight) -> Option<bool> {
    (!m.host.is_empty() && m.host == host_name()).then(|| Path::new(&format!("/proc/{}", m.pid)).exists())
}

struct Cell {
    key: String,
    step: usize,
    budget: usize,
}

struct State {
    out: PathBuf,
    marker: PathBuf,
    /// e.g. "shard 1/4" (empty for a whole grid).
    label: String,
    cell: Option<Cell>,
    /// The cell's record is being appended: a signal waits for it.
    writing: bool,
    /// A signal that arrived while writing: exit with this code once the record is down.
    exit_after_write: Option<i32>,
    done: usize,
    total: usize,
    last_marker: Option<Instant>,
    host: String,
    /// Cells run in parts (`--chunk`): an abandoned cell keeps its finished parts.
    in_parts: bool,
    /// Records (cells or parts) this process wrote, and the test hold (`TEST_HOLD_ENV`): hold
    /// once this many are written, unless it held already.
    written: usize,
    hold_after: Option<usize>,
}

impl State {
    fn marker_text(&self) -> Option<String> {
        let c = self.cell.as_ref()?;
        let m = InFlight {
            key: c.key.clone(),
            step: c.step,
            budget: c.budget,
            pid: std::process::id(),
            host: self.host.clone(),
            updated: SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0),
        };
        Some(serde_json::to_string(&m).expect("marker serializes") + "\n")
    }

    fn write_marker(&mut self) {
        let Some(text) = self.marker_text() else { return };
        // Advisory: a marker that cannot be written costs the status display, not the sweep.
        let _ = write_atomic(&self.marker, text.as_bytes());
        self.last_marker = Some(Instant::now());
    }

    /// The test hold's `OUT.held` file, written when the hold starts now (see `TEST_HOLD_ENV`).
    fn start_hold(&mut self) -> Option<PathBuf> {
        let due = self.hold_after.is_some_and(|n| self.written >= n) && !self.writing;
        let release = beside(&self.out, ".release");
        if !due || release.exists() {
            return None;
        }
        self.hold_after = None;
        let held = beside(&self.out, ".held");
        write_atomic(&held, self.marker_text()?.as_bytes()).ok()?;
        Some(release)
    }

    fn remove_marker(&self) {
        let _ = std::fs::remove_file(&self.marker);
    }

    /// Leaves the process with `code`, the cell in flight abandoned. Called with the lock
    /// held, so the sweep cannot start a write meanwhile. The sweep holds the results file's
    /// writer lock, whose drop will not run: its file is removed here, as that drop would.
    fn exit(&self, signal: i32, code: i32) -> ! {
        self.remove_marker();
        if let Ok(lock) = crate::outfile::lock_path(&self.out) {
            let _ = std::fs::remove_file(lock);
        }
        let name = signal_hook::low_level::signal_name(signal).unwrap_or("signal");
        let what = match &self.cell {
            Some(c) if !self.writing && self.in_parts => format!("abandoned cell {} at step {}/{} of a part (its finished parts are kept; it resumes after them)", c.key, c.step, c.budget),
            Some(c) if !self.writing => format!("abandoned cell {} at step {}/{} (it reruns on resume)", c.key, c.step, c.budget),
            _ => "no cell in flight".to_string(),
        };
        let of = if self.label.is_empty() { String::new() } else { format!(" of {}", self.label) };
        eprintln!("hilewm sweep: {name}: {what}; {} of {} cells{of} are in {}; exiting", self.done, self.total, self.out.display());
        std::process::exit(code)
    }
}

/// Watches a running sweep: feed it the sweep's progress; it keeps the marker and handles
/// SIGTERM / SIGINT / SIGHUP (exit code 128 + the signal). Dropping it removes the marker.
pub struct Watch {
    state: Arc<Mutex<State>>,
    handle: Handle,
    thread: Option<std::thread::JoinHandle<()>>,
}

fn lock(s: &Mutex<State>) -> MutexGuard<'_, State> {
    s.lock().unwrap_or_else(|e| e.into_inner())
}

impl Watch {
    /// Starts watching the sweep appending to `out`: `done` of `total` cells of `label`
    /// (e.g. "shard 1/4") are finished; `in_parts` when the cells run in parts.
    pub fn start(out: &Path, label: &str, done: usize, total: usize, in_parts: bool) -> Result<Self> {
        let state = Arc::new(Mutex::new(State {
            out: out.to_path_buf(),
            marker: marker_path(out),
            label: label.to_string(),
            cell: None,
            writing: false,
            exit_after_write: None,
            done,
            total,
            last_marker: None,
            host: host_name(),
            in_parts,
            written: 0,
            hold_after: test_hold()?,
        }));
        let mut signals = Signals::new([SIGTERM, SIGINT, SIGHUP]).map_err(|e| Error::input(format!("cannot install the SIGTERM / SIGINT / SIGHUP handler: {e}")))?;
        let handle = signals.handle();
        let st = state.clone();
        let thread = std::thread::spawn(move || {
            for sig in signals.forever() {
                let mut s = lock(&st);
                if s.writing {
                    s.exit_after_write = Some(128 + sig);
                    eprintln!("hilewm sweep: signal {sig}: a cell's record is being written; exiting once it is on disk");
                    continue;
                }
                s.exit(sig, 128 + sig);
            }
        });
        Ok(Watch { state, handle, thread: Some(thread) })
    }

    /// After every env step of cell `key`; `step == budget` means its record is written next.
    pub fn step(&self, key: &str, step: usize, budget: usize) {
        let mut s = lock(&self.state);
        let new = s.cell.as_ref().is_none_or(|c| c.key != key);
        s.cell = Some(Cell { key: key.to_string(), step, budget });
        s.writing = step >= budget;
        if let (false, Some(code)) = (s.writing, s.exit_after_write) {
            s.exit(code - 128, code);
        }
        if new || s.last_marker.is_none_or(|t| t.elapsed() >= MARKER_EVERY) {
            s.write_marker();
        }
        if let Some(release) = s.start_hold() {
            // Unlocked while held, so the signal thread can end the process.
            drop(s);
            let t = Instant::now();
            while !release.exists() && t.elapsed() < HOLD_LIMIT {
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    }

    /// After a part of the cell in flight is on disk: a signal that came while it was being
    /// written ends the run now.
    pub fn part_finished(&self) {
        let mut s = lock(&self.state);
        s.writing = false;
        s.written += 1;
        if let Some(code) = s.exit_after_write {
            s.exit(code - 128, code);
        }
    }

    /// After a cell's record is on disk.
    pub fn finished(&self) {
        let mut s = lock(&self.state);
        s.cell = None;
        s.writing = false;
        s.done += 1;
        s.written += 1;
        s.remove_marker();
        if let Some(code) = s.exit_after_write {
            s.exit(code - 128, code);
        }
    }
}

impl Drop for Watch {
    fn drop(&mut self) {
        self.handle.close();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        lock(&self.state).remove_marker();
    }
}
