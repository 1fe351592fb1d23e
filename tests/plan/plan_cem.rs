//! Gaussian CEM semantics on analytic costs (docs/planning.md section 2).
use hilewm::backend::CandShape;
use hilewm::plan::cem::{gaussian, refit, shift_plan, PlanShape};
use hilewm::plan::config::{CemConfig, HighConfig, LowConfig};
use hilewm::plan::rng::{stream, streams, Purpose};
use hilewm::Result;
use rand::Rng;
use rand_distr::StandardNormal;

/// Sum of squares to a per-env center: a bowl with its minimum at `centers[e]`.
fn bowl(centers: Vec<Vec<f32>>) -> impl FnMut(&[f32], CandShape) -> Result<Vec<f32>> {
    move |c, s| {
        let per = s.horizon * s.dim;
        Ok(c.chunks(per)
            .enumerate()
            .map(|(i, x)| x.iter().zip(&centers[i / s.cands]).map(|(a, b)| (a - b) * (a - b)).sum())
            .collect())
    }
}

fn centers(envs: usize, per: usize) -> Vec<Vec<f32>> {
    (0..envs).map(|e| (0..per).map(|j| ((e * 7 + j * 3) % 5) as f32 * 0.4 - 0.8).collect()).collect()
}

#[test]
fn mean_converges_to_bowl_minimum() {
    let shape = PlanShape { envs: 3, horizon: 3, dim: 2 };
    let cfg = CemConfig::new(200, 20, 20);
    let mut rngs = streams(42, Purpose::Low, &[0, 1, 2]);
    let c = centers(3, 6);
    let sol = gaussian(&cfg, shape, None, &mut rngs, bowl(c.clone())).unwrap();
    for (e, ce) in c.iter().enumerate() {
        for (x, t) in sol.env(e).iter().zip(ce) {
            assert!((x - t).abs() < 0.02, "env {e}: {x} vs {t}");
        }
        assert!(sol.best_cost[e] < 0.05);
    }
}

/// Records every candidate batch handed to the cost.
struct Recorder {
    calls: Vec<Vec<f32>>,
    costs: Vec<Vec<f32>>,
}

#[test]
fn candidate_zero_is_the_mean_and_refit_uses_unbiased_elite_stats() {
    // One env, 6 candidates of a 2x1 plan, 3 elites; costs chosen by hand per iteration.
    let shape = PlanShape { envs: 1, horizon: 2, dim: 1 };
    let mut cfg = CemConfig::new(6, 2, 3);
    cfg.var_scale = 0.5;
    let init = vec![0.25, -1.0];
    let mut rec = Recorder { calls: vec![], costs: vec![] };
    let hand = [vec![5.0, 1.0, 4.0, 0.0, 3.0, 2.0], vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]];
    let mut rngs = streams(7, Purpose::Low, &[0]);
    let sol = gaussian(&cfg, shape, Some(&init), &mut rngs, |c, s| {
        assert_eq!(s, CandShape { envs: 1, cands: 6, horizon: 2, dim: 1 });
        let k = rec.calls.len();
        rec.calls.push(c.to_vec());
        rec.costs.push(hand[k].clone());
        Ok(hand[k].clone())
    })
    .unwrap();
    let c0 = &rec.calls[0];
    assert_eq!(&c0[..2], &init[..], "candidate 0 of the first iteration is the warm start");
    // The other candidates are mean + var_scale * N(0,1) from the env's stream, in order.
    let mut r = stream(7, Purpose::Low, 0);
    for n in 1..6 {
        for j in 0..2 {
            let z: f32 = r.sample(StandardNormal);
            assert!((c0[n * 2 + j] - (init[j] + 0.5 * z)).abs() < 1e-6);
        }
    }
    // Elites of iteration 0: costs 0, 1, 2 at candidates 3, 1, 5; by hand.
    let e0: Vec<[f32; 2]> = [3, 1, 5].iter().map(|&i| [c0[i * 2], c0[i * 2 + 1]]).collect();
    let m: Vec<f32> = (0..2).map(|j| e0.iter().map(|v| v[j]).sum::<f32>() / 3.0).collect();
    let s: Vec<f32> = (0..2).map(|j| (e0.iter().map(|v| (v[j] - m[j]).powi(2)).sum::<f32>() / 2.0).sqrt()).collect();
    let ref0 = refit(c0, &hand[0], 2, 3, 1).unwrap();
    assert_eq!(ref0.idx, vec![3, 1, 5]);
    for j in 0..2 {
        assert!((ref0.mean[j] - m[j]).abs() < 1e-6 && (ref0.std[j] - s[j]).abs() < 1e-6);
    }
    let c1 = &rec.calls[1];
    for j in 0..2 {
        assert!((c1[j] - m[j]).abs() < 1e-6, "candidate 0 of iteration 1 is the elite mean");
    }
    for n in 1..6 {
        for j in 0..2 {
            let z: f32 = r.sample(StandardNormal);
            assert!((c1[n * 2 + j] - (m[j] + s[j] * z)).abs() < 1e-5, "iteration 1 samples with the elite std");
        }
    }
    // Final mean = mean of iteration 1's elites 0, 1, 2.
    for j in 0..2 {
        let fm = (c1[j] + c1[2 + j] + c1[4 + j]) / 3.0;
        assert!((sol.plan[j] - fm).abs() < 1e-6);
    }
    assert_eq!(sol.best_cost, vec![0.0]);
}

