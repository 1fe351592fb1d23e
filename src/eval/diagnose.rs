//! The high-level forecast diagnostic (paper section 3.2, docs/planning.md section 8): how far
//! the high-level predictor's stage predictions land from the true future latents of dataset
//! trajectories, under three rollouts:
//! - teacher-forced: stage k predicted from the true latent of stage k - 1 and the true macro;
//! - open-loop true: all stages rolled out from the start latent with the true macros;
//! - open-loop CEM: the same rollout with the macros high-level CEM picks toward the true
//!   final latent (the planner's view).
//!
//! A stage spans d / h_h env steps; its true macro is g of that span's z-scored actions, cut
//! into blocks of `frameskip` actions. Errors are per-dimension MSE over pairs and latent dims.
use super::pusht::{DatasetActions, PushtBatch};
use super::run::action_stats;
use crate::backend::{CandShape, ChunkShape, Latents, WorldModel};
use crate::data::{sample_eval_episodes, Dataset, EvalEpisode};
use crate::model::config::ActionStats;
use crate::env::pusht::Renderer;
use crate::plan::config::{HighConfig, SolverConfig};
use crate::plan::empirical::{build_bank, BankSpec};
use crate::plan::policy::HighLevel;
use crate::plan::rng::{stream, Purpose};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// The paper's numbers at d = 50, h_h = 2 (Gaussian high-level CEM): stage 1, stage 2.
pub const PAPER_TEACHER_FORCED: [f64; 2] = [0.081, 0.104];
pub const PAPER_OPEN_LOOP_TRUE: [f64; 2] = [0.081, 0.216];
pub const PAPER_OPEN_LOOP_CEM: [f64; 2] = [0.347, 0.011];

