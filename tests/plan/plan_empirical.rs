//! Empirical-macro CEM and its bank (docs/planning.md section 5).
use crate::stub;

use hilewm::backend::CandShape;
use hilewm::model::config::ActionStats;
use hilewm::plan::cem::PlanShape;
use hilewm::plan::config::{BankSampling, EmpiricalConfig};
use hilewm::plan::empirical::{build_bank, empirical, BankSpec, EpisodeActions, MacroBank};
use hilewm::plan::rng::{stream, streams, Purpose};
use stub::Stub;

fn cfg(samples: usize, iterations: usize, topk: usize, lambda: f32, sampling: BankSampling) -> EmpiricalConfig {
    EmpiricalConfig { samples, iterations, topk, lambda_res: lambda, bank_size: 0, chunk_len: 5, sampling }
        .with_bank(8)
}

trait WithBank {
    fn with_bank(self, n: usize) -> Self;
}
impl WithBank for EmpiricalConfig {
    fn with_bank(mut self, n: usize) -> Self {
        self.bank_size = n;
        self
    }
}

/// 6 entries x 2 stages x 3 dims with distinct values.
fn bank() -> MacroBank {
    let data = (0..36).map(|v| v as f32 * 0.25 - 4.0).collect();
    MacroBank::new(6, 2, 3, data).unwrap()
}

fn is_entry(b: &MacroBank, x: &[f32]) -> Option<usize> {
    (0..b.entries).find(|&i| (0..b.stages).all(|k| b.stage(i, k) == &x[k * b.dim..(k + 1) * b.dim]))
}

/// Squared distance to the nearest bank entry: zero on the bank, so any residual only hurts.
fn off_support(b: &MacroBank, x: &[f32]) -> f32 {
    let per = b.stages * b.dim;
    (0..b.entries)
        .map(|i| b.data[i * per..(i + 1) * per].iter().zip(x).map(|(a, v)| (a - v).powi(2)).sum::<f32>())
        .fold(f32::INFINITY, f32::min)
}

#[test]
fn returns_a_bank_entry_when_the_residual_is_useless() {
    let b = bank();
    let shape = PlanShape { envs: 2, horizon: 2, dim: 3 };
    let mut rngs = streams(42, Purpose::High, &[0, 1]);
    let sol = empirical(&cfg(16, 5, 4, 0.5, BankSampling::Sequence), &b, shape, &mut rngs, |c, s| {
        Ok(c.chunks(s.horizon * s.dim).map(|x| off_support(&b, x)).collect())
    })
    .unwrap();
    for e in 0..2 {
        assert!(is_entry(&b, sol.env(e)).is_some(), "env {e} returns a bank entry exactly: {:?}", sol.env(e));
        assert_eq!(sol.best_cost[e], 0.0);
    }
}

#[test]
fn candidate_zero_is_a_pure_entry_and_sampling_modes_differ() {
    let b = bank();
    let shape = PlanShape { envs: 2, horizon: 2, dim: 3 };
    // With lambda_res 0.5 too: candidate 0 stays a pure entry while the others carry residuals.
    for mode in [BankSampling::Sequence, BankSampling::Independent] {
        let mut calls: Vec<Vec<f32>> = vec![];
        let mut rngs = streams(3, Purpose::High, &[0, 1]);
        empirical(&cfg(40, 3, 5, 0.5, mode), &b, shape, &mut rngs, |c, _| {
            calls.push(c.to_vec());
            Ok(c.chunks(6).map(|x| x.iter().sum()).collect())
        })
        .unwrap();
        for (i, it) in calls.iter().enumerate() {
            for e in 0..2 {
                let c0 = &it[e * 240..e * 240 + 6];
                assert!((0..2).all(|k| (0..6).any(|j| b.stage(j, k) == &c0[k * 3..k * 3 + 3])), "{mode:?} iteration {i} env {e}: candidate 0 {c0:?} is a pure bank entry at lambda_res 0.5");
                let others = it[e * 240 + 6..(e + 1) * 240].chunks(3).filter(|x| (0..6).any(|j| (0..2).any(|k| b.stage(j, k) == *x))).count();
                assert_eq!(others, 0, "{mode:?} iteration {i} env {e}: no other candidate is a pure stage");
            }
        }
        let mut calls: Vec<Vec<f32>> = vec![];
        let mut rngs = streams(3, Purpose::High, &[0, 1]);
        // lambda 0: the first iteration's candidates are exact anchors.
        empirical(&cfg(40, 3, 5, 0.0, mode), &b, shape, &mut rngs, |c, s| {
            calls.push(c.to_vec());
            let v: Vec<f32> = c.chunks(6).map(|x| x.iter().sum()).collect();
            assert_eq!(v.len(), s.envs * s.cands);
            Ok(v)
        })
        .unwrap();
        for it in &calls {
            for e in 0..2 {
                let c0 = &it[e * 240..e * 240 + 6];
                let pure = (0..2).all(|k| (0..6).any(|i| b.stage(i, k) == &c0[k * 3..k * 3 + 3]));
                assert!(pure, "candidate 0 is a pure bank entry (stage by stage)");
            }
        }
        let whole = calls[0].chunks(6).filter(|x| is_entry(&b, x).is_some()).count();
        match mode {
            BankSampling::Sequence => assert_eq!(whole, 80, "every anchor is one whole entry"),
            BankSampling::Independent => assert!(whole < 40, "stages come from different entries ({whole} whole)"),
        }
        // After a zero-residual iteration the residual std is clamped to 1e-3, not 0.
        let later = &calls[1];
        let near = later.chunks(3).all(|x| (0..6).any(|i| (0..2).any(|k| b.stage(i, k).iter().zip(x).all(|(a, v)| (a - v).abs() < 6e-3))));
        assert!(near, "iteration 1 stays within a few 1e-3 of anchors");
        assert!(later.chunks(6).any(|x| is_entry(&b, x).is_none()), "but the clamp keeps some spread");
    }
}