#[test]
fn refit_by_hand_on_six_candidates() {
    let rows = [1.0, 10.0, 2.0, 20.0, 3.0, 30.0, 4.0, 40.0, 5.0, 50.0, 6.0, 60.0];
    let costs = [0.6, 0.1, 0.5, 0.2, 0.4, 0.3];
    let e = refit(&rows, &costs, 2, 3, 1).unwrap();
    assert_eq!(e.idx, vec![1, 3, 5]);
    assert_eq!(e.mean, vec![4.0, 40.0]);
    assert!((e.std[0] - 2.0).abs() < 1e-6 && (e.std[1] - 20.0).abs() < 1e-5);
    let p = refit(&rows, &costs, 2, 3, 0).unwrap();
    assert!((p.std[0] - (8.0f32 / 3.0).sqrt()).abs() < 1e-6);
    // Ties go to the lower index.
    let t = refit(&rows, &[1.0, 0.0, 0.0, 1.0, 0.0, 2.0], 2, 2, 1).unwrap();
    assert_eq!(t.idx, vec![1, 2]);
    let e = refit(&rows, &costs, 2, 1, 1).err().unwrap().to_string();
    assert!(e.contains("cannot refit 1 elites of 6 candidates with ddof 1"), "{e}");
    let e = refit(&rows, &[0.0, f32::NAN, 0.0, 0.0, 0.0, 0.0], 2, 2, 1).err().unwrap().to_string();
    assert!(e.contains("cost of candidate 1 of env 0 is NaN"), "{e}");
}

#[test]
fn same_seed_same_plan_and_batch_independence() {
    let shape = PlanShape { envs: 3, horizon: 2, dim: 3 };
    let cfg = CemConfig::new(30, 4, 5);
    let c = centers(3, 6);
    let run = |seed: u64, ids: &[u64], c: Vec<Vec<f32>>, shape: PlanShape| {
        let mut rngs = streams(seed, Purpose::Low, ids);
        gaussian(&cfg, shape, None, &mut rngs, bowl(c)).unwrap()
    };
    let a = run(42, &[10, 11, 12], c.clone(), shape);
    let b = run(42, &[10, 11, 12], c.clone(), shape);
    assert_eq!(a, b);
    let other = run(43, &[10, 11, 12], c.clone(), shape);
    assert_ne!(a.plan, other.plan);
    // Episode 11 planned alone gives exactly its plan inside the batch.
    let alone = run(42, &[11], vec![c[1].clone()], PlanShape { envs: 1, ..shape });
    assert_eq!(alone.plan, a.env(1));
}

