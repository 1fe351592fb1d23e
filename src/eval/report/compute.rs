//! Success per unit of planning compute: one point per configuration (seeds pooled) with its
//! success rate and the candidate rollout steps it scored per episode, as a CSV, an SVG
//! (success against compute, log scale, one line per offset and solver) and, for cells planned
//! with the simulator model, the ceiling table beside the paper's flat LeWM numbers.
//!
//! Compute is counted in rollout steps (candidates x horizon, see `Summary::low_rollout_steps`),
//! which is what a learned model spends its FLOPs on; when the report knows the model config a
//! learned cell ran with, its model FLOPs per episode are those steps priced by
//! `rollout_flops` (the estimate `hilewm bench` and sweep sizing use). For the simulator one
//! block step is `frameskip` env steps.
use super::label::{low_solver, solvers};
use super::merge::Merged;
use super::stats::Estimate;
use super::table::csv_field;
use crate::eval::cell::Variant;
use crate::eval::presets::best_flat;
use crate::eval::bench::{high_rollout_flops, rollout_flops};
use crate::eval::sweep::{row_hash, SweepRecord};
use crate::model::config::ModelConfig;
use crate::model::predictor::Savings;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// One configuration, seeds pooled.
#[derive(Clone, Debug, PartialEq)]
pub struct ComputePoint {
    pub d: usize,
    pub variant: Variant,
    /// Staged execution (the hierarchical variants' "-staged" rows).
    pub staged: bool,
    pub simulator: bool,
    /// The simulator scored by the model's latent cost (an encoder's ceiling, not the planner's).
    pub latent_cost: bool,
    /// The low level's solver: cem, icem or mppi.
    pub solver: &'static str,
    /// Each level's solver and budget, e.g. "high empirical 900x20 k30 / low cem 300x30 k30".
    pub budget: String,
    /// What ran it, as its results files record it: backend and precision, and the grid of
    /// each file (the files do not record the CPU; their wall times may come from others).
    pub machine: String,
    pub seeds: Vec<u64>,
    /// Success over the seeds, by the report's one rule (the same numbers as its table row).
    pub est: Estimate,
    /// Candidate rollout steps scored per episode (low + high level), mean over seeds.
    pub rollout_steps: f64,
    /// Env actions per rollout step (the model's frameskip).
    pub frameskip: usize,
    pub wall_seconds_per_step: f64,
    /// Wall seconds of the cell per episode (the batch's whole run over its episodes), mean over seeds.
    pub wall_seconds_per_episode: f64,
    /// Model GFLOP per episode (mean over seeds), when the model config is known.
    pub gflop: Option<f64>,
    /// Mean final position error (px), mean over seeds.
    pub final_pos_error: f64,
}

/// The model configs that price a report's learned cells: the flat cells' model and the
/// hierarchical cells' (None: FLOPs unknown, the points keep their rollout steps only).
#[derive(Clone, Debug, Default)]
pub struct PlanningModels {
    pub flat: Option<ModelConfig>,
    pub hierarchical: Option<ModelConfig>,
}

/// Model GFLOP of one learned cell's average episode: its scored rollout steps over the
/// horizon are whole candidate rollouts, each `rollout_flops` (low) or `high_rollout_flops`.
fn gflop_per_episode(r: &SweepRecord, models: &PlanningModels) -> Option<f64> {
    let c = &r.result.config;
    if c.simulator {
        return None;
    }
    let m = if c.variant == Variant::Flat { models.flat.as_ref() } else { models.hierarchical.as_ref() }?;
    let s = &r.result.summary;
    let h = c.low.horizon.max(1);
    let low = s.low_rollout_steps as f64 / h as f64 * rollout_flops(m, h, Savings::ALL);
    let high = match (&c.high, s.high_rollout_steps) {
        (_, 0) => 0.0,
        (Some(hc), n) => n as f64 / hc.horizon.max(1) as f64 * high_rollout_flops(m, hc.horizon.max(1), Savings::ALL)?,
        (None, _) => return None,
    };
    Some((low + high) / 1e9)
}

