//! Replanning schedules of every policy (docs/planning.md sections 3, 4, 6, 8), pinned with a
//! stub WorldModel that logs every call.
use crate::stub;

use hilewm::backend::Latents;
use hilewm::model::config::ActionStats;
use hilewm::plan::config::{default_stage_duration, BankSampling, CemConfig, EmpiricalConfig, HighConfig, HighSolver, LowConfig};
use hilewm::plan::empirical::MacroBank;
use hilewm::plan::policy::{Episodes, Flat, HighLevel, LowLevel, Online, Policy, Staged, Targets};
use std::collections::BTreeSet;
use std::sync::Arc;
use stub::{Call, Stub};

const ENVS: usize = 2;

fn stats() -> ActionStats {
    ActionStats { mean: vec![0.5, -1.0], std: vec![2.0, 3.0] }
}

fn low_cfg(h: usize, r: usize) -> LowConfig {
    LowConfig::new(h, r, CemConfig::new(12, 3, 4))
}

fn high_cfg(h: usize, replan: usize) -> HighConfig {
    HighConfig { horizon: h, replan_every: replan, warm_start: true, warm_shift: 1, follow_new_subgoal: false, solver: HighSolver::Gaussian(CemConfig::new(10, 2, 3)) }
}

fn low(wm: &Stub, h: usize, r: usize) -> LowLevel {
    LowLevel::new(wm, low_cfg(h, r), stats(), 42).unwrap()
}

fn episodes(wm: &Stub) -> Episodes {
    Episodes::new(wm.latents(ENVS, -3.0), vec![0, 1]).unwrap()
}

/// What happened at one env step.
struct Step {
    observed: bool,
    calls: Vec<Call>,
    actions: Vec<f32>,
}

fn run(p: &mut dyn Policy, wm: &mut Stub, ep: &Episodes, steps: usize) -> Vec<Step> {
    p.reset(wm, ep).unwrap();
    wm.take();
    let obs = wm.latents(ENVS, 7.0);
    (0..steps)
        .map(|s| {
            let observed = p.needs_observation(s);
            let actions = p.act(wm, s, observed.then_some(&obs)).unwrap();
            assert_eq!(actions.len(), ENVS * 2);
            Step { observed, calls: wm.take(), actions }
        })
        .collect()
}

fn observed(log: &[Step]) -> BTreeSet<usize> {
    (0..log.len()).filter(|&s| log[s].observed).collect()
}

/// Steps with low-level (or high-level) cost calls, with each step's low-level targets.
fn low_steps(log: &[Step]) -> Vec<(usize, Vec<&Latents>)> {
    log.iter()
        .enumerate()
        .filter_map(|(s, st)| {
            let g: Vec<&Latents> = st.calls.iter().filter_map(|c| if let Call::Low { goal, .. } = c { Some(goal) } else { None }).collect();
            (!g.is_empty()).then_some((s, g))
        })
        .collect()
}

fn high_steps(log: &[Step]) -> BTreeSet<usize> {
    (0..log.len()).filter(|&s| log[s].calls.iter().any(|c| matches!(c, Call::High { .. }))).collect()
}

fn first_low_candidate(st: &Step) -> &Vec<Vec<f32>> {
    st.calls.iter().find_map(|c| if let Call::Low { first, .. } = c { Some(first) } else { None }).unwrap()
}

fn set(v: impl IntoIterator<Item = usize>) -> BTreeSet<usize> {
    v.into_iter().collect()
}

#[test]
fn flat_replans_every_r_blocks_toward_the_goal() {
    let mut wm = Stub::new();
    let ep = episodes(&wm);
    for (h, r, want) in [(5, 5, set([0, 25])), (5, 1, set((0..50).step_by(5))), (10, 5, set([0, 25]))] {
        let mut p = Flat::new(low(&wm, h, r));
        let log = run(&mut p, &mut wm, &ep, 50);
        assert_eq!(observed(&log), want, "h {h} r {r}");
        let ls = low_steps(&log);
        assert_eq!(set(ls.iter().map(|x| x.0)), want);
        for (_, goals) in &ls {
            assert_eq!(goals.len(), 3, "one cost call per CEM iteration, all envs together");
            assert!(goals.iter().all(|g| **g == ep.goals));
        }
        assert!(high_steps(&log).is_empty());
        assert_eq!(p.counts().low_solves, want.len());
    }
}