#[test]
fn return_best_and_min_std_options() {
    let shape = PlanShape { envs: 2, horizon: 1, dim: 2 };
    let mut cfg = CemConfig::new(20, 3, 4);
    cfg.return_best = true;
    let mut best: Vec<(f32, Vec<f32>)> = vec![(f32::INFINITY, vec![]); 2];
    let mut cost = bowl(centers(2, 2));
    let mut rngs = streams(1, Purpose::Low, &[0, 1]);
    let sol = gaussian(&cfg, shape, None, &mut rngs, |c, s| {
        let v = cost(c, s)?;
        for (i, x) in v.iter().enumerate() {
            let e = i / s.cands;
            if *x < best[e].0 {
                best[e] = (*x, c[i * 2..i * 2 + 2].to_vec());
            }
        }
        Ok(v)
    })
    .unwrap();
    for (e, (cost, cand)) in best.iter().enumerate() {
        assert_eq!(sol.env(e), &cand[..]);
        assert_eq!(sol.best_cost[e], *cost);
    }
    // A constant cost keeps the first k candidates as elites; min_std keeps the spread up.
    let mut cfg = CemConfig::new(10, 3, 2);
    cfg.min_std = Some(0.75);
    let mut spreads = vec![];
    let mut rngs = streams(1, Purpose::Low, &[0]);
    let one = PlanShape { envs: 1, horizon: 1, dim: 1 };
    gaussian(&cfg, one, None, &mut rngs, |c, s| {
        spreads.push(c.iter().map(|x| (x - c[0]).abs()).fold(0.0f32, f32::max));
        Ok(vec![0.0; s.cands])
    })
    .unwrap();
    assert!(spreads.iter().all(|&s| s > 0.1), "std floored at 0.75: {spreads:?}");
}

#[test]
fn warm_start_shift_pads_with_zeros() {
    let shape = PlanShape { envs: 2, horizon: 3, dim: 2 };
    let plan: Vec<f32> = (0..12).map(|v| v as f32 + 1.0).collect();
    assert_eq!(shift_plan(&plan, shape, 1), vec![3., 4., 5., 6., 0., 0., 9., 10., 11., 12., 0., 0.]);
    assert_eq!(shift_plan(&plan, shape, 3), vec![0.0; 12]);
    assert_eq!(shift_plan(&plan, shape, 0), plan);
}

#[test]
fn bad_costs_and_configs_are_clear_errors() {
    let shape = PlanShape { envs: 1, horizon: 1, dim: 1 };
    let mut rngs = streams(1, Purpose::Low, &[0]);
    let cfg = CemConfig::new(4, 1, 2);
    let e = gaussian(&cfg, shape, None, &mut rngs, |_, _| Ok(vec![0.0, f32::NAN, 0.0, 0.0])).unwrap_err();
    assert!(e.to_string().contains("NaN"), "{e}");
    let e = gaussian(&cfg, shape, None, &mut rngs, |_, _| Ok(vec![0.0; 3])).unwrap_err();
    assert!(e.to_string().contains("costs"), "{e}");
    let e = gaussian(&CemConfig::new(10, 1, 11), shape, None, &mut rngs, |_, s| Ok(vec![0.0; s.cands])).unwrap_err();
    assert!(e.to_string().contains("top-k 11 exceeds samples 10"), "{e}");
    assert!(CemConfig::new(10, 1, 1).validate("x").unwrap_err().to_string().contains("ddof"));
    let e = CemConfig::new(0, 1, 1).validate("x").err().unwrap().to_string();
    assert!(e.contains("x: samples (0) and iterations (1) must be >= 1"), "{e}");
    let e = gaussian(&cfg, shape, Some(&[0.0, 1.0]), &mut rngs, |_, s| Ok(vec![0.0; s.cands])).err().unwrap().to_string();
    assert!(e.contains("CEM warm start: expected shape [1, 1, 1], got [2]"), "{e}");
    let low = LowConfig::new(2, 3, cfg.clone());
    assert!(low.validate("low").unwrap_err().to_string().contains("receding 3"));
}

#[test]
fn configs_read_from_toml() {
    let low: LowConfig = toml::from_str("horizon = 5\nreceding = 1\n[cem]\nsamples = 300\niterations = 30\ntopk = 30\n").unwrap();
    assert_eq!(low.cem, CemConfig::new(300, 30, 30));
    assert!(low.warm_start);
    let high: HighConfig = toml::from_str(
        "horizon = 2\nreplan_every = 5\n[solver]\nkind = \"empirical\"\nsamples = 900\niterations = 20\ntopk = 10\nlambda_res = 0.2\nsampling = \"independent\"\n",
    )
    .unwrap();
    high.validate("high").unwrap();
    let e = toml::from_str::<LowConfig>("horizon = 5\nreceding = 1\nrecede = 2\n[cem]\nsamples = 3\niterations = 3\ntopk = 2\n").err().unwrap().to_string();
    assert!(e.contains("unknown field `recede`"), "{e}");
    let e = toml::from_str::<HighConfig>("horizon = 2\nreplan_every = 5\n[solver]\nkind = \"gaussian\"\nsamples = 9\niterations = 2\ntopk = 2\nlambda = 1\n").err().unwrap().to_string();
    assert!(e.contains("unknown field `lambda`"), "{e}");
}

