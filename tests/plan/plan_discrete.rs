//! The discrete solver over a VQ codebook (src/plan/discrete.rs): hand-computed codebooks
//! whose best sequence is known, the bank variant's support, the warm start, its bad-input
//! errors, and online / staged execution on the CPU backend with a tiny VQ model.
use hilewm::backend::cpu::CpuBackend;
use hilewm::backend::{CandShape, Codebook, Frames, Latents, WorldModel};
use hilewm::model::config::{ActionStats, ModelConfig, VqConfig};
use hilewm::model::init::random_params;
use hilewm::model::load::{model_file, LoadedWeights};
use hilewm::plan::cem::PlanShape;
use hilewm::plan::config::{CemConfig, CodeSource, DiscreteConfig, HighConfig, HighSolver, LowConfig};
use hilewm::plan::discrete::{bank_sequences, build};
use hilewm::plan::empirical::{build_bank, BankSpec, EpisodeActions, MacroBank};
use hilewm::plan::policy::{Episodes, HighLevel, LowLevel, Online, Policy, Staged, Targets};
use hilewm::plan::rng::{stream, streams, Purpose};
use hilewm::plan::Solver;
use hilewm::Result;
use std::sync::Arc;

/// Five codes in 2-D: the origin and the four unit directions (+x, +y, -x, -y).
fn codebook() -> Codebook {
    Codebook::new(5, 2, vec![0.0, 0.0, 1.0, 0.0, 0.0, 1.0, -1.0, 0.0, 0.0, -1.0])
}

/// Per env, sum over steps of the squared distance to that env's target code sequence: zero
/// exactly at the target, and every other sequence costs at least 1.
fn distance_to(targets: &[[u32; 3]]) -> impl FnMut(&[f32], CandShape) -> Result<Vec<f32>> + '_ {
    let cb = codebook();
    move |c: &[f32], s: CandShape| {
        let per = s.horizon * s.dim;
        Ok(c.chunks(per)
            .enumerate()
            .map(|(i, x)| {
                let t = cb.rows(&targets[i / s.cands]);
                x.iter().zip(&t).map(|(a, b)| (a - b) * (a - b)).sum()
            })
            .collect())
    }
}

fn solver(source: CodeSource, bank: Option<Arc<MacroBank>>) -> Box<dyn Solver> {
    build(&DiscreteConfig::new(40, 6, 8, source), Some(codebook()), bank).unwrap()
}

fn shape(envs: usize) -> PlanShape {
    PlanShape { envs, horizon: 3, dim: 2 }
}

#[test]
fn finds_the_known_best_sequence_of_each_env() {
    // 125 sequences per env; each env has its own optimum, solved in one batch.
    let targets = [[1, 4, 2], [3, 3, 0], [0, 2, 2]];
    let mut s = solver(CodeSource::Codebook, None);
    s.configure(shape(3), None).unwrap();
    let mut rngs = streams(7, Purpose::High, &[0, 1, 2]);
    let mut calls = 0;
    let mut cost = distance_to(&targets);
    let sol = s
        .solve(&mut rngs, &mut |c, sh| {
            assert_eq!((sh.envs, sh.cands, sh.horizon, sh.dim), (3, 40, 3, 2));
            // A cold start's candidate 0 is the uniform mode: code 0 at every step.
            if calls == 0 {
                assert!(c[..6].iter().all(|&v| v == 0.0));
            }
            calls += 1;
            cost(c, sh)
        })
        .unwrap();
    assert_eq!(calls, 6);
    assert_eq!(sol.best_cost, vec![0.0; 3]);
    let cb = codebook();
    for (e, t) in targets.iter().enumerate() {
        assert_eq!(sol.env(e), cb.rows(t).as_slice(), "env {e}");
    }
}

#[test]
fn an_envs_plan_does_not_depend_on_its_batch() {
    let targets = [[1, 4, 2], [3, 3, 0]];
    let mut batch = solver(CodeSource::Codebook, None);
    batch.configure(shape(2), None).unwrap();
    let both = batch.solve(&mut streams(7, Purpose::High, &[10, 11]), &mut distance_to(&targets)).unwrap();
    let mut alone = solver(CodeSource::Codebook, None);
    alone.configure(shape(1), None).unwrap();
    let one = alone.solve(&mut streams(7, Purpose::High, &[11]), &mut distance_to(&targets[1..])).unwrap();
    assert_eq!(both.env(1), one.env(0));
}