#[test]
fn flat_actions_are_denormalized_and_not_clipped() {
    let mut wm = Stub::new();
    wm.low_optimum = 2.0;
    let ep = episodes(&wm);
    let mut cfg = low_cfg(1, 1);
    cfg.cem = CemConfig::new(300, 30, 30);
    let mut p = Flat::new(LowLevel::new(&wm, cfg, stats(), 1).unwrap());
    let log = run(&mut p, &mut wm, &ep, 10);
    for st in &log {
        for e in 0..ENVS {
            let (x, y) = (st.actions[e * 2], st.actions[e * 2 + 1]);
            assert!((x - 4.5).abs() < 0.1 && (y - 5.0).abs() < 0.15, "a = 2.0 * std + mean: {x} {y}");
        }
    }
}

#[test]
fn probes_are_the_plan_then_the_best_candidate_of_spaced_iterations() {
    let mut wm = Stub::new();
    wm.low_optimum = 1.0;
    let ep = episodes(&wm);
    let st = stats();
    // The stub's cost of an env-action plan: squared distance of its normalized values to 1.0.
    let cost = |plan: &[f32]| -> f32 { plan.iter().enumerate().map(|(i, a)| ((a - st.mean[i % 2]) / st.std[i % 2] - 1.0).powi(2)).sum() };
    for (k, iters) in [(2, vec![0, 2]), (1, vec![2]), (5, vec![0, 1, 2])] {
        let mut p = Flat::new(low(&wm, 2, 2)); // 3 CEM iterations a solve
        p.low().set_probes(k);
        p.reset(&mut wm, &ep).unwrap();
        wm.take();
        let obs = wm.latents(ENVS, 7.0);
        let mut executed = vec![Vec::new(); ENVS];
        for s in 0..10 {
            let a = p.act(&mut wm, s, Some(&obs)).unwrap();
            for e in 0..ENVS {
                executed[e].extend_from_slice(&a[e * 2..e * 2 + 2]);
            }
        }
        let probes = p.low().take_probes().expect("a solve at step 0");
        assert!(p.low().take_probes().is_none(), "taken once");
        assert_eq!((probes.envs(), probes.per_env, probes.steps, probes.action_dim), (ENVS, 1 + iters.len(), 10, 2), "k {k}");
        let calls = wm.take();
        let firsts: Vec<&Vec<Vec<f32>>> = calls.iter().filter_map(|c| if let Call::Low { first, .. } = c { Some(first) } else { None }).collect();
        assert_eq!(firsts.len(), 3);
        for e in 0..ENVS {
            assert_eq!(probes.plan(e, 0), &executed[e][..], "probe 0 is the plan the env executed (h = r)");
            for (p, &it) in iters.iter().enumerate() {
                // Candidate 0 of an iteration is its mean: the iteration's best costs no more.
                let mean: Vec<f32> = firsts[it][e].iter().enumerate().map(|(i, v)| v * st.std[i % 2] + st.mean[i % 2]).collect();
                assert!(cost(probes.plan(e, p + 1)) <= cost(&mean) + 1e-4, "k {k} probe {} of iteration {it}", p + 1);
            }
        }
    }
    let mut p = Flat::new(low(&wm, 2, 2));
    p.reset(&mut wm, &ep).unwrap();
    let obs = wm.latents(ENVS, 7.0);
    p.act(&mut wm, 0, Some(&obs)).unwrap();
    assert!(p.low().take_probes().is_none(), "no probes unless asked for");
}

#[test]
fn flat_warm_start_is_the_shifted_plan() {
    let mut wm = Stub::new();
    let ep = episodes(&wm);
    for warm in [true, false] {
        let mut cfg = low_cfg(3, 1);
        cfg.warm_start = warm;
        let mut p = Flat::new(LowLevel::new(&wm, cfg, stats(), 1).unwrap());
        let log = run(&mut p, &mut wm, &ep, 10);
        let c0 = first_low_candidate(&log[0]);
        assert!(c0.iter().all(|c| c.iter().all(|&v| v == 0.0)), "first solve starts from zeros");
        let c5 = first_low_candidate(&log[5]);
        for c in c5 {
            assert_eq!(c.len(), 30);
            assert!(c[20..].iter().all(|&v| v == 0.0), "padding block");
            assert_eq!(c[..20].iter().any(|&v| v != 0.0), warm);
        }
    }
}