// ---- The Solver trait: CEM unchanged behind it, iCEM and MPPI on analytic costs. ----

use hilewm::plan::config::{BankSampling, EmpiricalConfig, IcemConfig, LowSolver, MppiConfig, SolverConfig};
use hilewm::plan::empirical::{empirical, MacroBank};
use hilewm::plan::icem::ColoredNoise;
use hilewm::plan::mppi::mppi_weights;
use hilewm::plan::select::build;
use hilewm::plan::solver::Bounds;
use std::sync::Arc;

fn icem(samples: usize, iterations: usize, topk: usize) -> IcemConfig {
    IcemConfig { samples, iterations, topk, ..IcemConfig::default() }
}

fn mppi(samples: usize, iterations: usize, topk: usize) -> MppiConfig {
    MppiConfig { samples, iterations, topk, ..MppiConfig::default() }
}

/// Every solver kind at a budget that converges on the costs below.
fn all_solvers() -> Vec<SolverConfig> {
    vec![SolverConfig::Gaussian(CemConfig::new(200, 20, 20)), SolverConfig::Icem(icem(200, 15, 20)), SolverConfig::Mppi(mppi(200, 15, 20))]
}

fn wide(dim: usize) -> Option<Bounds> {
    Some(Bounds::new(vec![-3.0; dim], vec![3.0; dim]).unwrap())
}

/// One solve through the trait.
fn solve_once(cfg: &SolverConfig, shape: PlanShape, seed: u64, ids: &[u64], mut cost: impl FnMut(&[f32], CandShape) -> Result<Vec<f32>>) -> hilewm::plan::Solution {
    let mut s = build(cfg, None).unwrap();
    s.configure(shape, wide(shape.dim)).unwrap();
    let mut rngs = streams(seed, Purpose::Low, ids);
    s.solve(&mut rngs, &mut cost).unwrap()
}

#[test]
fn every_solver_converges_on_a_quadratic_bowl() {
    let shape = PlanShape { envs: 3, horizon: 3, dim: 2 };
    let c = centers(3, 6);
    for cfg in all_solvers() {
        let sol = solve_once(&cfg, shape, 42, &[0, 1, 2], bowl(c.clone()));
        for (e, ce) in c.iter().enumerate() {
            for (x, t) in sol.env(e).iter().zip(ce) {
                assert!((x - t).abs() < 0.05, "{cfg:?} env {e}: {x} vs {t}");
            }
            assert!(sol.best_cost[e] < 0.02, "{cfg:?}: best cost {}", sol.best_cost[e]);
        }
    }
}

#[test]
fn every_solver_finds_the_global_minimum_of_a_two_minimum_cost() {
    // A local minimum (cost 0.6) nearer the start (0) than the global one (cost 0).
    let (local, global) = (-0.4f32, 1.0f32);
    let two = |c: &[f32], s: CandShape| -> Result<Vec<f32>> {
        Ok(c.chunks(s.horizon * s.dim)
            .map(|x| {
                let a: f32 = x.iter().map(|v| (v - global).powi(2)).sum();
                let b: f32 = x.iter().map(|v| (v - local).powi(2)).sum::<f32>() + 0.6;
                a.min(b)
            })
            .collect())
    };
    let shape = PlanShape { envs: 2, horizon: 2, dim: 1 };
    for cfg in all_solvers() {
        let sol = solve_once(&cfg, shape, 7, &[0, 1], two);
        for e in 0..2 {
            assert!(sol.env(e).iter().all(|x| (x - global).abs() < 0.1), "{cfg:?} env {e}: {:?}", sol.env(e));
        }
    }
}

