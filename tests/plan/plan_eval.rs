//! The evaluation cell: presets, config overrides and validation, and the lockstep runner with
//! a stub env and stub WorldModel.
use crate::stub;

use hilewm::backend::Frames;
use hilewm::eval::presets::{find, names, FLAT_ROWS, HIER_ROWS};
use hilewm::eval::{mean_std, run_batch, run_batch_with, summarize, BatchTiming, CellConfig, EnvBatch, EpisodeRecord, GoalStatus, RunOptions, Variant};
use hilewm::model::config::ActionStats;
use hilewm::plan::config::{CemConfig, HighSolver, LowConfig};
use hilewm::plan::policy::{Episodes, Flat, LowLevel};
use stub::Stub;

#[test]
fn every_preset_resolves_and_validates_for_its_variants() {
    let all = names();
    assert_eq!(all.len(), 6 + HIER_ROWS.len() + FLAT_ROWS.len());
    for n in &all {
        let p = find(n).unwrap();
        let flat = p.cell(Variant::Flat).unwrap();
        flat.validate().unwrap();
        assert_eq!(flat.budget(), 2 * p.d());
        if n.contains("-flat-") {
            assert!(p.cell(Variant::Hilewm).unwrap_err().to_string().contains("flat-LeWM row"));
            continue;
        }
        for v in [Variant::Hilewm, Variant::HilewmC, Variant::Oracle] {
            let c = p.cell(v).unwrap();
            c.validate().unwrap_or_else(|e| panic!("{n} {v:?}: {e}"));
        }
    }
    let p = find("pusht-d50-staged").unwrap();
    let c = p.cell(Variant::HilewmC).unwrap();
    assert!(c.staged);
    assert_eq!((c.low.horizon, c.low.receding, c.low.cem.samples, c.low.cem.topk), (2, 1, 900, 150));
    let h = c.high.as_ref().unwrap();
    assert_eq!((h.horizon, h.replan_every), (2, 5));
    match &h.solver {
        HighSolver::Empirical(e) => assert_eq!((e.samples, e.iterations, e.topk, e.bank_size, e.lambda_res), (1500, 40, 10, 65_536, 0.2)),
        _ => panic!("hilewm-c is empirical"),
    }
    assert_eq!(c.stage_duration(), 25);
    assert_eq!(p.paper(Variant::HilewmC), Some(64.0));
    let d50 = find("pusht-d50").unwrap();
    assert_eq!(d50.paper(Variant::Hilewm), Some(38.7));
    assert_eq!(d50.paper(Variant::Flat), Some(52.7));
    let f = d50.cell(Variant::Flat).unwrap();
    assert_eq!((f.low.horizon, f.low.receding, f.low.cem), (5, 5, CemConfig::new(300, 30, 30)));
    let d75 = find("pusht-d75").unwrap().cell(Variant::Hilewm).unwrap();
    assert_eq!(d75.high.unwrap().horizon, 2, "best d=75 online row has h_h 2");
    assert!(find("pusht-d40").unwrap_err().to_string().contains("unknown preset 'pusht-d40'"));
    assert!(Variant::parse("hilewm-x").unwrap_err().to_string().contains("unknown variant"));
}

#[test]
fn overrides_by_toml_and_flags_and_bad_configs() {
    let c = find("pusht-d25").unwrap().cell(Variant::Hilewm).unwrap();
    let sets = CellConfig::parse_sets(&["episodes=10".into(), "low.cem.samples=64".into(), "low.cem.topk=8".into(), "high.solver.topk=4".into(), "seed=7".into()]).unwrap();
    let o = c.with_overrides(&sets).unwrap();
    assert_eq!((o.episodes, o.low.cem.samples, o.seed), (10, 64, 7));
    o.validate().unwrap();
    let t: toml::Table = toml::from_str("staged = true\n[low]\nreceding = 2\n").unwrap();
    let o2 = c.with_overrides(&t).unwrap();
    assert!(o2.staged && o2.low.receding == 2 && o2.low.horizon == 2);
    let bad = c.with_overrides(&CellConfig::parse_sets(&["low.cem.topk=900".into()]).unwrap()).unwrap();
    assert!(bad.validate().unwrap_err().to_string().contains("top-k 900 exceeds samples 300"));
    let typo = c.with_overrides(&CellConfig::parse_sets(&["low.cem.sample=9".into()]).unwrap());
    assert!(typo.unwrap_err().to_string().contains("sample"));
    let mut flat = find("pusht-d25").unwrap().cell(Variant::Flat).unwrap();
    flat.staged = true;
    let e = flat.validate().unwrap_err().to_string();
    assert!(e.contains("staged execution needs a hierarchical variant"), "{e}");
    let mut h = c.clone();
    h.variant = Variant::HilewmC;
    assert!(h.validate().unwrap_err().to_string().contains("empirical"));
    h.variant = Variant::Flat;
    let e = h.validate().unwrap_err().to_string();
    assert!(e.contains("the flat variant takes no [high] config"), "{e}");
    let e = CellConfig::parse_sets(&["novalue".into()]).unwrap_err().to_string();
    assert!(e.contains("--set 'novalue' is not key=value"), "{e}");
}

