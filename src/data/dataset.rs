//! The in-memory dataset, its validation and the queries planners need.
use crate::env::pusht::expert::Episode;
use crate::env::pusht::State;
use crate::{Error, Result};

/// Frames stored with a dataset: `[N, size, size, 3]` RGB.
#[derive(Clone, Debug, PartialEq)]
pub struct Frames {
    pub size: usize,
    pub data: Vec<u8>,
}

/// Episodes of (state, action) rows. Rows of one episode are contiguous and in step order.
/// Equality compares floats bit for bit (so the NaN action markers compare equal).
#[derive(Clone, Debug, Default)]
pub struct Dataset {
    /// `[N, 7]` PushT states (see `env::pusht::State`).
    pub states: Vec<f32>,
    /// `[N, 2]` actions in env units; NaN on each episode's last row.
    pub actions: Vec<f32>,
    pub episode_idx: Vec<usize>,
    pub step_idx: Vec<usize>,
    /// Per episode (indexed by position in this dataset): row count and first row.
    pub ep_len: Vec<usize>,
    pub ep_offset: Vec<usize>,
    pub frames: Option<Frames>,
}

/// Per-dimension action mean and population std over non-NaN rows.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ActionStats {
    pub mean: [f32; 2],
    pub std: [f32; 2],
}

impl PartialEq for Dataset {
    fn eq(&self, o: &Self) -> bool {
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        bits(&self.states) == bits(&o.states)
            && bits(&self.actions) == bits(&o.actions)
            && self.episode_idx == o.episode_idx
            && self.step_idx == o.step_idx
            && self.ep_len == o.ep_len
            && self.ep_offset == o.ep_offset
            && self.frames == o.frames
    }
}

impl Dataset {
    pub fn rows(&self) -> usize {
        self.step_idx.len()
    }

    pub fn episodes(&self) -> usize {
        self.ep_len.len()
    }

    /// Appends one episode (states `T+1`, actions `T`); `episode` is its global index.
    pub fn push_episode(&mut self, episode: usize, ep: &Episode) {
        let offset = self.rows();
        let len = ep.states.len();
        for (t, s) in ep.states.iter().enumerate() {
            self.states.extend_from_slice(&s.to_f32());
            let a = ep.actions.get(t).copied().unwrap_or([f32::NAN; 2]);
            self.actions.extend_from_slice(&a);
            self.episode_idx.push(episode);
            self.step_idx.push(t);
        }
        self.ep_len.push(len);
        self.ep_offset.push(offset);
    }

    /// Appends another dataset's episodes (frames must agree: both or neither, same size).
    pub fn append(&mut self, other: Dataset) -> Result<()> {
        let base = self.rows();
        if base == 0 && self.frames.is_none() {
            self.frames = other.frames.as_ref().map(|f| Frames { size: f.size, data: Vec::new() });
        }
        match (&mut self.frames, other.frames) {
            (Some(a), Some(b)) if a.size == b.size => a.data.extend_from_slice(&b.data),
            (None, None) => {}
            (a, b) => {
                let (sa, sb) = (a.as_ref().map(|f| f.size), b.as_ref().map(|f| f.size));
                return Err(Error::input(format!("cannot join datasets with frames {sa:?} and {sb:?}")));
            }
        }
        self.states.extend_from_slice(&other.states);
        self.actions.extend_from_slice(&other.actions);
        self.episode_idx.extend_from_slice(&other.episode_idx);
        self.step_idx.extend_from_slice(&other.step_idx);
        self.ep_len.extend_from_slice(&other.ep_len);
        self.ep_offset.extend(other.ep_offset.iter().map(|o| o + base));
        Ok(())
    }