#[test]
fn every_solver_is_deterministic_per_seed_and_independent_of_its_batch() {
    let shape = PlanShape { envs: 3, horizon: 4, dim: 2 };
    let c = centers(3, 8);
    for cfg in [SolverConfig::Gaussian(CemConfig::new(30, 4, 5)), SolverConfig::Icem(icem(30, 4, 5)), SolverConfig::Mppi(mppi(30, 4, 5))] {
        // Two solves with a shift between them, so the warm start (and iCEM's kept elites) count.
        let run = |seed: u64, ids: &[u64], c: Vec<Vec<f32>>, shape: PlanShape| {
            let mut s = build(&cfg, None).unwrap();
            s.configure(shape, wide(shape.dim)).unwrap();
            let mut rngs = streams(seed, Purpose::Low, ids);
            let mut cost = bowl(c);
            let a = s.solve(&mut rngs, &mut cost).unwrap();
            s.shift(1);
            (a, s.solve(&mut rngs, &mut cost).unwrap())
        };
        let a = run(42, &[10, 11, 12], c.clone(), shape);
        assert_eq!(a, run(42, &[10, 11, 12], c.clone(), shape), "{cfg:?}");
        assert_ne!(a.1.plan, run(43, &[10, 11, 12], c.clone(), shape).1.plan, "{cfg:?}");
        let alone = run(42, &[11], vec![c[1].clone()], PlanShape { envs: 1, ..shape });
        assert_eq!(alone.0.plan, a.0.env(1), "{cfg:?}");
        assert_eq!(alone.1.plan, a.1.env(1), "{cfg:?}: the warm-started solve too");
    }
}

#[test]
fn cem_behind_the_trait_gives_the_free_functions_numbers() {
    // Gaussian CEM: two solves, the second warm-started from the first shifted by 2 steps.
    let shape = PlanShape { envs: 2, horizon: 3, dim: 2 };
    let cfg = CemConfig::new(24, 3, 6);
    let mut cost = bowl(centers(2, 6));
    let mut r1 = streams(9, Purpose::Low, &[0, 1]);
    let a1 = gaussian(&cfg, shape, None, &mut r1, &mut cost).unwrap();
    let a2 = gaussian(&cfg, shape, Some(&shift_plan(&a1.plan, shape, 2)), &mut r1, &mut cost).unwrap();
    let mut s = build(&SolverConfig::Gaussian(cfg.clone()), None).unwrap();
    assert_eq!(s.name(), "cem");
    s.configure(shape, wide(2)).unwrap();
    let mut r2 = streams(9, Purpose::Low, &[0, 1]);
    let b1 = s.solve(&mut r2, &mut cost).unwrap();
    s.shift(2);
    let b2 = s.solve(&mut r2, &mut cost).unwrap();
    assert_eq!((a1, a2.clone()), (b1, b2));
    // Without a shift the next solve is cold; forget drops a shift.
    let mut r3 = streams(9, Purpose::Low, &[0, 1]);
    let cold = gaussian(&cfg, shape, None, &mut r3, &mut cost).unwrap();
    let mut r4 = streams(9, Purpose::Low, &[0, 1]);
    let c1 = s.solve(&mut r4, &mut cost).unwrap();
    s.shift(1);
    s.forget();
    let mut r5 = streams(9, Purpose::Low, &[0, 1]);
    assert_eq!(c1, cold);
    assert_eq!(s.solve(&mut r5, &mut cost).unwrap(), cold);
    // Empirical-macro CEM behind the trait: it hands the cost its configured batch (iterations
    // x samples, the shape it was configured with, candidate 0 a pure entry of the bank it was
    // built with) and returns the best candidate it was shown, and so the free function's
    // numbers.
    let bank = MacroBank::new(4, 2, 2, (0..16).map(|v| v as f32 * 0.3 - 2.0).collect()).unwrap();
    let ecfg = EmpiricalConfig { samples: 12, iterations: 3, topk: 3, lambda_res: 0.2, bank_size: 4, chunk_len: 5, sampling: BankSampling::Sequence };
    let hshape = PlanShape { envs: 2, horizon: 2, dim: 2 };
    let mut hcost = bowl(centers(2, 4));
    let mut r6 = streams(3, Purpose::High, &[0, 1]);
    let e1 = empirical(&ecfg, &bank, hshape, &mut r6, &mut hcost).unwrap();
    let mut es = build(&SolverConfig::Empirical(ecfg.clone()), Some(Arc::new(bank.clone()))).unwrap();
    es.configure(hshape, None).unwrap();
    let mut r7 = streams(3, Purpose::High, &[0, 1]);
    let mut seen: Vec<(Vec<f32>, Vec<f32>, CandShape)> = vec![];
    let mut logged = |c: &[f32], sh: CandShape| {
        let costs = hcost(c, sh)?;
        seen.push((c.to_vec(), costs.clone(), sh));
        Ok(costs)
    };
    let e2 = es.solve(&mut r7, &mut logged).unwrap();
    assert_eq!(seen.len(), 3, "one cost call per iteration");
    let per = 4;
    for (c, _, sh) in &seen {
        assert_eq!(*sh, CandShape { envs: 2, cands: 12, horizon: 2, dim: 2 });
        for e in 0..2 {
            let c0 = &c[e * 12 * per..e * 12 * per + per];
            assert!((0..4).any(|i| bank.data[i * per..(i + 1) * per] == *c0), "candidate 0 of env {e} is a bank entry: {c0:?}");
        }
    }
    for e in 0..2 {
        let (mut low, mut at) = (f32::INFINITY, &[][..]);
        for (c, costs, _) in &seen {
            for n in 0..12 {
                if costs[e * 12 + n] < low {
                    (low, at) = (costs[e * 12 + n], &c[(e * 12 + n) * per..(e * 12 + n + 1) * per]);
                }
            }
        }
        assert_eq!((e2.best_cost[e], e2.env(e)), (low, at), "env {e}: the best candidate seen");
    }
    assert_eq!(e2, e1);
    assert!(build(&SolverConfig::Empirical(ecfg), None).err().unwrap().to_string().contains("needs a macro bank"));
}