impl ComputePoint {
    /// What names the point in the tables: model, offset, variant, solver, budget, machine.
    fn names(&self) -> [String; 6] {
        [self.model().into(), self.d.to_string(), self.variant_label(), self.solver.into(), self.budget.clone(), self.machine.clone()]
    }

    /// The variant, "-staged" added for staged execution (as in cell keys).
    pub fn variant_label(&self) -> String {
        format!("{}{}", self.variant.name(), if self.staged { "-staged" } else { "" })
    }

    pub fn model(&self) -> &'static str {
        match (self.simulator, self.latent_cost) {
            (true, true) => "simulator (latent cost)",
            (true, false) => "simulator",
            _ => "learned",
        }
    }
}

/// What ran record `i` of `m`, as its file's header says: "cpu f32 (grid pusht-paper-best
/// 959b3e2e)"; "not recorded" for a file without an identity.
fn machine_of(m: &Merged, i: usize) -> String {
    match m.origins.get(i).copied().flatten().map(|g| &m.grids[g]) {
        Some(h) => match &h.identity {
            Some(id) => format!("{} {} (grid {} {})", id.backend, id.precision, h.grid, &h.grid_hash[..h.grid_hash.len().min(8)]),
            None => format!("not recorded (grid {})", h.grid),
        },
        None => "not recorded".into(),
    }
}

/// The points of every configuration whose records count their rollout steps (older records
/// do not), sorted by model, offset, solver and compute; learned cells priced with `models`.
pub fn points(m: &Merged, models: &PlanningModels) -> Vec<ComputePoint> {
    let mut groups: BTreeMap<u64, Vec<(&SweepRecord, String)>> = BTreeMap::new();
    for (i, r) in m.records.iter().enumerate().filter(|(_, r)| r.result.summary.low_rollout_steps > 0) {
        groups.entry(row_hash(&r.result.config)).or_default().push((r, machine_of(m, i)));
    }
    let mut out: Vec<ComputePoint> = groups
        .into_values()
        .map(|mut g| {
            g.sort_by_key(|(r, _)| r.result.config.seed);
            let mut machines: Vec<String> = g.iter().map(|(_, m)| m.clone()).collect();
            machines.dedup();
            let g: Vec<&SweepRecord> = g.into_iter().map(|(r, _)| r).collect();
            let c = &g[0].result.config;
            let solver = low_solver(c).0;
            let outcomes: Vec<_> = g.iter().map(|r| r.result.outcome()).collect();
            let rates: Vec<f64> = outcomes.iter().map(|o| o.success_rate).collect();
            let est = Estimate::of(&rates, outcomes.iter().map(|o| o.successes).sum(), outcomes.iter().map(|o| o.episodes).sum());
            let n = g.len() as f64;
            ComputePoint {
                d: c.offset,
                variant: c.variant,
                staged: c.staged_row(),
                simulator: c.simulator,
                latent_cost: c.latent_cost,
                solver,
                budget: solvers(c),
                machine: machines.join("; "),
                seeds: g.iter().map(|r| r.result.config.seed).collect(),
                est,
                rollout_steps: g.iter().map(|r| (r.result.summary.low_rollout_steps + r.result.summary.high_rollout_steps) as f64).sum::<f64>() / n,
                // Flat LeWM and the simulator act in blocks of 5 env steps (PushT's frameskip).
                frameskip: crate::eval::simulator::SIM_FRAMESKIP,
                wall_seconds_per_step: g.iter().map(|r| r.result.summary.wall_seconds_per_step).sum::<f64>() / n,
                wall_seconds_per_episode: g.iter().zip(&outcomes).map(|(r, o)| r.result.summary.wall_seconds / o.episodes.max(1) as f64).sum::<f64>() / n,
                gflop: g.iter().map(|r| gflop_per_episode(r, models)).sum::<Option<f64>>().map(|t| t / n),
                final_pos_error: outcomes.iter().map(|o| o.mean_final_pos_error).sum::<f64>() / n,
            }
        })
        .collect();
    out.sort_by(|a, b| (a.simulator, a.latent_cost, a.d, a.variant.name(), a.staged, a.solver).cmp(&(b.simulator, b.latent_cost, b.d, b.variant.name(), b.staged, b.solver)).then(a.rollout_steps.total_cmp(&b.rollout_steps)));
    out
}

