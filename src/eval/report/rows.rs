//! Table rows: one row per configuration (every field but the seed), its success estimated
//! once (`Estimate`, the report's one statistics rule) for every table, CSV and plot.
use super::stats::Estimate;
use crate::eval::cell::{CellConfig, Variant};
use crate::eval::sweep::{row_hash, SweepRecord};
use std::collections::{BTreeMap, HashMap};

/// Method ranks: each method's place in tables and plots (`method`).
pub const FLAT: usize = 0;
pub const HILEWM: usize = 1;
pub const HILEWM_C: usize = 2;
pub const HILEWM_STAGED: usize = 3;
pub const HILEWM_C_STAGED: usize = 4;
pub const ORACLE: usize = 5;
pub const SIMULATOR: usize = 6;
pub const SIMULATOR_LATENT_COST: usize = 7;
pub const SIMULATOR_ORACLE: usize = 8;
pub const SIMULATOR_ORACLE_LATENT_COST: usize = 9;

/// Each method's name, by rank.
const METHOD_NAMES: [&str; 10] = [
    "LeWM",
    "Hi-LeWM online",
    "Hi-LeWM-C online",
    "Hi-LeWM staged",
    "Hi-LeWM-C staged",
    "Oracle subgoals (staged)",
    "Simulator (ceiling)",
    "Simulator, model's latent cost",
    "Simulator, oracle subgoals (ceiling)",
    "Simulator, oracle subgoals, model's latent cost",
];

/// The name of the method of rank `rank` (one of the constants above).
pub fn method_name(rank: usize) -> &'static str {
    METHOD_NAMES.get(rank).copied().unwrap_or("unknown method")
}

/// The method a config belongs to: its name and its place in tables and plots.
pub fn method(cfg: &CellConfig) -> (&'static str, usize) {
    let oracle = cfg.variant == Variant::Oracle;
    let rank = match (cfg.variant, cfg.staged) {
        _ if cfg.simulator && cfg.latent_cost => if oracle { SIMULATOR_ORACLE_LATENT_COST } else { SIMULATOR_LATENT_COST },
        _ if cfg.simulator => if oracle { SIMULATOR_ORACLE } else { SIMULATOR },
        (Variant::Flat, _) => FLAT,
        (Variant::Hilewm, false) => HILEWM,
        (Variant::HilewmC, false) => HILEWM_C,
        (Variant::Hilewm, true) => HILEWM_STAGED,
        (Variant::HilewmC, true) => HILEWM_C_STAGED,
        (Variant::Oracle, _) => ORACLE,
    };
    (method_name(rank), rank)
}

/// A config in the paper's column terms, then each level's solver and budget and the precision:
/// "h_h=2 h_replan=5 h_l=2 r_l=1; high empirical 900x20 k30 / low cem 300x30 k30; f32".
pub fn describe(cfg: &CellConfig) -> String {
    format!("{}; {}; {}", shape(cfg), super::label::solvers(cfg), cfg.precision)
}

/// The planner shape of a config in the paper's column terms.
fn shape(cfg: &CellConfig) -> String {
    match (&cfg.high, cfg.variant) {
        (None, _) => format!("h={} r={}", cfg.low.horizon, cfg.low.receding),
        (Some(h), Variant::Oracle) => format!("h_h={} h_l={} r_l={}", h.horizon, cfg.low.horizon, cfg.low.receding),
        (Some(h), _) => format!("h_h={} h_replan={} h_l={} r_l={}", h.horizon, h.replan_every, cfg.low.horizon, cfg.low.receding),
    }
}

/// One configuration over its seeds.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    pub d: usize,
    pub method: String,
    pub rank: usize,
    pub variant: Variant,
    pub staged: bool,
    pub preset: String,
    pub config: String,
    /// Fields changed from the preset ("" when none; "?" when the preset is unknown).
    pub changes: String,
    pub seeds: Vec<u64>,
    pub episodes_per_seed: usize,
    /// Per-seed success %, in seed order.
    pub rates: Vec<f64>,
    /// Success over the seeds: mean, std, interval, pooled counts.
    pub est: Estimate,
    /// The paper's PushT success % for the preset with this variant, when the configuration is
    /// the preset's (`label::paper_comparison`).
    pub paper: Option<f64>,
    /// The fields (`key=value`) that keep the preset's paper number from this row: the preset
    /// has one, but this configuration is not the preset's. Empty otherwise.
    pub paper_differs: Vec<String>,
    /// The row ran on random weights (`init-random`): no paper number, whatever its config.
    pub random_weights: bool,
    pub wall_seconds_per_step: f64,
    pub keys: Vec<String>,
    /// The configuration of its first seed's cell.
    pub cell: CellConfig,
}