#[derive(Clone, Debug)]
pub struct ForecastSpec {
    /// Offset d of the pair's final state, env steps.
    pub offset: usize,
    /// Trajectory pairs (start rows drawn like eval starts).
    pub pairs: usize,
    pub seed: u64,
    /// The high-level planner; its horizon is h_h.
    pub high: HighConfig,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Forecast {
    pub offset: usize,
    pub stages: usize,
    pub pairs: usize,
    pub seed: u64,
    pub solver: String,
    /// Per stage (1..=h_h), per-dimension MSE.
    pub teacher_forced: Vec<f64>,
    pub open_loop_true: Vec<f64>,
    pub open_loop_cem: Vec<f64>,
}

fn mse(pred: &[f32], truth: &[f32]) -> f64 {
    pred.iter().zip(truth).map(|(p, t)| ((p - t) as f64).powi(2)).sum::<f64>() / truth.len().max(1) as f64
}

/// The latents a forecast computed, for drawing (`eval::pictures`): per pair its start row in the
/// dataset, the true latents of every stage boundary and the waypoints of the CEM's plan.
#[derive(Clone, Debug)]
pub struct ForecastLatents {
    /// Start row of each pair; stage k ends at row `rows[i] + k * stage_steps`.
    pub rows: Vec<usize>,
    pub stage_steps: usize,
    /// z_0 .. z_{h_h}, each `[pairs, D]`: the encoded true frames (z_{h_h} is the goal, z_1 the
    /// oracle's first subgoal).
    pub truth: Vec<Latents>,
    /// The CEM plan's waypoints z_1^ .. z_{h_h}^, each `[pairs, D]` (z_1^ is the subgoal the
    /// high level hands down).
    pub cem: Vec<Latents>,
}

/// Runs the diagnostic on `pairs` trajectories of `ds` (an empirical solver's bank drawn from
/// `ds` too).
pub fn forecast(wm: &mut dyn WorldModel, ds: &Dataset, spec: &ForecastSpec) -> Result<Forecast> {
    Ok(forecast_latents(wm, ds, ds, spec)?.0)
}

/// The stage geometry of a diagnostic: h_h stages of `stage_steps` env steps, each `tokens`
/// action blocks.
#[derive(Clone, Copy)]
struct Stages {
    h_h: usize,
    stage_steps: usize,
    tokens: usize,
}

/// Checks that the spec fits the model (a high level; d split into whole action blocks per
/// stage, within the macro encoder's length; an empirical bank of the stage's length).
fn stages(spec: &ForecastSpec, cfg: &crate::model::config::ModelConfig) -> Result<Stages> {
    spec.high.validate("high-level planner")?;
    if spec.pairs == 0 {
        return Err(Error::config("the diagnostic needs at least 1 trajectory pair (pairs = 0)"));
    }
    let high = cfg.high.as_ref().ok_or_else(|| Error::input("the forecast diagnostic needs high-level weights (p_hi and g): load a Hi-LeWM file"))?;
    let (h_h, d, fs) = (spec.high.horizon, spec.offset, cfg.frameskip);
    if h_h == 0 || d == 0 || !d.is_multiple_of(h_h) || !(d / h_h).is_multiple_of(fs) {
        return Err(Error::config(format!("offset d = {d} must split into h_h = {h_h} stages of whole action blocks (d / h_h a multiple of frameskip {fs})")));
    }
    let stage_steps = d / h_h;
    let tokens = stage_steps / fs;
    if tokens > high.macro_encoder.max_seq_len {
        return Err(Error::config(format!("a stage of {stage_steps} env steps is {tokens} blocks, over the macro encoder's max_seq_len {}", high.macro_encoder.max_seq_len)));
    }
    if let SolverConfig::Empirical(e) = &spec.high.solver {
        if e.chunk_len != tokens {
            return Err(Error::config(format!("empirical chunk_len {} must equal the stage's {tokens} blocks (d / h_h / frameskip)", e.chunk_len)));
        }
    }
    Ok(Stages { h_h, stage_steps, tokens })
}

/// The true latents z_0 .. z_{h_h} of the pairs, each [n, D].
fn true_latents(wm: &mut dyn WorldModel, ds: &Dataset, eps: &[EvalEpisode], st: Stages) -> Result<Vec<Latents>> {
    let renderer = Renderer::new(wm.config().encoder.image_size())?;
    (0..=st.h_h)
        .map(|k| {
            let states: Vec<_> = eps.iter().map(|e| ds.state(e.row + k * st.stage_steps)).collect();
            wm.encode(&PushtBatch::render(&renderer, &states))
        })
        .collect()
}

/// The true macros g(z-scored stage actions), row (pair * h_h + stage), each `latent_dim` wide.
fn true_macros(wm: &mut dyn WorldModel, ds: &Dataset, eps: &[EvalEpisode], st: Stages, stats: &ActionStats) -> Result<Vec<f32>> {
    let (n, a, fs) = (eps.len(), wm.config().action_dim, wm.config().frameskip);
    let mut chunks = Vec::with_capacity(n * st.h_h * st.stage_steps * a);
    for e in eps {
        for k in 0..st.h_h {
            let row = e.row + k * st.stage_steps;
            let span = ds.action_span(row, st.stage_steps).ok_or_else(|| Error::input(format!("dataset row {row}: no {}-step action span", st.stage_steps)))?;
            chunks.extend(span.iter().enumerate().map(|(j, v)| (v - stats.mean[j % a]) / stats.std[j % a]));
        }
    }
    let shape = ChunkShape { batch: n * st.h_h, max_len: st.tokens, dim: fs * a };
    wm.encode_macros(&chunks, &vec![st.tokens as u32; n * st.h_h], shape)
}

/// Per stage, the MSE of the predictions from the true macros: teacher-forced (one step from
/// each true latent) and open-loop (every stage from z_0).
fn true_macro_errors(wm: &mut dyn WorldModel, z: &[Latents], macros: &[f32], h_h: usize) -> Result<(Vec<f64>, Vec<f64>)> {
    let (n, dl) = (z[0].rows, macros.len() / (z[0].rows * h_h));
    let mut teacher_forced = Vec::with_capacity(h_h);
    for k in 0..h_h {
        let m: Vec<f32> = (0..n).flat_map(|p| macros[(p * h_h + k) * dl..(p * h_h + k + 1) * dl].iter().copied()).collect();
        let pred = wm.high_rollout(&z[k], &m, CandShape { envs: n, cands: 1, horizon: 1, dim: dl })?;
        teacher_forced.push(mse(&pred.data, &z[k + 1].data));
    }
    let pred = wm.high_rollout(&z[0], macros, CandShape { envs: n, cands: 1, horizon: h_h, dim: dl })?;
    let open_loop = (0..h_h)
        .map(|k| {
            let p: Vec<f32> = (0..n).flat_map(|i| pred.row(i * h_h + k).iter().copied()).collect();
            mse(&p, &z[k + 1].data)
        })
        .collect();
    Ok((teacher_forced, open_loop))
}

/// The waypoints of the high level's plan from z_0 toward the true final latent (an empirical
/// solver's bank drawn from `bank`).
fn cem_waypoints(wm: &mut dyn WorldModel, spec: &ForecastSpec, bank: &Dataset, z: &[Latents], stats: &ActionStats) -> Result<Vec<Latents>> {
    let (h_h, n) = (spec.high.horizon, z[0].rows);
    let bank = match spec.high.solver.macro_bank() {
        Some((entries, chunk_len)) => {
            let bank_spec = BankSpec { entries, stages: h_h, chunk_len, frameskip: wm.config().frameskip };
            let mut rng = stream(spec.seed, Purpose::Bank, 0);
            Some(Arc::new(build_bank(wm, &DatasetActions(bank), bank_spec, stats, &mut rng)?))
        }
        None => None,
    };
    let mut planner = HighLevel::new(wm, spec.high.clone(), bank, spec.seed)?;
    planner.reset(&(0..n as u64).collect::<Vec<_>>())?;
    let plan = planner.plan(wm, &z[0], &z[h_h])?;
    planner.waypoints(wm, &z[0], &plan, h_h)
}

/// `forecast`, with the latents it computed; an empirical solver's macro bank is drawn from
/// `bank` (the training split, so that a held-out pair's own macro-actions are not in it).
pub fn forecast_latents(wm: &mut dyn WorldModel, ds: &Dataset, bank: &Dataset, spec: &ForecastSpec) -> Result<(Forecast, ForecastLatents)> {
    let st = stages(spec, wm.config())?;
    let need = super::memory::high_need(&spec.high, spec.pairs, wm);
    super::memory::check_needs("the diagnostic", &[need], super::memory::available_bytes())?;
    let eps = sample_eval_episodes(ds, spec.offset, spec.pairs, spec.seed, false)?;
    let stats = action_stats(wm, ds)?;
    let z = true_latents(wm, ds, &eps, st)?;
    let macros = true_macros(wm, ds, &eps, st, &stats)?;
    let (teacher_forced, open_loop_true) = true_macro_errors(wm, &z, &macros, st.h_h)?;
    let way = cem_waypoints(wm, spec, bank, &z, &stats)?;
    let open_loop_cem = way.iter().zip(&z[1..]).map(|(p, t)| mse(&p.data, &t.data)).collect();
    let solver = spec.high.solver.kind_name().to_string();
    let f = Forecast { offset: spec.offset, stages: st.h_h, pairs: eps.len(), seed: spec.seed, solver, teacher_forced, open_loop_true, open_loop_cem };
    Ok((f, ForecastLatents { rows: eps.iter().map(|e| e.row).collect(), stage_steps: st.stage_steps, truth: z, cem: way }))
}

/// The forecast table in markdown, with the paper's numbers where they apply (d = 50,
/// h_h = 2, Gaussian CEM).
pub fn markdown(f: &Forecast) -> String {
    let paper = f.offset == 50 && f.stages == 2 && f.solver == "gaussian";
    let mut s = format!(
        "High-level forecast diagnostic: d = {}, h_h = {}, {} pairs (seed {}), {} high-level CEM; per-dimension MSE{}\n\n",
        f.offset,
        f.stages,
        f.pairs,
        f.seed,
        f.solver,
        if paper { " (paper in brackets)" } else { "" }
    );
    s.push_str("| | teacher-forced | open-loop true | open-loop CEM |\n|---|---|---|---|\n");
    for k in 0..f.stages {
        let cell = |v: &[f64], p: &[f64; 2]| if paper { format!("{:.4} ({:.3})", v[k], p[k]) } else { format!("{:.4}", v[k]) };
        s.push_str(&format!(
            "| stage {} MSE | {} | {} | {} |\n",
            k + 1,
            cell(&f.teacher_forced, &PAPER_TEACHER_FORCED),
            cell(&f.open_loop_true, &PAPER_OPEN_LOOP_TRUE),
            cell(&f.open_loop_cem, &PAPER_OPEN_LOOP_CEM)
        ));
    }
    s
}