/// E 1-D envs: each moves by its first action component; success once past its goal.
struct Line {
    pos: Vec<f32>,
    goal: Vec<f32>,
    observed: usize,
}

impl EnvBatch for Line {
    fn envs(&self) -> usize {
        self.pos.len()
    }
    fn observe(&mut self) -> hilewm::Result<Frames> {
        self.observed += 1;
        Ok(Frames { count: self.pos.len(), height: 1, width: 1, data: self.pos.iter().flat_map(|p| [*p as u8, 0, 0]).collect() })
    }
    fn step(&mut self, actions: &[f32]) -> hilewm::Result<()> {
        for (p, a) in self.pos.iter_mut().zip(actions.chunks(2)) {
            *p += a[0];
        }
        Ok(())
    }
    fn status(&self) -> Vec<GoalStatus> {
        self.pos.iter().zip(&self.goal).map(|(p, g)| GoalStatus { success: p >= g, pos_error: (g - p).abs() as f64, angle_error: 0.0 }).collect()
    }
}

/// Retiring solved episodes changes no outcome and no other episode's plans, only the work:
/// a solved env's candidates stop reaching the model and its final status is kept at success.
#[test]
fn retiring_solved_episodes_keeps_outcomes_and_saves_their_planning() {
    let run = |retire: bool| {
        let mut wm = Stub::new();
        wm.low_optimum = 0.0;
        let stats = ActionStats { mean: vec![1.0, 0.0], std: vec![0.01, 1.0] };
        let low = LowLevel::new(&wm, LowConfig::new(2, 2, CemConfig::new(64, 6, 8)), stats, 1).unwrap();
        let mut policy = Flat::new(low);
        let mut env = Line { pos: vec![0.0; 3], goal: vec![2.5, 6.5, 100.0], observed: 0 };
        let ep = Episodes::new(wm.latents(3, 0.0), vec![0, 1, 2]).unwrap();
        let opts = RunOptions { retire_solved: retire, ..Default::default() };
        let (res, t) = run_batch_with(&mut wm, &mut policy, &mut env, &ep, 20, opts, &mut |_, _| {}).unwrap();
        (res, t, wm.take())
    };
    let (all, t_all, log_all) = run(false);
    let (ret, t_ret, log_ret) = run(true);
    let firsts = |r: &[hilewm::eval::EnvOutcome]| r.iter().map(|o| o.first_success_step).collect::<Vec<_>>();
    assert_eq!(firsts(&all), vec![Some(3), Some(7), None]);
    assert_eq!(firsts(&ret), firsts(&all));
    // Solved envs keep their status at success (pos 3 against goal 2.5, pos 7 against 6.5);
    // without retirement they walk on to pos 20.
    assert!((ret[0].last.pos_error - 0.5).abs() < 0.05 && (all[0].last.pos_error - 17.5).abs() < 0.5, "{ret:?} {all:?}");
    assert!((ret[1].last.pos_error - 0.5).abs() < 0.05);
    assert_eq!(ret[2].last, all[2].last, "the unsolved env is untouched");
    // The first solve (step 0) scores all 3 envs in both runs; the second (step 10) only env 2,
    // with the very candidates it gets when nothing is retired.
    let lows = |log: Vec<stub::Call>| {
        log.into_iter()
            .filter_map(|c| match c {
                stub::Call::Low { first, shape, .. } => Some((shape.envs, first)),
                _ => None,
            })
            .collect::<Vec<_>>()
    };
    let (l_all, l_ret) = (lows(log_all), lows(log_ret));
    assert_eq!(l_all.len(), 12);
    assert_eq!(l_ret.len(), 12);
    for (i, ((n_all, f_all), (n_ret, f_ret))) in l_all.iter().zip(&l_ret).enumerate() {
        assert_eq!(*n_all, 3);
        if i < 6 {
            assert_eq!((n_ret, f_ret), (n_all, f_all));
        } else {
            assert_eq!((*n_ret, &f_ret[0]), (1, &f_all[2]), "call {i}");
        }
    }
    assert_eq!(t_all.counts.low_rollout_steps, 2 * 6 * 64 * 2);
    assert_eq!(t_ret.counts.low_rollout_steps, (6 * 64 * 2 * 3 + 6 * 64 * 2 + 1) / 3);
}