#[test]
fn online_high_every_h_replan_low_only_when_its_buffer_empties() {
    let mut wm = Stub::new();
    let ep = episodes(&wm);
    let high = HighLevel::new(&wm, high_cfg(2, 3), None, 42).unwrap();
    let mut p = Online::new(high, low(&wm, 2, 1));
    let log = run(&mut p, &mut wm, &ep, 30);
    let highs = set((0..30).step_by(3));
    let lows = set((0..30).step_by(5));
    assert_eq!(high_steps(&log), highs);
    assert_eq!(observed(&log), highs.union(&lows).copied().collect());
    for (s, goals) in low_steps(&log) {
        assert!(lows.contains(&s));
        // The subgoal of the latest high-level replan (the quirk: replans at 6, 12, ... are
        // never acted on), z_1^ of its first macro, per env.
        let index = s / 3;
        for g in goals {
            for e in 0..ENVS {
                assert!(g.row(e).iter().all(|&v| v == Stub::waypoint_value(index, 0, e)), "step {s}");
            }
        }
    }
    for st in &log {
        for c in &st.calls {
            if let Call::Rollout { shape, .. } = c {
                assert_eq!((shape.cands, shape.horizon), (1, 1), "only the first macro is rolled out");
            }
            if let Call::High { goal, .. } = c {
                assert_eq!(*goal, ep.goals);
            }
        }
    }
    // The low level keeps its warm start across high-level replans.
    let c5 = first_low_candidate(&log[5]);
    assert!(c5.iter().all(|c| c[..10].iter().any(|&v| v != 0.0) && c[10..].iter().all(|&v| v == 0.0)));
    assert_eq!(p.counts().high_solves, 10);
    assert_eq!(p.counts().low_solves, 6);
}

#[test]
fn online_follow_new_subgoal_option_replans_low_at_each_high_replan() {
    let mut wm = Stub::new();
    let ep = episodes(&wm);
    let mut hc = high_cfg(2, 3);
    hc.follow_new_subgoal = true;
    let mut p = Online::new(HighLevel::new(&wm, hc, None, 42).unwrap(), low(&wm, 2, 1));
    let log = run(&mut p, &mut wm, &ep, 30);
    let ls = low_steps(&log);
    assert_eq!(set(ls.iter().map(|x| x.0)), set((0..30).step_by(3)));
    for (s, goals) in ls {
        assert!(goals[0].row(1).iter().all(|&v| v == Stub::waypoint_value(s / 3, 0, 1)));
    }
}

#[test]
fn online_high_warm_start_is_the_plan_shifted_by_one_macro() {
    let mut wm = Stub::new();
    let ep = episodes(&wm);
    for warm in [true, false] {
        let mut hc = high_cfg(2, 5);
        hc.warm_start = warm;
        let mut p = Online::new(HighLevel::new(&wm, hc, None, 42).unwrap(), low(&wm, 2, 1));
        let log = run(&mut p, &mut wm, &ep, 10);
        let first_high = |st: &Step| st.calls.iter().find_map(|c| if let Call::High { first, .. } = c { Some(first.clone()) } else { None }).unwrap();
        assert!(first_high(&log[0]).iter().all(|c| c.iter().all(|&v| v == 0.0)));
        for c in first_high(&log[5]) {
            assert_eq!(c.len(), 16);
            assert!(c[8..].iter().all(|&v| v == 0.0), "shifted by one macro, zero-padded");
            assert_eq!(c[..8].iter().any(|&v| v != 0.0), warm);
        }
    }
}