/// [`rows_on`] of records none of which ran on random weights.
pub fn rows(records: &[SweepRecord]) -> Vec<Row> {
    rows_on(records, &[])
}

/// Groups records into rows (configuration without the seed), sorted by offset, method, the
/// preset's place in the paper's tables, then config. `random[i]`: record i ran on random
/// weights (a row of such records gets no paper number).
pub fn rows_on(records: &[SweepRecord], random: &[bool]) -> Vec<Row> {
    let mut groups: BTreeMap<(String, u64), Vec<&SweepRecord>> = BTreeMap::new();
    let mut on_random: BTreeMap<(String, u64), bool> = BTreeMap::new();
    for (r, &rnd) in records.iter().zip(random.iter().chain(std::iter::repeat(&false))) {
        let key = (r.preset.clone(), row_hash(&r.result.config));
        *on_random.entry(key.clone()).or_default() |= rnd;
        groups.entry(key).or_default().push(r);
    }
    let order: HashMap<String, usize> = crate::eval::presets::names().into_iter().enumerate().map(|(i, n)| (n, i)).collect();
    let mut out: Vec<(usize, Row)> = groups
        .into_iter()
        .map(|(key, mut g)| {
            g.sort_by_key(|r| r.result.config.seed);
            let cfg = &g[0].result.config;
            let (name, rank) = method(cfg);
            // From the episode records, not the summaries (the reader checks they agree).
            let outcomes: Vec<_> = g.iter().map(|r| r.result.outcome()).collect();
            let rates: Vec<f64> = outcomes.iter().map(|o| o.success_rate).collect();
            let est = Estimate::of(&rates, outcomes.iter().map(|o| o.successes).sum(), outcomes.iter().map(|o| o.episodes).sum());
            let preset = g[0].preset.clone();
            let paper = super::label::paper_comparison_on(cfg, &preset, on_random[&key]);
            let row = Row {
                d: cfg.offset,
                method: name.to_string(),
                rank,
                variant: cfg.variant,
                staged: cfg.staged,
                changes: super::label::changes(cfg, &preset).unwrap_or_else(|| "?".into()),
                preset,
                config: describe(cfg),
                seeds: g.iter().map(|r| r.result.config.seed).collect(),
                episodes_per_seed: cfg.episodes,
                est,
                paper: paper.number(),
                random_weights: matches!(paper, super::label::PaperComparison::RandomWeights(_)),
                paper_differs: match paper {
                    super::label::PaperComparison::RandomWeights(f) => f,
                    super::label::PaperComparison::Differs(f) => f,
                    _ => Vec::new(),
                },
                wall_seconds_per_step: g.iter().map(|r| r.result.summary.wall_seconds_per_step).sum::<f64>() / g.len() as f64,
                keys: g.iter().map(|r| r.key.clone()).collect(),
                cell: cfg.clone(),
                rates,
            };
            (order.get(&row.preset).copied().unwrap_or(usize::MAX), row)
        })
        .collect();
    out.sort_by(|(oa, a), (ob, b)| (a.d, a.rank, oa, &a.config, &a.changes).cmp(&(b.d, b.rank, ob, &b.config, &b.changes)));
    out.into_iter().map(|(_, r)| r).collect()
}

impl Row {
    /// Whether `other` is a run of this row's configuration (at another episode count or seed
    /// set, say): same method, offset, preset, planner config and changes.
    pub fn same_configuration(&self, other: &Row) -> bool {
        (self.rank, self.d, &self.preset, &self.config, &self.changes) == (other.rank, other.d, &other.preset, &other.config, &other.changes)
    }
}

/// Per method and offset, the configuration with the highest mean (ties: the first in table
/// order), and the best paper number among that method's rows at that offset. A configuration
/// that ran at several episode counts (rows alike but for the episodes) is its row with the
/// most episodes: the estimate of the same thing with the least noise, not the luckiest.
pub fn best(rows: &[Row]) -> BTreeMap<(usize, usize), (&Row, Option<f64>)> {
    fn fullest<'a>(rows: &'a [Row], r: &'a Row) -> &'a Row {
        rows.iter().filter(|o| o.same_configuration(r)).fold(r, |m, o| if o.est.episodes > m.est.episodes { o } else { m })
    }
    let mut out: BTreeMap<(usize, usize), (&Row, Option<f64>)> = BTreeMap::new();
    for r in rows {
        let e = out.entry((r.rank, r.d)).or_insert((fullest(rows, r), r.paper));
        if r.est.mean > e.0.est.mean && std::ptr::eq(fullest(rows, r), r) {
            e.0 = r;
        }
        e.1 = match (e.1, r.paper) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        };
    }
    out
}