#[test]
fn runner_steps_the_budget_and_records_first_success() {
    let mut wm = Stub::new();
    wm.low_optimum = 0.0;
    // Normalized 0 maps to the mean 1.0: every env moves +1 per step.
    let stats = ActionStats { mean: vec![1.0, 0.0], std: vec![0.01, 1.0] };
    let low = LowLevel::new(&wm, LowConfig::new(2, 2, CemConfig::new(64, 6, 8)), stats, 1).unwrap();
    let mut policy = Flat::new(low);
    let mut env = Line { pos: vec![0.0; 3], goal: vec![2.5, 6.5, 100.0], observed: 0 };
    let ep = Episodes::new(wm.latents(3, 0.0), vec![0, 1, 2]).unwrap();
    let mut calls = vec![];
    let (res, t) = run_batch(&mut wm, &mut policy, &mut env, &ep, 20, &mut |s, k| calls.push((s, k))).unwrap();
    assert_eq!(calls.len(), 20);
    assert_eq!(env.observed, 2, "observations only at the two replans (steps 0 and 10)");
    assert_eq!(t.counts.low_solves, 2);
    assert_eq!(res[0].first_success_step, Some(3));
    assert_eq!(res[1].first_success_step, Some(7));
    assert_eq!(res[2].first_success_step, None);
    assert!((res[2].last.pos_error - 80.0).abs() < 0.5);
    assert_eq!(calls[6], (7, 2));
    let recs: Vec<EpisodeRecord> = res
        .iter()
        .enumerate()
        .map(|(i, r)| EpisodeRecord { episode: i, start_row: i, success: r.first_success_step.is_some(), first_success_step: r.first_success_step, final_pos_error: r.last.pos_error, final_angle_error: 0.0, plan_seconds: 0.0 })
        .collect();
    let s = summarize(&recs, &BatchTiming { steps: 20, wall_seconds: 2.0, ..t });
    assert_eq!(s.successes, 2);
    assert!((s.success_rate - 66.666).abs() < 0.01);
    assert_eq!(s.mean_first_success_step, Some(5.0));
    assert_eq!(s.wall_seconds_per_step, 0.1);
    let (m, sd) = mean_std(&[40.0, 50.0, 60.0]);
    assert!((m - 50.0).abs() < 1e-12 && (sd - 10.0).abs() < 1e-12);
}