/// A bank of codebook rows holding the code sequences `seqs`, `[entries, 3, 2]`.
fn bank_of(seqs: &[[u32; 3]]) -> Arc<MacroBank> {
    let data = seqs.iter().flat_map(|s| codebook().rows(s)).collect();
    Arc::new(MacroBank::new(seqs.len(), 3, 2, data).unwrap())
}

#[test]
fn the_bank_variant_plans_only_sequences_seen_in_training() {
    // The target [1, 4, 2] is not in the bank; of its sequences [1, 4, 0] is nearest (cost 1:
    // only the last step differs, by one unit), [0, 0, 0] costs 3 and [3, 3, 3] costs 8.
    let bank = bank_of(&[[0, 0, 0], [3, 3, 3], [0, 0, 0], [1, 4, 0], [3, 3, 3], [0, 0, 0]]);
    let (seqs, counts) = bank_sequences(&bank, &codebook(), 3).unwrap();
    assert_eq!(seqs, vec![vec![0, 0, 0], vec![1, 4, 0], vec![3, 3, 3]]);
    assert_eq!(counts, vec![3, 1, 2]);
    let mut s = solver(CodeSource::Bank, Some(bank));
    s.configure(shape(1), None).unwrap();
    let mut seen = std::collections::BTreeSet::new();
    let mut cost = distance_to(&[[1, 4, 2]]);
    let sol = s
        .solve(&mut streams(3, Purpose::High, &[0]), &mut |c, sh| {
            c.chunks(6).for_each(|x| {
                seen.insert(x.iter().map(|v| v.to_bits()).collect::<Vec<_>>());
            });
            cost(c, sh)
        })
        .unwrap();
    assert_eq!(sol.plan, codebook().rows(&[1, 4, 0]));
    assert_eq!(sol.best_cost, vec![1.0]);
    assert!(seen.len() <= 3, "only bank sequences are candidates: {} distinct", seen.len());
}

#[test]
fn the_warm_start_shifts_the_distributions_and_forget_drops_it() {
    let targets = [[1, 4, 2]];
    let mut s = solver(CodeSource::Codebook, None);
    s.configure(shape(1), None).unwrap();
    let mut rngs = streams(5, Purpose::High, &[0]);
    s.solve(&mut rngs, &mut distance_to(&targets)).unwrap();
    let first_mode = |s: &mut Box<dyn Solver>, rngs: &mut Vec<_>| {
        let mut first = None;
        let mut cost = distance_to(&targets);
        s.solve(rngs, &mut |c, sh| {
            first.get_or_insert_with(|| c[..6].to_vec());
            cost(c, sh)
        })
        .unwrap();
        first.unwrap()
    };
    // Converged on [1, 4, 2]; one step executed: the mode starts at [4, 2] and the freed last
    // step is uniform again (mode: code 0).
    s.shift(1);
    assert_eq!(first_mode(&mut s, &mut rngs), codebook().rows(&[4, 2, 0]));
    s.forget();
    assert_eq!(first_mode(&mut s, &mut rngs), codebook().rows(&[0, 0, 0]));
}

