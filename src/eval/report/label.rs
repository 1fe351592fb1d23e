//! Labels from the configuration: what every printed and reported row says it ran (variant,
//! execution online or staged, each level's solver and budget, precision), and whether the
//! paper's number may stand beside it.
//!
//! A paper number belongs to a configuration, not to a preset's name: `eval --staged --preset
//! pusht-d25` runs the staged schedule with the online row's budgets, and `--set
//! low.cem.samples=40` a smaller CEM, and neither is the paper's row. So the number is shown
//! only when the configuration equals its preset's; otherwise the label names the fields that
//! differ. Seed and episodes are not configuration (the paper's own mean is over seeds), nor is
//! `retire_solved`, which stops an episode at its first success and leaves its outcome as it
//! was.
use crate::eval::cell::CellConfig;
use crate::eval::sweep::preset_of;
use crate::plan::config::{HighSolver, LowSolver};
use std::collections::BTreeMap;

/// Fields of a configuration that never change an outcome, so never part of a comparison.
const OUTCOME_NEUTRAL: [&str; 1] = ["retire_solved"];

/// "online" or "staged" (the staged schedule: the hierarchical "-staged" rows and the oracle,
/// whose stages are the dataset's waypoints). Flat planning replans as it goes: online.
pub fn execution(c: &CellConfig) -> &'static str {
    if c.staged_row() || c.variant == crate::eval::cell::Variant::Oracle {
        "staged"
    } else {
        "online"
    }
}

/// The low level's solver and its budget, e.g. ("cem", "300x30 k30").
pub fn low_solver(c: &CellConfig) -> (&'static str, String) {
    let l = &c.low;
    match l.solver {
        LowSolver::Cem => ("cem", format!("{}x{} k{}", l.cem.samples, l.cem.iterations, l.cem.topk)),
        LowSolver::Icem => {
            let i = l.icem.clone().unwrap_or_default();
            ("icem", format!("{}x{} k{} decay{} beta{}", i.samples, i.iterations, i.topk, i.decay, i.beta))
        }
        LowSolver::Mppi => {
            let m = l.mppi.clone().unwrap_or_default();
            ("mppi", format!("{}x{} k{} lambda{}", m.samples, m.iterations, m.topk, m.lambda))
        }
    }
}

/// The high level's solver and its budget, e.g. ("empirical", "900x20 k30"); None for flat and
/// for the oracle (its subgoals are the dataset's waypoints: no high-level solve runs).
pub fn high_solver(c: &CellConfig) -> Option<(&'static str, String)> {
    if c.variant == crate::eval::cell::Variant::Oracle {
        return None;
    }
    let s = &c.high.as_ref()?.solver;
    Some(match s {
        HighSolver::Gaussian(g) => ("cem", format!("{}x{} k{}", g.samples, g.iterations, g.topk)),
        HighSolver::Empirical(e) => ("empirical", format!("{}x{} k{}", e.samples, e.iterations, e.topk)),
        HighSolver::Icem(i) => ("icem", format!("{}x{} k{}", i.samples, i.iterations, i.topk)),
        HighSolver::Mppi(m) => ("mppi", format!("{}x{} k{}", m.samples, m.iterations, m.topk)),
        HighSolver::Discrete(d) => ("discrete", format!("{}x{} k{}", d.samples, d.iterations, d.topk)),
    })
}

/// Each level's solver and budget: "cem 300x30 k30" for flat, "high empirical 900x20 k30 / low
/// cem 300x30 k30" for a hierarchy.
pub fn solvers(c: &CellConfig) -> String {
    let (ls, lb) = low_solver(c);
    match (high_solver(c), c.variant) {
        (Some((hs, hb)), _) => format!("high {hs} {hb} / low {ls} {lb}"),
        (None, crate::eval::cell::Variant::Oracle) => format!("oracle subgoals / low {ls} {lb}"),
        (None, _) => format!("{ls} {lb}"),
    }
}

/// The whole label of a cell's configuration: "hilewm-c staged, high empirical 900x20 k30, low
/// cem 300x30 k30, f32" (the planner's model on PushT's simulator says so first).
pub fn label(c: &CellConfig) -> String {
    let model = match (c.simulator, c.latent_cost) {
        (true, true) => "simulator with the model's latent cost: ",
        (true, false) => "simulator: ",
        _ => "",
    };
    format!("{model}{} {}, {}, {}", c.variant.name(), execution(c), solvers(c), c.precision)
}

fn flatten(prefix: &str, v: &serde_json::Value, out: &mut BTreeMap<String, String>) {
    match v {
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                flatten(&if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") }, x, out);
            }
        }
        other => {
            out.insert(prefix.to_string(), value_text(other));
        }
    }
}