#[test]
fn residual_refit_moves_toward_the_rewarded_offset() {
    // One bank entry, so the anchor is known: the cost rewards a residual of +1 everywhere.
    let b = MacroBank::new(1, 1, 3, vec![0.5, -2.0, 3.0]).unwrap();
    let want: Vec<f32> = b.data.iter().map(|v| v + 1.0).collect();
    let shape = PlanShape { envs: 1, horizon: 1, dim: 3 };
    let mut first_resid = vec![];
    let mut rngs = streams(5, Purpose::High, &[0]);
    let sol = empirical(&cfg(200, 8, 20, 1.0, BankSampling::Sequence), &b, shape, &mut rngs, |c, s| {
        // Candidate 0 takes residual 0 in every iteration, even once the residual mean has moved
        // to +1: it is the anchor exactly. Candidate 1 shows where the residual distribution sits.
        assert_eq!(&c[0..3], &b.data[..], "candidate 0 is the pure bank entry");
        first_resid.push(c[3..6].iter().zip(&b.data).map(|(v, a)| v - a).collect::<Vec<f32>>());
        let v: Vec<f32> = c.chunks(3).map(|x| x.iter().zip(&want).map(|(v, w)| (v - w).powi(2)).sum()).collect();
        assert_eq!(v.len(), s.cands);
        Ok(v)
    })
    .unwrap();
    assert_eq!(&first_resid.len(), &8);
    for (x, w) in sol.plan.iter().zip(&want) {
        assert!((x - w).abs() < 0.1, "{:?} vs {want:?}", sol.plan);
    }
    let last = first_resid.last().unwrap();
    assert!(last.iter().all(|r| (r - 1.0).abs() < 0.2), "late residuals center on +1: {last:?}");
}

#[test]
fn same_seed_same_plan() {
    let b = bank();
    let shape = PlanShape { envs: 2, horizon: 2, dim: 3 };
    let run = |seed| {
        let mut rngs = streams(seed, Purpose::High, &[0, 1]);
        empirical(&cfg(30, 4, 5, 0.3, BankSampling::Independent), &b, shape, &mut rngs, |c, s: CandShape| {
            Ok(c.chunks(s.horizon * s.dim).map(|x| x.iter().map(|v| v.sin()).sum()).collect())
        })
        .unwrap()
    };
    assert_eq!(run(9), run(9));
    assert_ne!(run(9).plan, run(10).plan);
}

#[test]
fn horizon_beyond_the_bank_span_is_an_error() {
    let b = bank();
    let mut rngs = streams(1, Purpose::High, &[0]);
    let e = empirical(&cfg(4, 1, 2, 0.1, BankSampling::Sequence), &b, PlanShape { envs: 1, horizon: 3, dim: 3 }, &mut rngs, |_, s| {
        Ok(vec![0.0; s.cands])
    })
    .unwrap_err();
    assert!(e.to_string().contains("h_h 3 exceeds the bank's 2 stages"), "{e}");
    let mut c = cfg(4, 1, 5, 0.1, BankSampling::Sequence);
    assert!(c.validate("x").unwrap_err().to_string().contains("top-k 5"));
    c.topk = 2;
    c.lambda_res = -1.0;
    let e = c.validate("x").err().unwrap().to_string();
    assert!(e.contains("lambda_res must be finite and >= 0, got -1"), "{e}");
}