#[test]
fn simulator_model_rollouts_are_the_env_itself() {
    use hilewm::backend::{CandShape, Latents, WorldModel};
    use hilewm::env::pusht::{PushT, Snapshot, State};
    use hilewm::eval::simulator::{goal_cost, latent, SimulatorModel, SIM_LATENT_DIM};
    let stats = ActionStats { mean: vec![0.1, -0.2], std: vec![0.5, 0.8] };
    let mut sim = SimulatorModel::new(stats.clone()).unwrap();
    assert_eq!((sim.config().latent_dim(), sim.config().block_dim(), sim.config().frameskip), (SIM_LATENT_DIM, 10, 5));
    // The agent starts under the block and pushes up into it, so contacts (and the block
    // motion carried between substeps) are part of what the rollout must reproduce.
    let mut env = PushT::new();
    for _ in 0..3 {
        env.step([0.0, -0.6]);
    }
    let ctx = Latents::new(1, SIM_LATENT_DIM, latent(&env.snapshot()).to_vec()).unwrap();
    let shape = CandShape { envs: 1, cands: 3, horizon: 2, dim: 10 };
    let acts: Vec<[f32; 2]> = (0..30).map(|i| [0.3 * ((i % 7) as f32 - 3.0) / 3.0, -0.9 + 0.05 * (i % 5) as f32]).collect();
    let cands: Vec<f32> = acts.iter().flat_map(|a| [(a[0] - 0.1) / 0.5, (a[1] + 0.2) / 0.8]).collect();
    let ends = sim.low_rollout(&ctx, &cands, shape).unwrap();
    let goal = Latents::new(1, SIM_LATENT_DIM, latent(&PushT::new().snapshot()).to_vec()).unwrap();
    let costs = sim.low_costs(&ctx, &goal, &cands, shape).unwrap();
    let mut moved = false;
    // The env itself, exactly: restored from the context latent (the f32 state the model is
    // given) and stepped with the de-normalized candidate actions, it ends where the rollout
    // does, bit for bit, and the cost is the success-test distance of that end.
    let z0 = ctx.row(0);
    let start = Snapshot { state: State(std::array::from_fn(|i| z0[i] as f64)), carried: [z0[7] as f64, z0[8] as f64, z0[9] as f64] };
    for n in 0..3 {
        let mut e = PushT::new();
        e.restore(&start);
        for c in cands[n * 20..(n + 1) * 20].chunks(2) {
            e.step([c[0] * stats.std[0] + stats.mean[0], c[1] * stats.std[1] + stats.mean[1]]);
        }
        let want = e.snapshot();
        assert_eq!(ends.row(n), &latent(&want)[..], "candidate {n}");
        assert_eq!(costs[n], goal_cost(goal.row(0), &want), "candidate {n}");
        // Against the env that was never rounded to f32 (the context latent is): the f32
        // rounding of the start and of the de-normalized actions moves the end by at most
        // 6.1e-5 (measured: one f32 step at these coordinates), so 1e-3 px (or rad, px/s).
        let mut f = env.clone();
        for a in &acts[n * 10..(n + 1) * 10] {
            f.step(*a);
        }
        moved |= (f.state().0[3] - env.state().0[3]).abs() > 1.0;
        for (j, (g, w)) in ends.row(n).iter().zip(latent(&f.snapshot())).enumerate() {
            assert!((g - w).abs() <= 1e-3, "candidate {n} value {j}: {g} vs {w}");
        }
    }
    assert!(moved, "the pushes move the block");
    // At the goal the cost is zero; one threshold away in position it is one.
    let at = env.snapshot();
    let mut g = latent(&at);
    assert!(goal_cost(&g, &at) < 1e-9, "zero up to the f32 rounding of the latent");
    g[0] += 20.0;
    assert!((goal_cost(&g, &at) - 1.0).abs() < 1e-5);
    // Frames and the high level are refused with a reason.
    let frames = Frames { count: 1, height: 28, width: 28, data: vec![0; 28 * 28 * 3] };
    assert!(sim.encode(&frames).unwrap_err().to_string().contains("observes states, not frames"));
    assert!(sim.high_costs(&ctx, &goal, &cands, shape).unwrap_err().to_string().contains("no high level"));
    let e = SimulatorModel::new(ActionStats { mean: vec![0.0, 0.0], std: vec![0.0, 1.0] }).err().unwrap().to_string();
    assert!(e.contains("the simulator model needs finite 2-D action stats with std > 0"), "{e}");
}