#[test]
fn bad_inputs_name_the_problem() {
    let bad = |f: fn(&mut DiscreteConfig), needle: &str| {
        let mut c = DiscreteConfig::new(10, 2, 3, CodeSource::Codebook);
        f(&mut c);
        let e = build(&c, Some(codebook()), None).err().expect("an error").to_string();
        assert!(e.contains(needle), "{needle}: {e}");
    };
    bad(|c| c.smoothing = 1.0, "smoothing must be in [0, 1)");
    bad(|c| c.smoothing = f32::NAN, "smoothing must be in [0, 1)");
    bad(|c| c.topk = 0, "top-k 0 must be between 1 and samples 10");
    bad(|c| c.topk = 11, "top-k 11 must be between 1 and samples 10");
    bad(|c| c.iterations = 0, "samples (10) and iterations (0) must be >= 1");
    bad(|c| c.bank_size = 0, "bank_size (0) and chunk_len (5) must be >= 1");
    let cfg = DiscreteConfig::new(10, 2, 3, CodeSource::Codebook);
    let e = build(&cfg, None, None).err().unwrap().to_string();
    assert!(e.contains("plans over a VQ codebook"), "{e}");
    let e = build(&DiscreteConfig::new(10, 2, 3, CodeSource::Bank), Some(codebook()), None).err().unwrap().to_string();
    assert!(e.contains("needs a macro bank"), "{e}");
    let mut s = build(&cfg, Some(codebook()), None).unwrap();
    let e = s.solve(&mut streams(1, Purpose::High, &[0]), &mut distance_to(&[[0, 0, 0]])).unwrap_err().to_string();
    assert!(e.contains("used before configure"), "{e}");
    let e = s.configure(PlanShape { envs: 1, horizon: 3, dim: 8 }, None).unwrap_err().to_string();
    assert!(e.contains("the plan's steps are 8-D, the codebook's codes 2-D"), "{e}");
    s.configure(shape(2), None).unwrap();
    let e = s.solve(&mut streams(1, Purpose::High, &[0]), &mut distance_to(&[[0, 0, 0]])).unwrap_err().to_string();
    assert!(e.contains("1 random streams for 2 envs"), "{e}");
    let e = s.solve(&mut streams(1, Purpose::High, &[0, 1]), &mut |_, sh| Ok(vec![f32::NAN; sh.envs * sh.cands])).unwrap_err().to_string();
    assert!(e.contains("is NaN"), "{e}");
    // A bank that is not made of codebook rows, or shorter than the horizon.
    let off = Arc::new(MacroBank::new(1, 3, 2, vec![0.0, 0.0, 1.0, 0.0, 0.5, 0.5]).unwrap());
    let mut s = build(&DiscreteConfig::new(10, 2, 3, CodeSource::Bank), Some(codebook()), Some(off)).unwrap();
    let e = s.configure(shape(1), None).unwrap_err().to_string();
    assert!(e.contains("entry 0 stage 2 is not a codebook row"), "{e}");
    let mut s = build(&DiscreteConfig::new(10, 2, 3, CodeSource::Bank), Some(codebook()), Some(bank_of(&[[0, 1, 2]]))).unwrap();
    let e = s.configure(PlanShape { envs: 1, horizon: 4, dim: 2 }, None).unwrap_err().to_string();
    assert!(e.contains("horizon h_h 4 exceeds the bank's 3 stages"), "{e}");
}

#[test]
fn the_config_reads_as_a_high_solver_kind() {
    let v = serde_json::json!({"kind": "discrete", "samples": 64, "iterations": 4, "topk": 8});
    let HighSolver::Discrete(c) = serde_json::from_value(v).unwrap() else { panic!("not discrete") };
    assert_eq!(c, DiscreteConfig::new(64, 4, 8, CodeSource::Codebook));
    let v = serde_json::json!({"kind": "discrete", "samples": 64, "iterations": 4, "topk": 8, "source": "bank", "smoothing": 0.5});
    let HighSolver::Discrete(c) = serde_json::from_value(v).unwrap() else { panic!("not discrete") };
    assert_eq!((c.source, c.smoothing), (CodeSource::Bank, 0.5));
    let v = serde_json::json!({"kind": "discrete", "samples": 64, "iterations": 4, "topk": 8, "lambda_res": 0.1});
    let e = serde_json::from_value::<HighSolver>(v).unwrap_err().to_string();
    assert!(e.contains("unknown field `lambda_res`"), "{e}");
}

fn vq_backend() -> CpuBackend {
    let mut cfg = ModelConfig::tiny();
    cfg.high.as_mut().unwrap().macro_encoder.vq = Some(VqConfig { codebook_size: 6, code_dim: 8 });
    let f = model_file(&cfg, &random_params(&cfg, 11), false).unwrap();
    CpuBackend::new(&LoadedWeights::from_file(&f, cfg).unwrap(), 2).unwrap()
}

fn frames(n: usize, salt: u8) -> Frames {
    Frames { count: n, height: 28, width: 28, data: (0..n * 28 * 28 * 3).map(|i| (i as u8).wrapping_mul(31).wrapping_add(salt)).collect() }
}

fn stats() -> ActionStats {
    ActionStats { mean: vec![0.1, -0.2], std: vec![1.5, 0.5] }
}