#[test]
fn staged_plans_once_and_switches_targets_at_stage_boundaries() {
    let mut wm = Stub::new();
    let ep = episodes(&wm);
    let high = HighLevel::new(&wm, high_cfg(2, 5), None, 42).unwrap();
    let mut p = Staged::new(Targets::Planned(high), low(&wm, 2, 1), 23).unwrap();
    let log = run(&mut p, &mut wm, &ep, 60);
    assert_eq!(high_steps(&log), set([0]), "high level runs once");
    let rollouts: Vec<_> = log.iter().flat_map(|s| s.calls.iter()).filter_map(|c| if let Call::Rollout { shape, .. } = c { Some(*shape) } else { None }).collect();
    assert_eq!(rollouts.len(), 1);
    assert_eq!(rollouts[0].horizon, 2, "the whole plan is rolled out to targets");
    // Stage change at 23 clears the buffer mid-block: replans at 0,5,..,20 then 23,28,...
    let want = set([0, 5, 10, 15, 20, 23, 28, 33, 38, 43, 48, 53, 58]);
    assert_eq!(observed(&log), want);
    for (s, goals) in low_steps(&log) {
        assert!(want.contains(&s));
        let k = if s < 23 { 0 } else { 1 };
        assert!(goals.iter().all(|g| (0..ENVS).all(|e| g.row(e).iter().all(|&v| v == Stub::waypoint_value(0, k, e)))), "step {s}");
    }
    // The stage change also drops the warm start; within a stage it is kept.
    assert!(first_low_candidate(&log[23]).iter().all(|c| c.iter().all(|&v| v == 0.0)));
    assert!(first_low_candidate(&log[28]).iter().all(|c| c[..10].iter().any(|&v| v != 0.0)));
    assert!(first_low_candidate(&log[20]).iter().all(|c| c[..10].iter().any(|&v| v != 0.0)));
}

#[test]
fn staged_last_target_stays_active_until_the_budget_ends() {
    let mut wm = Stub::new();
    let ep = episodes(&wm);
    let high = HighLevel::new(&wm, high_cfg(3, 5), None, 42).unwrap();
    let mut p = Staged::new(Targets::Planned(high), low(&wm, 1, 1), 10).unwrap();
    assert_eq!((p.stage_at(9, 3), p.stage_at(10, 3), p.stage_at(29, 3), p.stage_at(95, 3)), (0, 1, 2, 2));
    let log = run(&mut p, &mut wm, &ep, 50);
    for (s, goals) in low_steps(&log) {
        let k = (s / 10).min(2);
        assert!(goals[0].row(0).iter().all(|&v| v == Stub::waypoint_value(0, k, 0)), "step {s}");
    }
    assert_eq!(observed(&log), set((0..50).step_by(5)));
    assert_eq!(default_stage_duration(50, 2), 25);
    assert_eq!(default_stage_duration(75, 2), 38);
    assert_eq!(default_stage_duration(50, 3), 17);
    assert_eq!(default_stage_duration(25, 1), 25);
}

#[test]
fn oracle_uses_the_given_waypoints_with_the_staged_schedule() {
    let mut wm = Stub::new();
    let mut ep = episodes(&wm);
    let mut p = Staged::new(Targets::Oracle, low(&wm, 2, 2), 25).unwrap();
    assert!(p.reset(&mut wm, &ep).unwrap_err().to_string().contains("waypoint"));
    ep.waypoints = Some(vec![wm.latents(ENVS, 11.0), wm.latents(ENVS, 22.0)]);
    let log = run(&mut p, &mut wm, &ep, 60);
    assert!(high_steps(&log).is_empty());
    assert_eq!(observed(&log), set([0, 10, 20, 25, 35, 45, 55]));
    for (s, goals) in low_steps(&log) {
        let want = if s < 25 { 11.0 } else { 22.0 };
        assert!(goals[0].data.iter().all(|&v| v == want), "step {s}");
    }
    ep.waypoints = Some(vec![wm.latents(1, 11.0)]);
    let e = p.reset(&mut wm, &ep).err().unwrap().to_string();
    assert!(e.contains("oracle waypoints: expected shape [2, 32], got [1, 32]"), "{e}");
}

fn bank(wm: &Stub, stages: usize) -> Arc<MacroBank> {
    let dl = wm.cfg.high.as_ref().unwrap().macro_encoder.latent_dim;
    let n = 16;
    Arc::new(MacroBank::new(n, stages, dl, (0..n * stages * dl).map(|v| (v % 13) as f32 * 0.1).collect()).unwrap())
}

fn empirical_cfg(h: usize, replan: usize) -> HighConfig {
    let e = EmpiricalConfig { samples: 20, iterations: 3, topk: 4, lambda_res: 0.1, bank_size: 16, chunk_len: 5, sampling: BankSampling::Sequence };
    HighConfig { solver: HighSolver::Empirical(e), ..high_cfg(h, replan) }
}