/// A config value as a reader writes it: an f32 field widened to f64 (0.30000001192092896) in
/// the f32's shortest form (0.3), strings without quotes.
fn value_text(v: &serde_json::Value) -> String {
    match v.as_f64() {
        Some(f) if v.is_f64() && f64::from(f as f32) == f => (f as f32).to_string(),
        _ => v.to_string().trim_matches('"').to_string(),
    }
}

/// Fields (dotted, `key=value`) where `cfg` differs from its preset, seed and episodes aside.
pub fn changes(cfg: &CellConfig, preset: &str) -> Option<String> {
    let base = preset_of(preset)?.cell(cfg.variant).ok()?;
    let norm = |c: &CellConfig| {
        let mut m = BTreeMap::new();
        flatten("", &CellConfig { seed: 0, episodes: 0, ..c.clone() }.hash_form(), &mut m);
        m
    };
    let (a, b) = (norm(cfg), norm(&base));
    let mut diffs = Vec::new();
    for (k, v) in &a {
        if b.get(k) != Some(v) {
            diffs.push(format!("{k}={v}"));
        }
    }
    for k in b.keys().filter(|k| !a.contains_key(*k)) {
        diffs.push(format!("{k}=(none)"));
    }
    Some(diffs.join(" "))
}

/// How a configuration stands to the paper's row of `preset`.
#[derive(Clone, Debug, PartialEq)]
pub enum PaperComparison {
    /// The configuration is the preset's: the paper's success %.
    Same(f64),
    /// The preset has a paper number, but these fields (`key=value`) differ from it.
    Differs(Vec<String>),
    /// The preset has a paper number, but the model's weights are random (`init-random`); the
    /// fields that differ from the preset besides (maybe none).
    RandomWeights(Vec<String>),
    /// No paper number for this preset and variant (or the preset is unknown, or the planner's
    /// world model is the simulator, which the paper never planned with).
    None,
}

/// `cfg` against the paper's row of `preset` (see the module docs for what counts).
pub fn paper_comparison(cfg: &CellConfig, preset: &str) -> PaperComparison {
    let Some(paper) = preset_of(preset).and_then(|p| p.paper(cfg.variant)) else { return PaperComparison::None };
    if cfg.simulator {
        return PaperComparison::None;
    }
    let Some(diffs) = changes(cfg, preset) else { return PaperComparison::None };
    let differs: Vec<String> = diffs.split_whitespace().filter(|kv| !OUTCOME_NEUTRAL.iter().any(|k| kv.split('=').next() == Some(k))).map(String::from).collect();
    if differs.is_empty() {
        PaperComparison::Same(paper)
    } else {
        PaperComparison::Differs(differs)
    }
}

/// What a row on random weights shows in place of the paper's number.
pub const RANDOM_WEIGHTS: &str = "random weights (init-random): no paper number";

/// "random weights ...", after the fields that differ from the preset when there are any.
pub fn random_weights_text(differs: &[String]) -> String {
    if differs.is_empty() {
        RANDOM_WEIGHTS.to_string()
    } else {
        format!("differs from the paper's preset: {}; {RANDOM_WEIGHTS}", differs.join(" "))
    }
}

/// [`paper_comparison`] of a cell that ran on a model with `random_weights` (written by
/// `init-random`): a random model's success is no trained model's, whatever its config.
pub fn paper_comparison_on(cfg: &CellConfig, preset: &str, random_weights: bool) -> PaperComparison {
    match paper_comparison(cfg, preset) {
        PaperComparison::Same(_) if random_weights => PaperComparison::RandomWeights(Vec::new()),
        PaperComparison::Differs(f) if random_weights => PaperComparison::RandomWeights(f),
        p => p,
    }
}

impl PaperComparison {
    /// The paper's number when the configuration is its row's.
    pub fn number(&self) -> Option<f64> {
        match self {
            PaperComparison::Same(p) => Some(*p),
            _ => None,
        }
    }

    /// " (paper 94.0)", " (differs from the paper's preset: staged=true)", or "".
    pub fn suffix(&self) -> String {
        match self {
            PaperComparison::Same(p) => format!(" (paper {p:.1})"),
            PaperComparison::Differs(f) => format!(" (differs from the paper's preset: {})", f.join(" ")),
            PaperComparison::RandomWeights(f) => format!(" ({})", random_weights_text(f)),
            PaperComparison::None => String::new(),
        }
    }
}