#[test]
fn simulator_latent_cost_is_the_encoders_distance_of_the_rendered_end_states() {
    use hilewm::backend::cpu::CpuBackend;
    use hilewm::backend::{CandShape, Latents, WorldModel};
    use hilewm::env::pusht::{PushT, Renderer};
    use hilewm::eval::simulator::{latent, SimulatorModel, SIM_LATENT_DIM};
    use hilewm::model::config::ModelConfig;
    use hilewm::model::init::random_params;
    use hilewm::model::load::{model_file, LoadedWeights};
    use hilewm::model::terminal_cost;
    let cfg = ModelConfig::tiny();
    let enc = || -> Box<dyn WorldModel> {
        let f = model_file(&cfg, &random_params(&cfg, 5), false).unwrap();
        Box::new(CpuBackend::new(&LoadedWeights::from_file(&f, cfg.clone()).unwrap(), 1).unwrap())
    };
    let stats = ActionStats { mean: vec![0.1, -0.2], std: vec![0.5, 0.8] };
    let mut plain = SimulatorModel::new(stats.clone()).unwrap();
    let mut sim = SimulatorModel::new(stats).unwrap().with_latent_cost(enc()).unwrap();
    assert!(sim.describe().details.iter().any(|(k, v)| k == "cost" && v.contains("latent distance")));
    let mut env = PushT::new();
    env.step([0.0, -0.6]);
    let ctx = Latents::new(2, SIM_LATENT_DIM, [latent(&env.snapshot()), latent(&PushT::new().snapshot())].concat()).unwrap();
    let goal = Latents::new(2, SIM_LATENT_DIM, [latent(&PushT::new().snapshot()), latent(&env.snapshot())].concat()).unwrap();
    let shape = CandShape { envs: 2, cands: 3, horizon: 2, dim: 10 };
    let cands: Vec<f32> = (0..2 * 3 * 2 * 10).map(|i| ((i * 37 % 19) as f32 - 9.0) / 6.0).collect();
    let costs = sim.low_costs(&ctx, &goal, &cands, shape).unwrap();
    // The same end states as the simulator's own rollout, scored as the model scores a prediction.
    let ends = plain.low_rollout(&ctx, &cands, shape).unwrap();
    let r = Renderer::new(cfg.encoder.image_size()).unwrap();
    let mut e = enc();
    let mut z_of = |z: &Latents| {
        let states: Vec<_> = (0..z.rows).map(|i| { let mut s = [0.0f64; 7]; s.iter_mut().zip(z.row(i)).for_each(|(o, v)| *o = *v as f64); hilewm::env::pusht::State(s) }).collect();
        e.encode(&hilewm::eval::pusht::PushtBatch::render(&r, &states)).unwrap()
    };
    let (ze, zg) = (z_of(&ends), z_of(&goal));
    for (i, c) in costs.iter().enumerate() {
        let want = terminal_cost(ze.row(i), zg.row(i / 3));
        assert!((c - want).abs() <= 1e-4 * (1.0 + want), "candidate {i}: {c} vs {want}");
    }
    assert!(costs.iter().any(|c| *c > 0.0));
}

#[test]
fn oracle_on_the_simulator_aims_at_the_datasets_own_states() {
    use hilewm::data::{sample_eval_episodes, Dataset};
    use hilewm::env::pusht::expert::{expert_episode, ExpertConfig};
    use hilewm::env::pusht::Snapshot;
    use hilewm::eval::run::{oracle_states, run_cell, EvalData, Planner, RunSpec};
    use hilewm::eval::simulator::{goal_cost, latent};
    let mut ds = Dataset::default();
    for e in 0..4 {
        ds.push_episode(e, &expert_episode(200 + e as u64, &ExpertConfig::default()).unwrap());
    }
    // d = 10 in h_h = 2 stages of 5 env steps: waypoint 1 is the dataset's state 5 steps after
    // the start, waypoint 2 the goal itself (10 steps on).
    let base = find("pusht-d25-staged").unwrap().cell(Variant::Oracle).unwrap();
    let sets: Vec<String> = ["offset=10", "episodes=3", "low.cem.samples=64", "low.cem.iterations=4", "low.cem.topk=8"].map(String::from).to_vec();
    let c = base.with_overrides(&CellConfig::parse_sets(&sets).unwrap()).unwrap();
    assert_eq!((c.stages(), c.stage_duration(), c.low.horizon, c.low.receding), (2, 5, 2, 1));
    let eps = sample_eval_episodes(&ds, 10, 3, c.seed, false).unwrap();
    let w = oracle_states(&c, &ds, &eps);
    assert_eq!((w.len(), w[0].len()), (2, 3));
    // The episode's own row `step` steps after its start, found by (episode, step) in the dataset.
    let along = |e: &hilewm::data::EvalEpisode, step: usize| {
        let row = (0..ds.rows()).find(|&r| ds.episode_idx[r] == e.episode && ds.step_idx[r] == e.step + step).unwrap();
        ds.state(row)
    };
    for (i, e) in eps.iter().enumerate() {
        assert_eq!(w[0][i], along(e, 5), "episode {i}: stage 1 aims 5 steps along its trajectory");
        assert_eq!(w[1][i], e.goal, "episode {i}: the last stage aims at the goal");
        assert_eq!(w[1][i], along(e, 10));
    }
    // A stage schedule longer than d stops at the goal rather than running past it.
    let long = c.with_overrides(&CellConfig::parse_sets(&["stage_duration=8".into()]).unwrap()).unwrap();
    assert!(oracle_states(&long, &ds, &eps)[1].iter().zip(&eps).all(|(s, e)| *s == e.goal));
    // Perfect subgoals on perfect dynamics: these short expert stretches are reached.
    let data = EvalData::new(ds.clone());
    let r = run_cell(&c, Planner::Simulator { scorer: None }, &data, &RunSpec::default(), &mut |_, _, _| {}).map(|r| r.0).unwrap();
    assert!(r.config.simulator && r.config.variant == Variant::Oracle && r.config.staged);
    let at_rest = |s| Snapshot { state: s, carried: [0.0; 3] };
    assert!(eps.iter().any(|e| goal_cost(&latent(&at_rest(e.goal)), &at_rest(e.start)) > 1.0), "some start is outside the success region");
    assert_eq!(r.summary.successes, 3, "{:?}", r.records);
    // 20 env steps at one 5-step block per solve, a solve restarting at the stage change (step 5
    // is also a block boundary): 4 solves of 4 iterations x 64 candidates x 2 blocks.
    assert_eq!(r.summary.low_rollout_steps, 4 * 4 * 64 * 2);
    // Variants that need a high level are refused, naming what the simulator can run.
    for v in [Variant::Hilewm, Variant::HilewmC] {
        let c = find("pusht-d25-staged").unwrap().cell(v).unwrap();
        let err = run_cell(&c, Planner::Simulator { scorer: None }, &data, &RunSpec::default(), &mut |_, _, _| {}).map(|r| r.0).unwrap_err().to_string();
        assert!(err.contains("no high level") && err.contains("oracle"), "{err}");
    }
}

