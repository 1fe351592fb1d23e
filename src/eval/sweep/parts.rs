//! Cells run in parts (`hilewm sweep --chunk N`): a cell's episodes run as batches of at most
//! N, each kept as it finishes in a parts file beside the results file (`OUT.parts`, the
//! results file's layout with its own format name). An interrupted cell therefore resumes
//! from its last finished part, not from its start, which is what lets a cell longer than a
//! machine's lease or a cluster time limit finish. When the last part ends, the merged record is
//! appended to the results file, then the cell's parts are dropped; a run killed between the
//! two finds the cell done and drops them then.
//!
//! Every episode plans with the random streams of its position in the cell, so a part plans
//! its episodes as the whole batch would (up to the last bits of the backend's sums, which
//! depend on the batch size): the merged record is a record of the same cell.
use super::results::{check_record, read_lines, Appender, Header};
use crate::eval::batch::BatchTiming;
use crate::eval::cell::CellConfig;
use crate::eval::records::{summarize, CellResult};
use crate::plan::policy::PlanCounts;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::HashSet;
use std::path::{Path, PathBuf};

pub const PARTS_FORMAT: &str = "hilewm-sweep-parts";

/// Episodes `first..first + result.records.len()` of cell `key`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Part {
    pub key: String,
    pub first: usize,
    pub result: CellResult,
}

impl Part {
    /// The part in a line, as cell `index` of `of` (of `episodes` episodes in all) prints it.
    pub fn line(&self, index: usize, of: usize, episodes: usize) -> String {
        let sm = &self.result.summary;
        format!("[{}/{of}] {}: episodes {}..{} of {episodes}: success {}/{}, {:.0} s", index + 1, self.key, self.first, self.first + sm.episodes, sm.successes, sm.episodes, sm.wall_seconds)
    }

    fn end(&self) -> usize {
        self.first + self.result.records.len()
    }
}

/// The parts file of results file `out`: `out` + `.parts`.
pub fn parts_path(out: &Path) -> PathBuf {
    let mut s = out.as_os_str().to_owned();
    s.push(".parts");
    PathBuf::from(s)
}

/// The parts in the parts file of `out` (none when there is no such file), whatever grid they
/// belong to: for listing (`--dry-run`).
pub fn read_parts(out: &Path) -> Result<Vec<Part>> {
    let path = parts_path(out);
    if !path.exists() {
        return Ok(Vec::new());
    }
    Ok(read_checked(&path)?.items)
}

/// Reads a parts file, refusing a part whose summary disagrees with its episode records.
fn read_checked(path: &Path) -> Result<super::results::Lines<Part>> {
    let f = read_lines::<Part>(path, PARTS_FORMAT, "parts")?;
    for p in &f.items {
        check_record(path, &p.key, &p.result)?;
    }
    Ok(f)
}

/// The episodes of cell `key` that `parts` cover, from the first: an error when they do not
/// follow one another from episode 0.
pub fn covered(parts: &[Part], key: &str, path: &Path) -> Result<usize> {
    let mut end = 0;
    for p in parts.iter().filter(|p| p.key == key) {
        if p.first != end || p.result.records.is_empty() {
            return Err(Error::Format {
                path: path.display().to_string(),
                detail: format!("the parts of cell {key} do not follow one another: a part of episodes {}..{} after episode {end}", p.first, p.end()),
            });
        }
        end = p.end();
    }
    Ok(end)
}

/// A sweep's parts file, open for its run (the caller holds the results file's writer lock,
/// which covers this file too).
pub struct Parts {
    path: PathBuf,
    header: Header,
    parts: Vec<Part>,
    valid_len: u64,
}

