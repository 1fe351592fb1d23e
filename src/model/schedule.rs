//! The rollout schedule (docs/models.md, "The rollout schedule"): per autoregressive step,
//! which window positions are computed, whose keys and values come from the cache, which
//! tokens need a query in which block, and where a query's output is its own value row. The
//! CPU reference (`predictor.rs`), the GPU programs (`backend/gpu/rollout.rs`) and the FLOP
//! counts (`eval/bench.rs`) all walk this one description, so a change to it is made once.
use super::config::PredictorConfig;

/// The exact savings. Each can be switched off to show it changes no number (tests compare
/// all-on with all-off).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Savings {
    /// While the window fills, reuse earlier tokens' keys/values instead of recomputing them.
    pub reuse_kv: bool,
    /// Only the last token goes through the last block's attention output, MLP and the head.
    pub last_token_tail: bool,
    /// adaLN modulations once per (candidate, action token), not once per window.
    pub cache_modulation: bool,
    /// A window's first token attends to itself alone (softmax weight exactly 1): its
    /// attention output is its value row, and it needs no query.
    pub first_token_value: bool,
}

impl Savings {
    pub const ALL: Savings = Savings { reuse_kv: true, last_token_tail: true, cache_modulation: true, first_token_value: true };
    pub const NONE: Savings = Savings { reuse_kv: false, last_token_tail: false, cache_modulation: false, first_token_value: false };
}

impl Default for Savings {
    fn default() -> Self {
        Savings::ALL
    }
}

/// The schedule of one rollout: `horizon` steps of a predictor with a window of `frames`
/// latents and `depth` blocks, under `savings`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Schedule {
    pub horizon: usize,
    pub frames: usize,
    pub depth: usize,
    pub savings: Savings,
}

/// Rollout step `t`: the window holds latents `start..start + window()` of [z0, z1^, ...] at
/// positions `0..window()` (positions restart at 0 in every window; latent `a` is
/// conditioned on condition `a`). Positions `first..window()` are computed this step; the
/// keys and values of positions `0..first` are the cached ones of earlier steps.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Step {
    pub t: usize,
    /// Latent (and condition) index of window position 0.
    pub start: usize,
    /// Window position of the first computed token.
    pub first: usize,
    /// Computed tokens.
    pub count: usize,
}

impl Step {
    /// Tokens in the window (the keys every query may see, causally).
    pub fn window(&self) -> usize {
        self.first + self.count
    }

    /// Latent (and condition) index of computed token `k`.
    pub fn latent(&self, k: usize) -> usize {
        self.start + self.first + k
    }
}

/// What block `j` does in one step: which computed tokens get a query (a contiguous run
/// ending at the window's last position) and which go on past the attention.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BlockStep {
    /// The last block under `last_token_tail`: only the last token is queried and goes
    /// through the attention output, the MLP and (after the final norm) the head.
    pub tail: bool,
    /// Window position of the first query.
    pub query_first: usize,
    /// Queries (= rows per candidate that leave the attention).
    pub queries: usize,
    /// The first query sits at position 0 under `first_token_value`: its attention output
    /// is its own value row, and neither its query nor its attention is computed.
    pub own_value: bool,
}

impl BlockStep {
    /// Whether the token at window position `pos` needs its query computed.
    pub fn needs_query(&self, pos: usize) -> bool {
        pos >= self.query_first && !(self.own_value && pos == self.query_first)
    }

    /// Queries that run the attention (those whose output is not their own value row).
    pub fn attended(&self) -> usize {
        self.queries - usize::from(self.own_value)
    }
}

impl Schedule {
    pub fn new(horizon: usize, frames: usize, depth: usize, savings: Savings) -> Self {
        Schedule { horizon, frames, depth, savings }
    }

    /// The schedule of an `h`-step rollout of predictor `p`.
    pub fn of(p: &PredictorConfig, h: usize, savings: Savings) -> Self {
        Schedule::new(h, p.num_frames, p.depth, savings)
    }

    /// Step `t`: only the newest token while the window fills and `reuse_kv` holds (its
    /// predecessors' keys and values are cached and unchanged), else the whole window.
    pub fn step(&self, t: usize) -> Step {
        let f = self.frames.max(1);
        let window = (t + 1).min(f);
        let first = if self.savings.reuse_kv && t < f { t } else { 0 };
        Step { t, start: (t + 1).saturating_sub(f), first, count: window - first }
    }

    pub fn steps(&self) -> impl Iterator<Item = Step> + '_ {
        (0..self.horizon).map(|t| self.step(t))
    }

    /// Block `j` of step `s`.
    pub fn block(&self, s: &Step, j: usize) -> BlockStep {
        let tail = self.savings.last_token_tail && j + 1 == self.depth;
        let queries = if tail { 1 } else { s.count };
        let query_first = s.window() - queries;
        BlockStep { tail, query_first, queries, own_value: self.savings.first_token_value && query_first == 0 }
    }

    /// Tokens computed over the whole rollout (each passes every block's keys and values).
    pub fn token_passes(&self) -> usize {
        self.steps().map(|s| s.count).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_of_three_over_five_steps() {
        let all = Schedule::new(5, 3, 2, Savings::ALL);
        let got: Vec<_> = all.steps().map(|s| (s.start, s.first, s.count)).collect();
        assert_eq!(got, [(0, 0, 1), (0, 1, 1), (0, 2, 1), (1, 0, 3), (2, 0, 3)]);
        let none = Schedule::new(5, 3, 2, Savings::NONE);
        let got: Vec<_> = none.steps().map(|s| (s.start, s.first, s.count)).collect();
        assert_eq!(got, [(0, 0, 1), (0, 0, 2), (0, 0, 3), (1, 0, 3), (2, 0, 3)]);
        assert_eq!((all.token_passes(), none.token_passes()), (9, 12));
        assert_eq!(all.step(3).latent(2), 3);
    }

    #[test]
    fn queries_per_block() {
        let s = Schedule::new(5, 3, 2, Savings::ALL);
        // Step 0: the lone token at position 0 is its own value in both blocks.
        let b = s.block(&s.step(0), 0);
        assert_eq!((b.query_first, b.queries, b.own_value, b.attended()), (0, 1, true, 0));
        assert!(!b.needs_query(0));
        // Sliding window, first block: all three queried, position 0 by its value.
        let st = s.step(3);
        let b = s.block(&st, 0);
        assert_eq!((b.tail, b.query_first, b.queries, b.own_value, b.attended()), (false, 0, 3, true, 2));
        assert_eq!((0..3).map(|p| b.needs_query(p)).collect::<Vec<_>>(), [false, true, true]);
        // Last block: only the last token.
        let b = s.block(&st, 1);
        assert_eq!((b.tail, b.query_first, b.queries, b.own_value), (true, 2, 1, false));
        assert_eq!((0..3).map(|p| b.needs_query(p)).collect::<Vec<_>>(), [false, false, true]);
        // Without savings every computed token is queried.
        let n = Schedule::new(5, 3, 2, Savings::NONE);
        let b = n.block(&n.step(1), 1);
        assert_eq!((b.tail, b.query_first, b.queries, b.own_value), (false, 0, 2, false));
    }
}
