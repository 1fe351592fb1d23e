//! Every policy on the real CPU backend with a tiny random model: runs, stays finite, and the
//! same seed gives the same actions.
use hilewm::backend::cpu::CpuBackend;
use hilewm::backend::{Frames, Latents, WorldModel};
use hilewm::model::config::{ActionStats, ModelConfig};
use hilewm::model::init::random_params;
use hilewm::plan::config::{BankSampling, CemConfig, EmpiricalConfig, HighConfig, HighSolver, LowConfig};
use hilewm::plan::empirical::{build_bank, BankSpec, EpisodeActions};
use hilewm::plan::policy::{Episodes, Flat, HighLevel, LowLevel, Online, Policy, Staged, Targets};
use hilewm::plan::rng::{stream, Purpose};
use hilewm::model::load::{model_file, LoadedWeights};
use std::sync::Arc;

fn backend() -> CpuBackend {
    let cfg = ModelConfig::tiny();
    let f = model_file(&cfg, &random_params(&cfg, 7), false).unwrap();
    CpuBackend::new(&LoadedWeights::from_file(&f, cfg).unwrap(), 2).unwrap()
}

fn frames(n: usize, salt: u8) -> Frames {
    Frames { count: n, height: 28, width: 28, data: (0..n * 28 * 28 * 3).map(|i| (i as u8).wrapping_mul(31).wrapping_add(salt)).collect() }
}

fn stats() -> ActionStats {
    ActionStats { mean: vec![0.1, -0.2], std: vec![1.5, 0.5] }
}

fn low_cfg() -> LowConfig {
    LowConfig::new(2, 1, CemConfig::new(8, 2, 3))
}

fn high(wm: &CpuBackend, solver: HighSolver, bank: Option<Arc<hilewm::plan::MacroBank>>) -> HighLevel {
    let cfg = HighConfig { horizon: 2, replan_every: 5, warm_start: true, warm_shift: 1, follow_new_subgoal: false, solver };
    HighLevel::new(wm, cfg, bank, 3).unwrap()
}

/// Runs 12 steps, encoding a fresh (step-dependent) observation only when asked.
fn run(p: &mut dyn Policy, wm: &mut CpuBackend) -> (Vec<f32>, usize) {
    let goals = wm.encode(&frames(3, 200)).unwrap();
    p.reset(wm, &Episodes::new(goals, vec![0, 1, 2]).unwrap()).unwrap();
    let (mut acts, mut encodes) = (vec![], 0);
    for s in 0..12 {
        let obs: Option<Latents> = if p.needs_observation(s) {
            encodes += 1;
            Some(wm.encode(&frames(3, s as u8)).unwrap())
        } else {
            None
        };
        let a = p.act(wm, s, obs.as_ref()).unwrap();
        assert_eq!(a.len(), 6);
        assert!(a.iter().all(|v| v.is_finite()));
        acts.extend(a);
    }
    (acts, encodes)
}

#[test]
fn policies_run_on_the_cpu_backend_and_are_seeded() {
    let mut wm = backend();
    let actions = EpisodeActions::new(2, (0..2 * 300).map(|i| ((i * 37) % 11) as f32 * 0.1 - 0.5).collect(), vec![0, 120, 200]).unwrap();
    let spec = BankSpec { entries: 40, stages: 2, chunk_len: 5, frameskip: 5 };
    let bank = Arc::new(build_bank(&mut wm, &actions, spec, &stats(), &mut stream(42, Purpose::Bank, 0)).unwrap());
    assert_eq!((bank.entries, bank.stages, bank.dim), (40, 2, 8));
    let gauss = HighSolver::Gaussian(CemConfig::new(8, 2, 3));
    let emp = HighSolver::Empirical(EmpiricalConfig { samples: 8, iterations: 2, topk: 3, lambda_res: 0.1, bank_size: 40, chunk_len: 5, sampling: BankSampling::Sequence });
    let make = |wm: &CpuBackend, which: usize| -> Box<dyn Policy> {
        let low = LowLevel::new(wm, low_cfg(), stats(), 3).unwrap();
        match which {
            0 => Box::new(Flat::new(low)),
            1 => Box::new(Online::new(high(wm, gauss.clone(), None), low)),
            2 => Box::new(Online::new(high(wm, emp.clone(), Some(bank.clone())), low)),
            _ => Box::new(Staged::new(Targets::Planned(high(wm, emp.clone(), Some(bank.clone()))), low, 6).unwrap()),
        }
    };
    for which in 0..4 {
        let (a, enc) = run(make(&wm, which).as_mut(), &mut wm);
        let (b, _) = run(make(&wm, which).as_mut(), &mut wm);
        assert_eq!(a, b, "policy {which} is seeded");
        let want = [3, 3, 3, 4][which]; // flat: 0,5,10; online adds nothing (h_replan 5 = r_l); staged: 0,5,6,11
        assert_eq!(enc, want, "policy {which} encodes only when it replans");
    }
}