#[test]
fn colored_noise_has_unit_variance_and_beta_sets_its_correlation() {
    let n = 16;
    let lag1 = |beta: f32| {
        let noise = ColoredNoise::new(beta, n).unwrap();
        let mut r = stream(1, Purpose::Low, 0);
        let (mut var, mut cov) = (0.0f64, 0.0f64);
        let mut seq = vec![0.0f32; n];
        let draws = 4000;
        for _ in 0..draws {
            noise.sample(&mut r, &mut seq);
            var += seq.iter().map(|v| (*v as f64).powi(2)).sum::<f64>() / n as f64;
            cov += seq.windows(2).map(|w| w[0] as f64 * w[1] as f64).sum::<f64>() / (n - 1) as f64;
        }
        (var / draws as f64, cov / draws as f64)
    };
    let (v0, c0) = lag1(0.0);
    // The normalization leaves the constant term out: n = 16 gives 32 / 29 = 1.10 exactly.
    assert!((v0 - 32.0 / 29.0).abs() < 0.05, "white noise variance {v0}");
    assert!(c0.abs() < 0.05, "white noise lag-1 covariance {c0}");
    let (v2, c2) = lag1(2.0);
    assert!((0.5..2.5).contains(&v2), "red noise variance {v2}");
    assert!(c2 > 0.2, "beta 2 correlates neighbouring steps: {c2}");
    // Length 1 is a plain normal; bad arguments are errors.
    let mut one = [0.0f32];
    ColoredNoise::new(2.0, 1).unwrap().sample(&mut stream(1, Purpose::Low, 0), &mut one);
    assert!(one[0].is_finite());
    assert!(ColoredNoise::new(-1.0, 4).is_err() && ColoredNoise::new(1.0, 0).is_err());
}