    /// Checks every invariant; `what` names the dataset in the error.
    pub fn validate(&self, what: &str) -> Result<()> {
        let bad = |detail: String| Err(Error::Data { path: what.to_string(), detail });
        let n = self.rows();
        if self.states.len() != n * 7 || self.actions.len() != n * 2 || self.episode_idx.len() != n {
            return bad(format!(
                "column lengths disagree: {} rows of step_idx, {} state values (want {}), {} action values (want {}), {} episode_idx",
                n, self.states.len(), n * 7, self.actions.len(), n * 2, self.episode_idx.len()
            ));
        }
        if self.ep_len.len() != self.ep_offset.len() {
            return bad(format!("ep_len has {} entries but ep_offset {}", self.ep_len.len(), self.ep_offset.len()));
        }
        let mut next = 0;
        for (e, (&len, &off)) in self.ep_len.iter().zip(&self.ep_offset).enumerate() {
            if off != next || len == 0 {
                return bad(format!("episode {e}: offset {off}, length {len} (expected offset {next}, length > 0)"));
            }
            let ep = self.episode_idx[off];
            for t in 0..len {
                let r = off + t;
                if r >= n || self.step_idx[r] != t || self.episode_idx[r] != ep {
                    return bad(format!("episode {e}: row {r} is not step {t} of episode {ep}"));
                }
            }
            next = off + len;
        }
        if next != n {
            return bad(format!("episodes cover {next} rows but the dataset has {n}"));
        }
        if let Some((r, _)) = self.states.chunks_exact(7).enumerate().find(|(_, s)| !s.iter().all(|x| x.is_finite())) {
            return bad(format!("row {r}: non-finite state"));
        }
        if let Some(f) = &self.frames {
            if f.data.len() != n * f.size * f.size * 3 {
                return bad(format!("pixels hold {} bytes, expected {n} x {} x {} x 3", f.data.len(), f.size, f.size));
            }
        }
        Ok(())
    }

    pub fn state(&self, row: usize) -> State {
        let mut s = [0.0; 7];
        for (d, x) in s.iter_mut().zip(&self.states[row * 7..row * 7 + 7]) {
            *d = *x as f64;
        }
        State(s)
    }

    /// The episode (position in this dataset) that holds `row`.
    pub fn episode_of(&self, row: usize) -> usize {
        self.ep_offset.partition_point(|&o| o <= row) - 1
    }

    /// Rows left in the episode after `row`.
    fn rows_after(&self, row: usize) -> usize {
        let e = self.episode_of(row);
        self.ep_offset[e] + self.ep_len[e] - 1 - row
    }

    /// The state `k` rows after `row` in the same episode (oracle subgoals), if it exists.
    pub fn future_state(&self, row: usize, k: usize) -> Option<State> {
        (row < self.rows() && k <= self.rows_after(row)).then(|| self.state(row + k))
    }

    /// The actions of rows `row..row+len` as `[len, 2]`, if they stay within one episode and
    /// are all real actions (the episode's last row has none).
    pub fn action_span(&self, row: usize, len: usize) -> Option<&[f32]> {
        (len > 0 && row < self.rows() && len <= self.rows_after(row)).then(|| &self.actions[row * 2..(row + len) * 2])
    }

    /// Every row where an action span of `len` starts (for banks of empirical macro-actions).
    pub fn span_starts(&self, len: usize) -> Vec<usize> {
        let mut out = Vec::new();
        if len == 0 {
            return out;
        }
        for (&off, &l) in self.ep_offset.iter().zip(&self.ep_len) {
            // Actions exist on rows off..off+l-1 (the last row has none).
            if l > len {
                out.extend(off..off + l - len);
            }
        }
        out
    }

    /// Per-dimension mean and population std over rows whose action is not NaN.
    pub fn action_stats(&self) -> Result<ActionStats> {
        let mut sum = [0f64; 2];
        let mut sq = [0f64; 2];
        let mut n = 0usize;
        for a in self.actions.chunks_exact(2) {
            if a.iter().any(|x| x.is_nan()) {
                continue;
            }
            n += 1;
            for d in 0..2 {
                sum[d] += a[d] as f64;
                sq[d] += (a[d] as f64).powi(2);
            }
        }
        if n == 0 {
            return Err(Error::input("action statistics of a dataset with no actions"));
        }
        let mean = sum.map(|s| s / n as f64);
        let std = [0, 1].map(|d| (sq[d] / n as f64 - mean[d] * mean[d]).max(0.0).sqrt() as f32);
        Ok(ActionStats { mean: mean.map(|m| m as f32), std })
    }

    /// Frame `row` as `[size, size, 3]`, if frames are stored.
    pub fn frame(&self, row: usize) -> Option<&[u8]> {
        self.frames.as_ref().map(|f| {
            let n = f.size * f.size * 3;
            &f.data[row * n..(row + 1) * n]
        })
    }
}