/// Actions that name their episode and step: [1000 * ep + t, -(1000 * ep + t)].
fn stream_of(lens: &[usize]) -> EpisodeActions {
    let (mut acts, mut starts, mut o) = (vec![], vec![], 0);
    for (ep, &l) in lens.iter().enumerate() {
        starts.push(o);
        for t in 0..l {
            let v = (1000 * ep + t) as f32;
            acts.extend([v, -v]);
        }
        o += l;
    }
    EpisodeActions::new(2, acts, starts).unwrap()
}

#[test]
fn bank_spans_are_contiguous_normalized_and_stay_inside_episodes() {
    let mut wm = Stub::new();
    let src = stream_of(&[30, 55, 49, 120]);
    let stats = ActionStats { mean: vec![1.0, -1.0], std: vec![2.0, 4.0] };
    // 2 stages x 5 tokens x frameskip 5 = 50 steps: only episodes 1 (55) and 3 (120) fit.
    let spec = BankSpec { entries: 5000, stages: 2, chunk_len: 5, frameskip: 5 };
    let mut rng = stream(42, Purpose::Bank, 0);
    let bank = build_bank(&mut wm, &src, spec, &stats, &mut rng).unwrap();
    assert_eq!((bank.entries, bank.stages, bank.dim), (5000, 2, 8));
    let calls = wm.take();
    assert_eq!(calls.len(), 3, "10000 chunks in batches of 4096");
    let mut eps = std::collections::BTreeSet::new();
    let mut starts = std::collections::BTreeSet::new();
    for i in 0..bank.entries {
        // Stub g: [first x, last y, len]. Undo the normalization to recover ep/step.
        let first = |k: usize| bank.stage(i, k)[0] * 2.0 + 1.0;
        let last = |k: usize| -(bank.stage(i, k)[1] * 4.0 - 1.0);
        let (a0, a1) = (first(0).round() as usize, first(1).round() as usize);
        assert_eq!(a1, a0 + 25, "stage 1 follows stage 0");
        assert_eq!(last(0).round() as usize, a0 + 24);
        assert_eq!(last(1).round() as usize, a0 + 49);
        assert_eq!(bank.stage(i, 0)[2], 5.0);
        let (ep, t) = (a0 / 1000, a0 % 1000);
        assert!(ep == 1 && t + 50 <= 55 || ep == 3 && t + 50 <= 120, "span ep {ep} start {t}");
        eps.insert(ep);
        starts.insert(a0);
    }
    assert_eq!(eps.len(), 2);
    assert_eq!(starts.len(), 6 + 71, "every valid start is drawn");
    let mut rng2 = stream(42, Purpose::Bank, 0);
    assert_eq!(build_bank(&mut wm, &src, spec, &stats, &mut rng2).unwrap(), bank, "seeded");
}

#[test]
fn bank_errors_name_the_problem() {
    let stats = ActionStats { mean: vec![0.0, 0.0], std: vec![1.0, 1.0] };
    let src = stream_of(&[30, 40]);
    let mut rng = stream(1, Purpose::Bank, 0);
    let spec = BankSpec { entries: 4, stages: 2, chunk_len: 5, frameskip: 5 };
    let e = build_bank(&mut Stub::new(), &src, spec, &stats, &mut rng).unwrap_err();
    assert!(e.to_string().contains("longer than every episode"), "{e}");
    let e = build_bank(&mut Stub::lewm_only(), &src, BankSpec { stages: 1, ..spec }, &stats, &mut rng).unwrap_err();
    assert!(e.to_string().contains("high level"), "{e}");
    let e = build_bank(&mut Stub::new(), &src, BankSpec { stages: 1, chunk_len: 16, ..spec }, &stats, &mut rng).unwrap_err();
    assert!(e.to_string().contains("max_seq_len"), "{e}");
    let e = EpisodeActions::new(2, vec![0.0; 6], vec![0, 3]).err().unwrap().to_string();
    assert!(e.contains("episode starts must begin at 0, increase strictly and stay inside the stream"), "{e}");
}