#[test]
fn icem_decays_its_population_keeps_and_shifts_elites_adds_the_mean_and_clips() {
    let shape = PlanShape { envs: 2, horizon: 3, dim: 2 };
    let cfg = IcemConfig { samples: 40, iterations: 4, topk: 5, keep_frac: 0.4, decay: 2.0, ..IcemConfig::default() };
    assert_eq!((0..4).map(|i| cfg.population(i)).collect::<Vec<_>>(), vec![40, 20, 10, 10], "max(N / gamma^i, 2 K)");
    assert_eq!(cfg.kept(), 2);
    let mut s = build(&SolverConfig::Icem(cfg.clone()), None).unwrap();
    let bounds = Bounds::new(vec![-0.5, -0.25], vec![0.5, 0.75]).unwrap();
    s.configure(shape, Some(bounds.clone())).unwrap();
    let mut calls: Vec<(Vec<f32>, Vec<f32>, usize)> = vec![];
    let mut rngs = streams(5, Purpose::Low, &[0, 1]);
    let mut cost = bowl(centers(2, 6));
    let mut record = |c: &[f32], sh: CandShape| {
        let v = cost(c, sh)?;
        calls.push((c.to_vec(), v.clone(), sh.cands));
        Ok(v)
    };
    s.solve(&mut rngs, &mut record).unwrap();
    s.shift(1);
    s.solve(&mut rngs, &mut record).unwrap();
    let counts: Vec<usize> = calls.iter().map(|c| c.2).collect();
    // Iteration 0 of the first solve has nothing to keep; the last iteration adds the mean;
    // the second solve starts with the 2 shifted elites.
    assert_eq!(counts, vec![40, 22, 12, 13, 42, 22, 12, 13]);
    for (c, _, _) in &calls {
        for row in c.chunks(2) {
            assert!((-0.5..=0.5).contains(&row[0]) && (-0.25..=0.75).contains(&row[1]), "clipped: {row:?}");
        }
    }
    let per = 6;
    for it in 1..4 {
        // Rows after the fresh samples are the previous iteration's two best, unchanged.
        let (prev, pcost, pn) = &calls[it - 1];
        let (cur, _, n) = &calls[it];
        let fresh = cfg.population(it);
        for e in 0..2 {
            let pc = &pcost[e * pn..(e + 1) * pn];
            let mut order: Vec<usize> = (0..*pn).collect();
            order.sort_by(|a, b| pc[*a].total_cmp(&pc[*b]).then(a.cmp(b)));
            for r in 0..2 {
                let want = &prev[(e * pn + order[r]) * per..(e * pn + order[r] + 1) * per];
                let got = &cur[(e * n + fresh + r) * per..(e * n + fresh + r + 1) * per];
                assert_eq!(want, got, "iteration {it} env {e} kept elite {r}");
            }
        }
    }
    // The second solve's first iteration carries the last iteration's elites shifted by a step.
    let (last, lcost, ln) = &calls[3];
    let (first, _, n) = &calls[4];
    for e in 0..2 {
        let lc = &lcost[e * ln..(e + 1) * ln];
        let mut order: Vec<usize> = (0..*ln).collect();
        order.sort_by(|a, b| lc[*a].total_cmp(&lc[*b]).then(a.cmp(b)));
        for r in 0..2 {
            let was = &last[(e * ln + order[r]) * per..(e * ln + order[r] + 1) * per];
            let now = &first[(e * n + 40 + r) * per..(e * n + 40 + r + 1) * per];
            assert_eq!(&now[..4], &was[2..], "env {e} elite {r} shifted by one step");
        }
    }
}

#[test]
fn mppi_weights_by_hand_and_the_noise_schedule() {
    let w = mppi_weights(&[0.0, 1.0, 2.0], 1.0, false);
    let z = 1.0 + (-1.0f64).exp() + (-2.0f64).exp();
    assert!((w[0] - 1.0 / z).abs() < 1e-12 && (w[2] - (-2.0f64).exp() / z).abs() < 1e-12);
    // Normalized costs: the same weights for costs 10x as large.
    let n = mppi_weights(&[0.0, 10.0, 20.0], 0.5, true);
    let m = mppi_weights(&[0.0, 0.5, 1.0], 0.5, false);
    for (a, b) in n.iter().zip(&m) {
        assert!((a - b).abs() < 1e-12);
    }
    // A constant cost: the new mean is the plain average of the elites (all weights equal), and
    // the spread of iteration i's candidates around candidate 0 (the mean) shrinks by the decay.
    let cfg = MppiConfig { samples: 400, iterations: 3, topk: 400, noise_decay: 0.5, clip: false, ..MppiConfig::default() };
    let mut s = build(&SolverConfig::Mppi(cfg), None).unwrap();
    let shape = PlanShape { envs: 1, horizon: 1, dim: 1 };
    s.configure(shape, None).unwrap();
    let mut spreads = vec![];
    let mut rngs = streams(2, Purpose::Low, &[0]);
    s.solve(&mut rngs, &mut |c: &[f32], sh: CandShape| {
        let m = c[0];
        spreads.push((c[1..].iter().map(|x| (x - m).powi(2)).sum::<f32>() / (c.len() - 1) as f32).sqrt());
        Ok(vec![1.0; sh.cands])
    })
    .unwrap();
    for (i, sp) in spreads.iter().enumerate() {
        let want = 0.5f32.powi(i as i32);
        assert!((sp - want).abs() < 0.1 * want, "iteration {i}: std {sp}, want {want}");
    }
}