#[test]
fn hilewm_c_online_and_staged_run_with_a_bank_and_are_seeded() {
    let mut wm = Stub::new();
    let ep = episodes(&wm);
    let b = bank(&wm, 2);
    let mut run_once = |seed: u64| {
        let high = HighLevel::new(&wm, empirical_cfg(2, 5), Some(b.clone()), seed).unwrap();
        let mut p = Online::new(high, LowLevel::new(&wm, low_cfg(2, 1), stats(), seed).unwrap());
        let log = run(&mut p, &mut wm, &ep, 20);
        assert_eq!(high_steps(&log), set([0, 5, 10, 15]));
        // No warm start: candidate 0 of every high-level call is a pure bank entry.
        for st in &log {
            for c in &st.calls {
                if let Call::High { first, .. } = c {
                    assert!(first.iter().all(|c0| (0..b.entries).any(|i| b.data[i * 16..(i + 1) * 16] == c0[..])));
                }
            }
        }
        log.into_iter().map(|s| s.actions).collect::<Vec<_>>()
    };
    let a = run_once(42);
    assert_eq!(a, run_once(42));
    assert_ne!(a, run_once(43));
    let high = HighLevel::new(&wm, empirical_cfg(2, 5), Some(b.clone()), 42).unwrap();
    let mut p = Staged::new(Targets::Planned(high), low(&wm, 2, 1), 25).unwrap();
    let log = run(&mut p, &mut wm, &ep, 50);
    assert_eq!(high_steps(&log), set([0]));
}

#[test]
fn bad_use_and_bad_config_are_clear_errors() {
    let mut wm = Stub::new();
    let ep = episodes(&wm);
    let mut p = Flat::new(low(&wm, 2, 1));
    assert!(p.act(&mut wm, 0, None).unwrap_err().to_string().contains("before reset"));
    p.reset(&mut wm, &ep).unwrap();
    assert!(p.act(&mut wm, 0, None).unwrap_err().to_string().contains("needs the current observation"));
    p.reset(&mut wm, &ep).unwrap();
    let obs = wm.latents(ENVS, 0.0);
    assert!(p.act(&mut wm, 1, Some(&obs)).unwrap_err().to_string().contains("expected step 0"));
    let bad_goal = Episodes::new(Latents::new(2, 3, vec![0.0; 6]).unwrap(), vec![0, 1]).unwrap();
    let e = p.reset(&mut wm, &bad_goal).err().unwrap().to_string();
    assert!(e.contains("goal latents: expected shape [2, 32], got [2, 3]"), "{e}");
    let e = Episodes::new(wm.latents(2, 0.0), vec![0]).err().unwrap().to_string();
    assert!(e.contains("1 episode ids for 2 goal latents"), "{e}");

    let lewm = Stub::lewm_only();
    let e = HighLevel::new(&lewm, high_cfg(2, 5), None, 1).err().unwrap();
    assert!(e.to_string().contains("high-level weights"), "{e}");
    let e = HighLevel::new(&wm, empirical_cfg(2, 5), None, 1).err().unwrap();
    assert!(e.to_string().contains("macro bank"), "{e}");
    let e = HighLevel::new(&wm, empirical_cfg(3, 5), Some(bank(&wm, 2)), 1).err().unwrap();
    assert!(e.to_string().contains("h_h 3 exceeds"), "{e}");
    let mut hc = high_cfg(2, 5);
    hc.solver = HighSolver::Gaussian(CemConfig::new(5, 2, 9));
    assert!(HighLevel::new(&wm, hc, None, 1).err().unwrap().to_string().contains("top-k 9 exceeds samples 5"));
    let e = LowLevel::new(&wm, low_cfg(2, 1), ActionStats { mean: vec![0.0], std: vec![1.0] }, 1).err().unwrap().to_string();
    assert!(e.contains("action stats have 1 means / 1 stds, the model's actions are 2-D"), "{e}");
    let e = Staged::new(Targets::Oracle, low(&wm, 2, 1), 0).err().unwrap().to_string();
    assert!(e.contains("stage_duration must be >= 1 env step"), "{e}");
}