pub fn csv(points: &[ComputePoint]) -> String {
    let mut s = String::from("model,d,variant,solver,budget,machine,seeds,episodes,successes,success_rate,ci_low,ci_high,rollout_steps_per_episode,env_steps_per_episode,model_gflop_per_episode,wall_s_per_step,wall_s_per_episode\n");
    for p in points {
        let seeds: Vec<String> = p.seeds.iter().map(u64::to_string).collect();
        let env = if p.simulator { format!("{:.0}", p.rollout_steps * p.frameskip as f64) } else { String::new() };
        let gflop = p.gflop.map(|g| format!("{g:.6}")).unwrap_or_default();
        let _ = writeln!(
            s,
            "{},{},{},{},{:.4},{:.4},{:.4},{:.0},{env},{gflop},{:.6},{:.3}",
            p.names().map(|n| csv_field(&n)).join(","),
            seeds.join(" "),
            p.est.episodes,
            p.est.successes,
            p.est.mean,
            p.est.ci.0,
            p.est.ci.1,
            p.rollout_steps,
            p.wall_seconds_per_step,
            p.wall_seconds_per_episode
        );
    }
    s
}

/// GFLOP per rollout step shared by every priced learned point (None when none is priced, or
/// when they differ: hierarchical cells, other horizons or models), for the SVG's top scale.
fn gflop_per_step(points: &[ComputePoint]) -> Option<f64> {
    let ks: Vec<f64> = points.iter().filter_map(|p| p.gflop.filter(|_| p.rollout_steps > 0.0).map(|g| g / p.rollout_steps)).collect();
    let k = *ks.first()?;
    ks.iter().all(|v| (v - k).abs() <= 1e-9 * k).then_some(k)
}

/// What the compute table and plot say beside them.
const CAPTION: &str = "Each point: one configuration, seeds pooled, with the report's estimate (the same numbers as its table row) and its 95 % interval. \
     Compute: candidate rollout steps scored per episode, both levels (x 5 env steps on the simulator); model GFLOP prices them for a learned model. \
     Wall times are as measured by whatever machine ran each results file: the files record the backend and precision (the \"ran on\" column), not the CPU, \
     so wall times of different files compare only when their machines are known to be alike (results/pusht/README.md, Cost).";

/// A series of the compute plot: model, offset, variant with its execution, the solvers.
fn series_name(p: &ComputePoint) -> String {
    let model = match p.model() {
        "learned" => "model",
        "simulator" => "sim",
        m => m,
    };
    // The solver kinds, without their budgets (a series runs through its budgets).
    let kinds = |part: &str| part.split_whitespace().take(2).collect::<Vec<_>>().join(" ");
    let solvers = match p.budget.split_once(" / ") {
        Some((_, low)) if p.variant == Variant::Oracle => kinds(low),
        Some((high, low)) => format!("{} / {}", kinds(high), kinds(low)),
        None => p.budget.split_whitespace().next().unwrap_or("").to_string(),
    };
    let execution = if p.staged || p.variant == Variant::Oracle { "staged" } else { "online" };
    format!("{model} d={} {} {execution}, {solvers}", p.d, p.variant.name())
}