#[test]
fn bad_solver_parameters_are_clear_errors() {
    let e = |c: SolverConfig| c.validate("low").unwrap_err().to_string();
    let i = |f: fn(&mut IcemConfig)| {
        let mut c = IcemConfig::default();
        f(&mut c);
        e(SolverConfig::Icem(c))
    };
    assert!(i(|c| c.topk = 1).contains("top-k 1 must be >= 2"));
    assert!(i(|c| c.topk = 200).contains("at most half the samples 300"));
    assert!(i(|c| c.samples = 0).contains("samples (0)"));
    assert!(i(|c| c.beta = -1.0).contains("beta must be in [0, 8]"));
    assert!(i(|c| c.decay = 0.5).contains("decay (gamma) must be finite and >= 1"));
    assert!(i(|c| c.keep_frac = 1.5).contains("keep_frac must be in [0, 1]"));
    assert!(i(|c| c.momentum = 1.0).contains("momentum must be in [0, 1)"));
    assert!(i(|c| c.var_scale = 0.0).contains("var_scale must be finite and > 0"));
    assert!(i(|c| c.min_std = Some(f32::NAN)).contains("min_std"));
    let m = |f: fn(&mut MppiConfig)| {
        let mut c = MppiConfig::default();
        f(&mut c);
        e(SolverConfig::Mppi(c))
    };
    assert!(m(|c| c.lambda = 0.0).contains("lambda (temperature) must be finite and > 0"));
    assert!(m(|c| c.noise_decay = 1.5).contains("noise_decay must be in (0, 1]"));
    assert!(m(|c| c.noise_decay = 0.0).contains("noise_decay"));
    assert!(m(|c| c.topk = 0).contains("top-k 0 must be between 1 and samples 300"));
    assert!(m(|c| c.topk = 301).contains("top-k 301"));
    assert!(m(|c| c.iterations = 0).contains("iterations (0)"));
    assert!(m(|c| c.var_scale = f32::INFINITY).contains("var_scale"));
    // The low level checks its solver's table and the action box.
    let mut low = LowConfig::new(5, 5, CemConfig::new(300, 30, 30));
    low.solver = LowSolver::Icem;
    low.icem = Some(IcemConfig { beta: 9.0, ..IcemConfig::default() });
    assert!(low.validate("low").unwrap_err().to_string().contains("low (icem): beta"));
    low.icem = None;
    low.validate("low").unwrap();
    low.action_bounds = [1.0, -1.0];
    assert!(low.validate("low").unwrap_err().to_string().contains("action_bounds"));
    // Tables from TOML: defaults fill in, unknown fields are refused.
    let t: LowConfig = toml::from_str("horizon = 5\nreceding = 5\nsolver = \"mppi\"\n[cem]\nsamples = 3\niterations = 3\ntopk = 2\n[mppi]\nlambda = 0.5\n").unwrap();
    assert_eq!((t.solver, t.mppi.as_ref().unwrap().lambda, t.mppi.as_ref().unwrap().samples), (LowSolver::Mppi, 0.5, 300));
    let bad = toml::from_str::<LowConfig>("horizon = 5\nreceding = 5\n[cem]\nsamples = 3\niterations = 3\ntopk = 2\n[icem]\nbeta2 = 1\n").unwrap_err();
    assert!(bad.to_string().contains("beta2"), "{bad}");
    let e = toml::from_str::<LowConfig>("horizon = 5\nreceding = 5\nsolver = \"pso\"\n[cem]\nsamples = 3\niterations = 3\ntopk = 2\n").err().unwrap().to_string();
    assert!(e.contains("unknown variant `pso`, expected one of `cem`, `icem`, `mppi`"), "{e}");
    // Protocol misuse.
    let mut s = build(&SolverConfig::Icem(icem(20, 2, 3)), None).unwrap();
    let mut rngs = streams(1, Purpose::Low, &[0]);
    let err = s.solve(&mut rngs, &mut |_: &[f32], sh: CandShape| Ok(vec![0.0; sh.cands])).unwrap_err();
    assert!(err.to_string().contains("before configure"), "{err}");
    let err = s.configure(PlanShape { envs: 1, horizon: 2, dim: 3 }, wide(2)).unwrap_err();
    assert!(err.to_string().contains("bounds cover 2 coordinates"), "{err}");
    s.configure(PlanShape { envs: 1, horizon: 2, dim: 2 }, wide(2)).unwrap();
    let err = s.solve(&mut rngs, &mut |_: &[f32], sh: CandShape| Ok(vec![f32::NAN; sh.cands])).unwrap_err();
    assert!(err.to_string().contains("NaN"), "{err}");
    assert!(Bounds::new(vec![0.0], vec![0.0]).unwrap_err().to_string().contains("lo < hi"));
}
