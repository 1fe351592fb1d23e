//! Host-side cost of the planners (sampling, elites, refit) at the paper's sizes, with a
//! trivial cost so the backend's share is excluded: what a CEM iteration adds on top of the
//! model.
use criterion::{criterion_group, criterion_main, Criterion};
use hilewm::plan::cem::{gaussian, PlanShape};
use hilewm::plan::config::{BankSampling, CemConfig, EmpiricalConfig};
use hilewm::plan::empirical::{empirical, MacroBank};
use hilewm::plan::rng::{streams, Purpose};
use std::hint::black_box;

fn sum_cost(c: &[f32], s: hilewm::backend::CandShape) -> hilewm::Result<Vec<f32>> {
    Ok(c.chunks(s.horizon * s.dim).map(|x| x.iter().sum()).collect())
}

fn bench(c: &mut Criterion) {
    let ids: Vec<u64> = (0..50).collect();
    // Flat d = 25/50: 50 envs x 300 samples x 5 blocks x 10, one iteration of 30.
    let flat = CemConfig { iterations: 1, ..CemConfig::new(300, 1, 30) };
    let shape = PlanShape { envs: 50, horizon: 5, dim: 10 };
    c.bench_function("gaussian_iteration_50x300x5x10", |b| {
        let mut rngs = streams(42, Purpose::Low, &ids);
        b.iter(|| black_box(gaussian(&flat, shape, None, &mut rngs, sum_cost).unwrap()))
    });
    // Hi-LeWM-C d = 50: 50 envs x 1500 samples x 2 macros x 32, bank 65,536.
    let bank = MacroBank::new(65_536, 2, 32, (0..65_536 * 64).map(|i| ((i * 7919) % 1000) as f32 * 1e-3).collect()).unwrap();
    let emp = EmpiricalConfig { samples: 1500, iterations: 1, topk: 10, lambda_res: 0.2, bank_size: 65_536, chunk_len: 5, sampling: BankSampling::Sequence };
    let hshape = PlanShape { envs: 50, horizon: 2, dim: 32 };
    c.bench_function("empirical_iteration_50x1500x2x32", |b| {
        let mut rngs = streams(42, Purpose::High, &ids);
        b.iter(|| black_box(empirical(&emp, &bank, hshape, &mut rngs, sum_cost).unwrap()))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
