//! Each learned row beside the planner's ceiling: the same protocol planned with PushT's own
//! simulator as the world model, so a reader sees how much of a row's failures is the
//! planner's and how much the model's.
//!
//! A row's protocol is what its planner does whatever the world model: the offset, the env
//! step budget and, for the low level, its horizon and receding. On the simulator a flat row
//! and an oracle row run as they are; a staged Hi-LeWM (-C) row runs as the oracle of its stage
//! schedule (the dataset's own states as its subgoals: a perfect high level on perfect
//! dynamics). An online row has no such ceiling (its subgoals move with each high-level
//! replan, and no oracle of that schedule is built). Every hierarchical row also gets its low
//! level alone: flat planning with its h_l, r_l and budget, straight at the goal.
//!
//! Solver budgets need not match (the cheap screening cells run smaller CEMs than the paper's),
//! so each ceiling cell names its solver; among the simulator rows of a protocol the one on the
//! same start states (seeds and episodes) is preferred, then the one with the same solver, then
//! the one with the most episodes.
use super::label::low_solver as solver_of;
use super::rows::{Row, ORACLE};
use crate::eval::cell::{CellConfig, Variant};
use std::fmt::Write as _;

/// What a planner does on any world model (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Protocol {
    d: usize,
    budget: usize,
    legacy_offset: bool,
    /// Oracle stages: (count, env steps each); None for flat planning.
    stages: Option<(usize, usize)>,
    horizon: usize,
    receding: usize,
}

impl Protocol {
    fn flat(c: &CellConfig) -> Self {
        Protocol { d: c.offset, budget: c.budget(), legacy_offset: c.legacy_offset, stages: None, horizon: c.low.horizon, receding: c.low.receding }
    }

    /// A simulator row's own protocol (None for a variant the simulator cannot run).
    fn of_simulator(c: &CellConfig) -> Option<Self> {
        match c.variant {
            Variant::Flat => Some(Self::flat(c)),
            Variant::Oracle => Some(Protocol { stages: Some((c.stages(), c.stage_duration())), ..Self::flat(c) }),
            _ => None,
        }
    }

    /// The protocol a learned row's ceiling runs (None for an online hierarchical row).
    fn ceiling_of(c: &CellConfig) -> Option<Self> {
        match (c.variant, c.staged) {
            (Variant::Flat, _) => Some(Self::flat(c)),
            (Variant::Oracle, _) | (Variant::Hilewm | Variant::HilewmC, true) => Some(Protocol { stages: Some((c.stages(), c.stage_duration())), ..Self::flat(c) }),
            _ => None,
        }
    }

    /// A hierarchical row's low level alone (None for a flat row: it is its own).
    fn low_alone_of(c: &CellConfig) -> Option<Self> {
        c.variant.hierarchical().then(|| Self::flat(c))
    }
}

/// The simulator row (state cost, or the model's latent cost) that runs `want` for `row`.
fn pick<'a>(rows: &'a [Row], row: &Row, want: Option<Protocol>, latent_cost: bool) -> Option<&'a Row> {
    let want = want?;
    let score = |s: &Row| {
        let same_starts = s.seeds == row.seeds && s.episodes_per_seed == row.episodes_per_seed;
        (same_starts, solver_of(&s.cell) == solver_of(&row.cell), s.est.episodes)
    };
    rows.iter()
        .filter(|s| s.cell.simulator && s.cell.latent_cost == latent_cost && Protocol::of_simulator(&s.cell) == Some(want))
        .fold(None, |best: Option<&Row>, s| match best {
            Some(b) if score(b) >= score(s) => Some(b),
            _ => Some(s),
        })
}

/// One ceiling cell: success, k / n, its solver, and whether its start states differ.
fn cell(s: Option<&Row>, row: &Row) -> String {
    match s {
        None => "-".into(),
        Some(s) => {
            let (solver, budget) = solver_of(&s.cell);
            let starts = if s.seeds == row.seeds && s.episodes_per_seed == row.episodes_per_seed { "" } else { ", other starts" };
            format!("{:.1} ({} / {}; {solver} {budget}{starts})", s.est.mean, s.est.successes, s.est.episodes)
        }
    }
}

/// The section "beside the planner's ceiling" (markdown): every learned row with its ceiling
/// cells. None unless the rows hold both learned and simulator rows.
pub fn markdown(rows: &[Row]) -> Option<String> {
    let learned: Vec<&Row> = rows.iter().filter(|r| r.rank <= ORACLE && !r.cell.simulator).collect();
    if learned.is_empty() || !rows.iter().any(|r| r.cell.simulator) {
        return None;
    }
    let mut s = String::from(
        "## Beside the planner's ceiling\n\n\
         Each learned row beside the same protocol planned with PushT's own simulator as the world model: flat and oracle rows as they are, \
         a staged row with the dataset's own states as its subgoals (perfect high level, perfect dynamics), and for every hierarchical row \
         its low level alone (flat with its h_l, r_l and budget). Each cell names its solver and says when it ran other start states.\n\n\
         | d | method | config | success % (k / n) | same protocol, simulator | same protocol, simulator with the model's latent cost | low level alone, simulator |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for r in learned {
        let [same, latent, low] = cells(rows, r);
        let _ = writeln!(s, "| {} | {} | {} | {:.1} ({} / {}) | {same} | {latent} | {low} |", r.d, r.method, r.config, r.est.mean, r.est.successes, r.est.episodes);
    }
    Some(s)
}

/// The ceiling cells of learned row `r` among the simulator rows of `rows`: its protocol on
/// the simulator, the same scored by the model's latent cost, and its low level alone.
pub(super) fn cells(rows: &[Row], r: &Row) -> [String; 3] {
    let (protocol, low) = (Protocol::ceiling_of(&r.cell), Protocol::low_alone_of(&r.cell));
    [cell(pick(rows, r, protocol, false), r), cell(pick(rows, r, protocol, true), r), cell(pick(rows, r, low, false), r)]
}