#[test]
fn solver_presets_resolve_and_swap_only_the_low_solver() {
    use hilewm::eval::presets::solver_names;
    use hilewm::plan::config::LowSolver;
    for n in solver_names() {
        let p = find(&n).unwrap();
        assert_eq!(p.paper(Variant::Flat), None, "the paper ran CEM only");
        for v in [Variant::Flat, Variant::Hilewm, Variant::HilewmC, Variant::Oracle] {
            let c = p.cell(v).unwrap();
            c.validate().unwrap_or_else(|e| panic!("{n} {v:?}: {e}"));
            let base = find(n.rsplit_once('-').unwrap().0).unwrap().cell(v).unwrap();
            assert_eq!((c.low.horizon, c.low.receding, &c.high), (base.low.horizon, base.low.receding, &base.high), "{n} {v:?}");
            assert_eq!(c.low.solver, if n.ends_with("icem") { LowSolver::Icem } else { LowSolver::Mppi });
        }
    }
    let i = find("pusht-d25-icem").unwrap().cell(Variant::Flat).unwrap();
    assert_eq!((i.low.horizon, i.low.receding, i.low.icem.as_ref().unwrap().samples), (5, 5, 300));
    // The high level takes iCEM or MPPI by kind; hilewm-c stays empirical.
    let h = find("pusht-d25").unwrap().cell(Variant::Hilewm).unwrap();
    let o = h.with_overrides(&CellConfig::parse_sets(&["high.solver.kind=icem".into(), "high.solver.beta=1.0".into()]).unwrap()).unwrap();
    o.validate().unwrap();
    assert!(matches!(&o.high.as_ref().unwrap().solver, HighSolver::Icem(c) if c.beta == 1.0 && c.samples == 900));
    let hc = find("pusht-d25").unwrap().cell(Variant::HilewmC).unwrap();
    let bad = hc.with_overrides(&CellConfig::parse_sets(&["high.solver.kind=mppi".into()]).unwrap());
    assert!(bad.is_err() || bad.unwrap().validate().is_err(), "hilewm-c needs the empirical solver");
    // A CEM cell's hash form is as before (no new keys), so results-file hashes do not move.
    let flat = find("pusht-d25").unwrap().cell(Variant::Flat).unwrap();
    let json = flat.hash_form().to_string();
    for k in ["solver", "icem", "mppi", "action_bounds"] {
        assert!(!json.contains(k), "{k} in {json}");
    }
}
