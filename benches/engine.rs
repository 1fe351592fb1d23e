//! Criterion benchmarks of the CPU backend at the published LeWM size: encoder, one predictor
//! call of 300 candidates x h 5 (one CEM iteration of one env), and the GEMM at the qkv shape.
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use hilewm::backend::cpu::CpuBackend;
use hilewm::backend::{CandShape, Frames, Latents, WorldModel};
use hilewm::model::config::ModelConfig;
use hilewm::model::init::random_params;
use hilewm::model::ops::Linear;
use hilewm::model::load::{model_file, LoadedWeights};
use std::hint::black_box;

fn backend() -> CpuBackend {
    let cfg = ModelConfig::lewm_pusht();
    let f = model_file(&cfg, &random_params(&cfg, 0), false).unwrap();
    CpuBackend::new(&LoadedWeights::from_file(&f, cfg).unwrap(), 0).unwrap()
}

fn bench(c: &mut Criterion) {
    let mut be = backend();
    let mut g = c.benchmark_group("cpu-lewm-pusht");
    g.sample_size(10);
    let frames = Frames { count: 8, height: 224, width: 224, data: (0..8 * 224 * 224 * 3).map(|i| (i % 251) as u8).collect() };
    g.throughput(Throughput::Elements(8));
    g.bench_function("encode-8-images", |b| b.iter(|| black_box(be.encode(&frames).unwrap())));
    let ctx = Latents::new(1, 192, (0..192).map(|i| (i as f32 * 0.37).sin()).collect()).unwrap();
    let shape = CandShape { envs: 1, cands: 300, horizon: 5, dim: 10 };
    let cands: Vec<f32> = (0..shape.len()).map(|i| (i as f32 * 0.11).cos()).collect();
    g.throughput(Throughput::Elements(300 * 9));
    g.bench_function("predictor-300x5-token-passes", |b| b.iter(|| black_box(be.low_costs(&ctx, &ctx, &cands, shape).unwrap())));
    let lin = Linear::from_parts(vec![0.01; 192 * 3072], None, 192, 3072);
    let x = vec![0.5f32; 900 * 192];
    g.throughput(Throughput::Elements(2 * 900 * 192 * 3072));
    g.bench_function("gemm-900x192x3072-1thread-flops", |b| b.iter(|| black_box(lin.apply(&x, 900))));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