/// Success % against rollout steps per episode (log scale): one series per model, offset,
/// variant with its execution (online and staged apart) and solver kinds, each its own colour
/// and marker, joined through its budgets, with 95 % interval bars.
pub fn svg(points: &[ComputePoint], title: &str) -> String {
    use super::svg::{caption, interval_bar, marker, style};
    let per_step = gflop_per_step(points);
    let cap = super::super::pictures::wrap(CAPTION, 165);
    let cap: Vec<&str> = cap.iter().map(String::as_str).collect();
    let mut series: BTreeMap<String, Vec<&ComputePoint>> = BTreeMap::new();
    for p in points {
        series.entry(series_name(p)).or_default().push(p);
    }
    let (w, plot_h) = (1080.0, 440.0_f64.max(60.0 + 18.0 * series.len() as f64));
    let h = plot_h + 14.0 * cap.len() as f64 + 10.0;
    let (left, right, bottom) = (60.0, 450.0, 56.0);
    let top = if per_step.is_some() { 64.0 } else { 40.0 };
    let (pw, ph) = (w - left - right, plot_h - top - bottom);
    let xs: Vec<f64> = points.iter().map(|p| p.rollout_steps.max(1.0).log10()).collect();
    let lo = xs.iter().copied().fold(f64::INFINITY, f64::min).floor();
    let hi = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max).ceil().max(lo + 1.0);
    let x = |v: f64| left + pw * (v.max(1.0).log10() - lo) / (hi - lo);
    let y = |v: f64| top + ph * (1.0 - v.clamp(0.0, 100.0) / 100.0);
    let mut s = String::new();
    let _ = writeln!(s, r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="12">"#);
    let _ = writeln!(s, r#"<rect width="{w}" height="{h}" fill="white"/>"#);
    let _ = writeln!(s, r#"<text x="{}" y="20" text-anchor="middle" font-size="14">{}</text>"#, left + pw / 2.0, super::svg::xml(title));
    for k in 0..=5 {
        let v = 20.0 * k as f64;
        let _ = writeln!(s, r##"<line x1="{left}" x2="{}" y1="{1:.1}" y2="{1:.1}" stroke="#e5e5e5"/>"##, left + pw, y(v));
        let _ = writeln!(s, r#"<text x="{}" y="{:.1}" text-anchor="end">{v:.0}</text>"#, left - 6.0, y(v) + 4.0);
    }
    if lo.is_finite() {
        for e in (lo as i32)..=(hi as i32) {
            let px = x(10f64.powi(e));
            let _ = writeln!(s, r##"<line x1="{px:.1}" x2="{px:.1}" y1="{top}" y2="{}" stroke="#e5e5e5"/>"##, top + ph);
            let _ = writeln!(s, r#"<text x="{px:.1}" y="{}" text-anchor="middle">1e{e}</text>"#, top + ph + 18.0);
        }
        // The learned model's FLOPs are proportional to its rollout steps: a second scale on top.
        if let Some(k) = per_step {
            let (glo, ghi) = ((10f64.powf(lo) * k).log10().floor() as i32, (10f64.powf(hi) * k).log10().ceil() as i32);
            for e in glo..=ghi {
                let px = x(10f64.powi(e) / k);
                if px >= left - 0.5 && px <= left + pw + 0.5 {
                    let _ = writeln!(s, r##"<line x1="{px:.1}" x2="{px:.1}" y1="{}" y2="{top}" stroke="#444"/>"##, top - 5.0);
                    let _ = writeln!(s, r#"<text x="{px:.1}" y="{}" text-anchor="middle">1e{e}</text>"#, top - 8.0);
                }
            }
            let _ = writeln!(s, r#"<text x="{}" y="38" text-anchor="middle">learned model: GFLOP per episode ({:.1} MFLOP per rollout step)</text>"#, left + pw / 2.0, k * 1e3);
        }
    }
    let _ = writeln!(s, r##"<rect x="{left}" y="{top}" width="{pw}" height="{ph}" fill="none" stroke="#444"/>"##);
    let _ = writeln!(s, r#"<text x="{}" y="{}" text-anchor="middle">candidate rollout steps per episode, both levels (log; x 5 env steps on the simulator)</text>"#, left + pw / 2.0, top + ph + 38.0);
    let _ = writeln!(s, r#"<text transform="translate(16 {}) rotate(-90)" text-anchor="middle">success rate (%), 95 % interval</text>"#, top + ph / 2.0);
    for (li, (name, pts)) in series.iter().enumerate() {
        let (c, mk) = style(li);
        // The simulator's points are hollow and its lines faint: the ceiling behind the model.
        let (fill, op) = if pts[0].simulator { ("white", 0.5) } else { (c, 1.0) };
        let line: Vec<String> = pts.iter().map(|p| format!("{:.1},{:.1}", x(p.rollout_steps), y(p.est.mean))).collect();
        if line.len() > 1 {
            let _ = writeln!(s, r#"<polyline points="{}" fill="none" stroke="{c}" stroke-opacity="{op}" stroke-width="2"/>"#, line.join(" "));
        }
        for p in pts {
            let (cx, cy) = (x(p.rollout_steps), y(p.est.mean));
            interval_bar(&mut s, cx, y(p.est.ci.0), y(p.est.ci.1), c, 0.8);
            let tip = format!("{name}, {}: {} % ({}/{}), {:.0} steps; ran on {}", p.budget, p.est.with_ci(), p.est.successes, p.est.episodes, p.rollout_steps, p.machine);
            marker(&mut s, mk, cx, cy, c, fill, &tip);
        }
        let (lx, ly) = (left + pw + 14.0, top + 10.0 + 18.0 * li as f64);
        let _ = writeln!(s, r#"<line x1="{lx}" x2="{}" y1="{ly}" y2="{ly}" stroke="{c}" stroke-opacity="{op}" stroke-width="2"/>"#, lx + 24.0);
        marker(&mut s, mk, lx + 12.0, ly, c, fill, "");
        let _ = writeln!(s, r#"<text x="{}" y="{}">{}</text>"#, lx + 30.0, ly + 4.0, super::svg::xml(name));
    }
    caption(&mut s, 10.0, plot_h + 8.0, &cap);
    let _ = writeln!(s, "</svg>");
    s
}

/// Every point as a markdown table: success with its Wilson interval against the compute
/// spent, for reading beside the SVG.
pub fn markdown(points: &[ComputePoint]) -> String {
    let mut s = String::from(CAPTION);
    s.push_str("\n\n| model | d | variant | low solver | each level's solver and budget | ran on (results file: backend, precision, grid) | success % (k/n) | 95 % CI | rollout steps per episode | model GFLOP per episode | wall s per episode | mean final position error (px) |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for p in points {
        let gflop = p.gflop.map(|g| format!("{g:.0}")).unwrap_or_else(|| "-".into());
        let _ = writeln!(
            s,
            "| {} | {:.1} ({}/{}) | [{:.1}, {:.1}] | {:.0} | {gflop} | {:.1} | {:.1} |",
            p.names().join(" | "),
            p.est.mean,
            p.est.successes,
            p.est.episodes,
            p.est.ci.0,
            p.est.ci.1,
            p.rollout_steps,
            p.wall_seconds_per_episode,
            p.final_pos_error
        );
    }
    s
}

/// The ceiling table (markdown): flat cells planned with the simulator, beside the paper's
/// best flat LeWM at each offset. None when there are no simulator cells.
pub fn ceiling_markdown(points: &[ComputePoint]) -> Option<String> {
    let sim: Vec<&ComputePoint> = points.iter().filter(|p| p.simulator && !p.latent_cost && p.variant == Variant::Flat).collect();
    if sim.is_empty() {
        return None;
    }
    let mut s = String::from("| d | solver | budget (samples x iterations) | success % (k/n) | 95 % CI | env steps simulated per episode | paper flat LeWM (CEM 300 x 30) |\n|---|---|---|---|---|---|---|\n");
    for p in sim {
        let paper = best_flat(p.d).map(|f| format!("{:.1} (h={} r={})", f.paper, f.h, f.r)).unwrap_or_else(|| "-".into());
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.1} ({}/{}) | [{:.1}, {:.1}] | {:.3e} | {paper} |",
            p.d,
            p.solver,
            p.budget,
            p.est.mean,
            p.est.successes,
            p.est.episodes,
            p.est.ci.0,
            p.est.ci.1,
            p.rollout_steps * p.frameskip as f64
        );
    }
    Some(s)
}