impl Parts {
    /// Opens the parts file of results file `out` for a run whose results header is
    /// `results_header`: refuses one written for another grid or by another model, data, build
    /// or backend, and drops the parts of cells `done` (the results file has their records).
    pub fn open(out: &Path, results_header: &Header, done: &HashSet<String>) -> Result<Self> {
        let path = parts_path(out);
        let header = Header { format: PARTS_FORMAT.into(), ..results_header.clone() };
        let (mut parts, valid_len) = if path.exists() {
            let f = read_checked(&path)?;
            match &f.header {
                Some(h) if *h != header => {
                    return Err(Error::Format {
                        path: path.display().to_string(),
                        detail: format!(
                            "parts of another run: they were written for grid '{}' (hash {}) by {}, this run is grid '{}' (hash {}) by {}; \
                             move the file away to start those cells afresh",
                            h.grid,
                            h.grid_hash,
                            serde_json::to_string(&h.identity).expect("identities serialize"),
                            header.grid,
                            header.grid_hash,
                            serde_json::to_string(&header.identity).expect("identities serialize")
                        ),
                    })
                }
                Some(_) => (f.items, f.valid_len),
                // Only a partial header line: a run killed while creating the file.
                None => (Vec::new(), 0),
            }
        } else {
            (Vec::new(), 0)
        };
        let n = parts.len();
        parts.retain(|p| !done.contains(&p.key));
        let mut me = Parts { path, header, parts, valid_len };
        for key in me.parts.iter().map(|p| p.key.clone()).collect::<HashSet<_>>() {
            covered(&me.parts, &key, &me.path)?;
        }
        if me.parts.len() < n {
            me.rewrite()?;
        }
        Ok(me)
    }