fn high(wm: &CpuBackend, source: CodeSource, bank: Option<Arc<MacroBank>>) -> HighLevel {
    let solver = HighSolver::Discrete(DiscreteConfig { bank_size: 30, ..DiscreteConfig::new(12, 3, 4, source) });
    let cfg = HighConfig { horizon: 2, replan_every: 5, warm_start: true, warm_shift: 1, follow_new_subgoal: false, solver };
    HighLevel::new(wm, cfg, bank, 3).unwrap()
}

fn vq_bank(wm: &mut CpuBackend) -> Arc<MacroBank> {
    let actions = EpisodeActions::new(2, (0..2 * 300).map(|i| ((i * 37) % 11) as f32 * 0.1 - 0.5).collect(), vec![0, 120, 200]).unwrap();
    let spec = BankSpec { entries: 30, stages: 2, chunk_len: 5, frameskip: 5 };
    Arc::new(build_bank(wm, &actions, spec, &stats(), &mut stream(42, Purpose::Bank, 0)).unwrap())
}

#[test]
fn a_vq_models_high_level_plans_codebook_rows() {
    let mut wm = vq_backend();
    let cb = wm.macro_codebook().unwrap();
    let bank = vq_bank(&mut wm);
    let (ctx, goal) = (wm.encode(&frames(2, 1)).unwrap(), wm.encode(&frames(2, 90)).unwrap());
    for source in [CodeSource::Codebook, CodeSource::Bank] {
        let mut h = high(&wm, source, Some(bank.clone()));
        h.reset(&[0, 1]).unwrap();
        let plan = h.plan(&mut wm, &ctx, &goal).unwrap();
        assert_eq!(plan.len(), 2 * 2 * 8);
        let codes: Vec<u32> = plan.chunks(8).map(|z| cb.nearest(z)).collect();
        assert_eq!(plan, cb.rows(&codes), "{source:?}: every macro is a codebook row");
        if source == CodeSource::Bank {
            let (seqs, _) = bank_sequences(&bank, &cb, 2).unwrap();
            codes.chunks(2).for_each(|c| assert!(seqs.contains(&c.to_vec()), "{c:?} is not a bank sequence"));
        }
    }
    // A continuous model has no codes to plan over.
    let cfg = ModelConfig::tiny();
    let plain = CpuBackend::new(&LoadedWeights::from_file(&model_file(&cfg, &random_params(&cfg, 1), false).unwrap(), cfg).unwrap(), 1).unwrap();
    let hc = HighConfig { horizon: 2, replan_every: 5, warm_start: true, warm_shift: 1, follow_new_subgoal: false, solver: HighSolver::Discrete(DiscreteConfig::new(8, 2, 2, CodeSource::Codebook)) };
    let e = HighLevel::new(&plain, hc, None, 3).err().expect("an error").to_string();
    assert!(e.contains("plans over a VQ codebook"), "{e}");
}

/// Runs 12 steps, encoding an observation only when asked.
fn run(p: &mut dyn Policy, wm: &mut CpuBackend) -> Vec<f32> {
    let goals = wm.encode(&frames(2, 200)).unwrap();
    p.reset(wm, &Episodes::new(goals, vec![0, 1]).unwrap()).unwrap();
    let mut acts = vec![];
    for s in 0..12 {
        let obs: Option<Latents> = p.needs_observation(s).then(|| wm.encode(&frames(2, s as u8)).unwrap());
        let a = p.act(wm, s, obs.as_ref()).unwrap();
        assert!(a.len() == 4 && a.iter().all(|v| v.is_finite()));
        acts.extend(a);
    }
    acts
}

#[test]
fn online_and_staged_execution_over_codes_run_and_are_seeded() {
    let mut wm = vq_backend();
    let bank = vq_bank(&mut wm);
    for source in [CodeSource::Codebook, CodeSource::Bank] {
        for staged in [false, true] {
            let make = |wm: &CpuBackend| -> Box<dyn Policy> {
                let low = LowLevel::new(wm, LowConfig::new(2, 1, CemConfig::new(8, 2, 3)), stats(), 3).unwrap();
                let h = high(wm, source, Some(bank.clone()));
                if staged {
                    Box::new(Staged::new(Targets::Planned(h), low, 6).unwrap())
                } else {
                    Box::new(Online::new(h, low))
                }
            };
            let a = run(make(&wm).as_mut(), &mut wm);
            assert_eq!(a, run(make(&wm).as_mut(), &mut wm), "{source:?} staged {staged}: seeded");
        }
    }
}