/// The summary line of a configuration over its seeds, by the report's one rule: "hilewm
/// staged, ..., f32 pusht-d25: 70.0 % (35 / 50) [56.3, 80.9] (wilson), std n/a over 1 seed
/// (paper 90.7)".
pub fn summary(cfg: &CellConfig, preset: &str, random_weights: bool, rates: &[f64], successes: usize, episodes: usize) -> String {
    let e = super::stats::Estimate::of(rates, successes, episodes);
    let seeds = if rates.len() == 1 { "1 seed".to_string() } else { format!("{} seeds", rates.len()) };
    format!(
        "{} {preset}: {:.1} % ({successes} / {episodes}) [{:.1}, {:.1}] ({}), std {} over {seeds}{}",
        label(cfg),
        e.mean,
        e.ci.0,
        e.ci.1,
        e.ci_kind,
        e.std_text(),
        paper_comparison_on(cfg, preset, random_weights).suffix()
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::cell::Variant;
    use crate::eval::presets;

    fn cell(preset: &str, v: Variant) -> CellConfig {
        presets::find(preset).unwrap().cell(v).unwrap()
    }

    #[test]
    fn a_preset_as_it_is_gets_the_papers_number() {
        let c = cell("pusht-d25", Variant::HilewmC);
        assert_eq!(paper_comparison(&c, "pusht-d25"), PaperComparison::Same(88.7));
        // Seed, episodes and retire_solved are not configuration.
        let c = CellConfig { seed: 7, episodes: 3, retire_solved: true, ..c };
        assert_eq!(paper_comparison(&c, "pusht-d25").suffix(), " (paper 88.7)");
    }

    #[test]
    fn staged_execution_of_an_online_preset_is_not_the_papers_row() {
        // The case: `eval --variant hilewm-c --staged --preset pusht-d25` printed the
        // online number (88.7; staged is 70.7) and never said "staged".
        let c = CellConfig { staged: true, ..cell("pusht-d25", Variant::HilewmC) };
        assert_eq!(paper_comparison(&c, "pusht-d25").suffix(), " (differs from the paper's preset: staged=true)");
        assert!(label(&c).starts_with("hilewm-c staged, high empirical "), "{}", label(&c));
        assert_eq!(execution(&cell("pusht-d25", Variant::HilewmC)), "online");
    }

    #[test]
    fn widened_f32_settings_read_as_written() {
        assert_eq!(value_text(&serde_json::json!(0.3f32 as f64)), "0.3");
        assert_eq!(value_text(&serde_json::json!(0.1)), "0.1");
        assert_eq!(value_text(&serde_json::json!(900)), "900");
        assert_eq!(value_text(&serde_json::json!("bank")), "bank");
    }

    #[test]
    fn a_changed_budget_or_precision_is_named() {
        let mut c = cell("pusht-d25", Variant::Flat);
        c.low.cem.samples = 40;
        assert_eq!(paper_comparison(&c, "pusht-d25"), PaperComparison::Differs(vec!["low.cem.samples=40".into()]));
        assert_eq!(paper_comparison(&c, "pusht-d25").number(), None);
        let c = CellConfig { precision: crate::backend::Precision::parse("bf16").unwrap(), ..cell("pusht-d25", Variant::Flat) };
        assert_eq!(paper_comparison(&c, "pusht-d25").suffix(), " (differs from the paper's preset: precision=bf16)");
        assert!(label(&c).ends_with(", bf16"), "{}", label(&c));
    }

    #[test]
    fn labels_name_variant_execution_each_solver_budget_and_precision() {
        let c = cell("pusht-d25", Variant::Flat);
        let (s, b) = low_solver(&c);
        assert_eq!(label(&c), format!("flat online, {s} {b}, f32"));
        let o = cell("pusht-d50-staged", Variant::Oracle);
        assert!(label(&o).starts_with("oracle staged, oracle subgoals / low cem "), "{}", label(&o));
        let sim = CellConfig { simulator: true, ..c.clone() };
        assert!(label(&sim).starts_with("simulator: flat online"), "{}", label(&sim));
        assert_eq!(paper_comparison(&sim, "pusht-d25"), PaperComparison::None);
        // Random weights: never the paper's number, with or without other differences.
        assert_eq!(paper_comparison_on(&c, "pusht-d25", true).suffix(), " (random weights (init-random): no paper number)");
        let mut small = c.clone();
        small.low.cem.samples = 16;
        assert_eq!(paper_comparison_on(&small, "pusht-d25", true).suffix(), " (differs from the paper's preset: low.cem.samples=16; random weights (init-random): no paper number)");
        assert_eq!(paper_comparison_on(&sim, "pusht-d25", true), PaperComparison::None);
        assert_eq!(paper_comparison(&c, "no-such-preset"), PaperComparison::None);
    }

    #[test]
    fn the_summary_uses_the_reports_rule() {
        let c = cell("pusht-d25", Variant::Flat);
        assert_eq!(
            summary(&c, "pusht-d25", false, &[86.0], 43, 50),
            format!("{} pusht-d25: 86.0 % (43 / 50) [73.8, 93.0] (wilson), std n/a over 1 seed (paper 94.0)", label(&c))
        );
    }
}