    /// Whether no unfinished cell has a part here.
    pub fn is_empty(&self) -> bool {
        self.parts.is_empty()
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The finished parts of cell `key`, in episode order.
    pub fn of(&self, key: &str) -> Vec<Part> {
        self.parts.iter().filter(|p| p.key == key).cloned().collect()
    }

    /// Episodes of cell `key` its finished parts cover.
    pub fn covered(&self, key: &str) -> Result<usize> {
        covered(&self.parts, key, &self.path)
    }

    /// Appends a finished part, fsync'd.
    pub fn append(&mut self, part: Part) -> Result<()> {
        let mut a = Appender::open_at(&self.path, &self.header, self.valid_len)?;
        a.append_item(&part.key, &part)?;
        self.valid_len = std::fs::metadata(&self.path).map_err(|e| Error::io(&self.path, e))?.len();
        self.parts.push(part);
        Ok(())
    }

    /// Drops cell `key`'s parts (its merged record is in the results file).
    pub fn forget(&mut self, key: &str) -> Result<()> {
        let n = self.parts.len();
        self.parts.retain(|p| p.key != key);
        if self.parts.len() < n {
            self.rewrite()?;
        }
        Ok(())
    }

    /// Writes the kept parts whole (atomically), or removes the file when none is left.
    fn rewrite(&mut self) -> Result<()> {
        if self.parts.is_empty() {
            if self.path.exists() {
                std::fs::remove_file(&self.path).map_err(|e| Error::io(&self.path, e))?;
            }
            self.valid_len = 0;
            return Ok(());
        }
        let mut text = serde_json::to_string(&self.header).expect("header serializes");
        text.push('\n');
        for p in &self.parts {
            text.push_str(&serde_json::to_string(p).map_err(|e| Error::input(format!("cannot serialize a part of {}: {e}", p.key)))?);
            text.push('\n');
        }
        crate::outfile::write_atomic(&self.path, text.as_bytes())?;
        self.valid_len = text.len() as u64;
        Ok(())
    }
}

/// The record of cell `cfg` from its parts (covering its episodes in order): the episodes'
/// records joined, times, steps and solves summed, per-episode work averaged over episodes.
pub fn merge(cfg: &CellConfig, parts: &[Part]) -> CellResult {
    if let [one] = parts {
        return one.result.clone();
    }
    let records: Vec<_> = parts.iter().flat_map(|p| p.result.records.iter().cloned()).collect();
    let sum = |f: &dyn Fn(&CellResult) -> f64| parts.iter().map(|p| f(&p.result)).sum::<f64>();
    let episodes = records.len().max(1) as u64;
    // Per-episode means, weighted by each part's episodes, rounded as a part rounds its own.
    let per_episode = |f: &dyn Fn(&CellResult) -> u64| (parts.iter().map(|p| f(&p.result) * p.result.records.len() as u64).sum::<u64>() + episodes / 2) / episodes;
    let timing = BatchTiming {
        steps: parts.iter().map(|p| p.result.summary.steps).sum(),
        plan_seconds: sum(&|r| r.summary.plan_seconds - r.summary.encode_seconds),
        encode_seconds: sum(&|r| r.summary.encode_seconds),
        env_seconds: sum(&|r| r.summary.env_seconds),
        wall_seconds: sum(&|r| r.summary.wall_seconds),
        counts: PlanCounts {
            low_solves: parts.iter().map(|p| p.result.summary.low_solves).sum(),
            high_solves: parts.iter().map(|p| p.result.summary.high_solves).sum(),
            low_rollout_steps: per_episode(&|r| r.summary.low_rollout_steps),
            high_rollout_steps: per_episode(&|r| r.summary.high_rollout_steps),
        },
    };
    let mut summary = summarize(&records, &timing);
    summary.parts = Some(parts.len());
    CellResult { config: cfg.clone(), records, summary, setup_seconds: sum(&|r| r.setup_seconds) }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::cell::Variant;
    use crate::eval::records::EpisodeRecord;
    use crate::eval::presets;

    fn part(cfg: &CellConfig, first: usize, successes: &[bool], steps: usize, low: u64) -> Part {
        let records: Vec<_> = successes
            .iter()
            .enumerate()
            .map(|(i, &s)| EpisodeRecord {
                episode: first + i,
                start_row: 7 * (first + i),
                success: s,
                first_success_step: s.then_some(10 + i),
                final_pos_error: if s { 2.0 } else { 30.0 },
                final_angle_error: 0.1,
                plan_seconds: 1.0,
            })
            .collect();
        let counts = PlanCounts { low_solves: 4, high_solves: 1, low_rollout_steps: low, high_rollout_steps: 0 };
        let timing = BatchTiming { steps, plan_seconds: 3.0, encode_seconds: 1.0, env_seconds: 0.5, wall_seconds: 5.0, counts };
        let summary = summarize(&records, &timing);
        Part { key: "k".into(), first, result: CellResult { config: cfg.clone(), records, summary, setup_seconds: 0.25 } }
    }

    #[test]
    fn merged_parts_sum_their_work_and_average_it_per_episode() {
        let mut cfg = presets::find("pusht-d25").unwrap().cell(Variant::Flat).unwrap();
        cfg.episodes = 5;
        let parts = [part(&cfg, 0, &[true, false], 40, 100), part(&cfg, 2, &[true, true, false], 60, 200)];
        assert_eq!(covered(&parts, "k", Path::new("x")).unwrap(), 5);
        let m = merge(&cfg, &parts);
        let s = &m.summary;
        assert_eq!(m.records.iter().map(|r| r.episode).collect::<Vec<_>>(), vec![0, 1, 2, 3, 4]);
        assert_eq!((s.episodes, s.successes, s.parts, s.steps), (5, 3, Some(2), 100));
        assert!((s.success_rate - 60.0).abs() < 1e-12);
        assert_eq!(s.mean_first_success_step, Some((10.0 + 10.0 + 11.0) / 3.0));
        assert!((s.wall_seconds - 10.0).abs() < 1e-12 && (s.wall_seconds_per_step - 0.1).abs() < 1e-12);
        // plan + encode per part is 4 s; the overhead per step is (10 - 8) / 100.
        assert!((s.plan_seconds - 8.0).abs() < 1e-12 && (s.encode_seconds - 2.0).abs() < 1e-12);
        assert!((s.overhead_seconds_per_step - 0.02).abs() < 1e-12);
        assert_eq!((s.low_solves, s.high_solves), (8, 2));
        // (2 x 100 + 3 x 200) / 5.
        assert_eq!(s.low_rollout_steps, 160);
        assert!((m.setup_seconds - 0.5).abs() < 1e-12);
        // One part is the cell's own record.
        assert_eq!(merge(&cfg, &parts[..1]).summary.parts, None);
    }

    #[test]
    fn parts_with_a_gap_are_refused() {
        let mut cfg = presets::find("pusht-d25").unwrap().cell(Variant::Flat).unwrap();
        cfg.episodes = 5;
        let parts = [part(&cfg, 0, &[true], 10, 1), part(&cfg, 2, &[true], 10, 1)];
        let e = covered(&parts, "k", Path::new("out.jsonl.parts")).unwrap_err().to_string();
        assert!(e.contains("out.jsonl.parts") && e.contains("episodes 2..3 after episode 1"), "{e}");
    }
}
