//! Gaussian CEM semantics on analytic costs (spec/planning.md section 2).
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
    assert!(refit(&rows, &costs, 2, 1, 1).is_err());
    assert!(refit(&rows, &[0.0, f32::NAN, 0.0, 0.0, 0.0, 0.0], 2, 2, 1).is_err());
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
    assert!(CemConfig::new(0, 1, 1).validate("x").is_err());
    assert!(gaussian(&cfg, shape, Some(&[0.0, 1.0]), &mut rngs, |_, s| Ok(vec![0.0; s.cands])).is_err());
    let low = LowConfig { horizon: 2, receding: 3, warm_start: true, cem: cfg.clone() };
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
    assert!(toml::from_str::<LowConfig>("horizon = 5\nreceding = 1\nrecede = 2\n[cem]\nsamples = 3\niterations = 3\ntopk = 2\n").is_err());
    assert!(toml::from_str::<HighConfig>("horizon = 2\nreplan_every = 5\n[solver]\nkind = \"gaussian\"\nsamples = 9\niterations = 2\ntopk = 2\nlambda = 1\n").is_err());
}
