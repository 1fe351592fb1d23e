//! Criterion benchmarks of the GPU backend on whatever adapter opens (none: prints why and
//! measures nothing). `HILEWM_BENCH_PRESET` picks the model (default `tiny`, sized for the
//! software adapter; use `lewm-pusht` on a real GPU): one 300-candidate x h 5 cost call,
//! 50 envs of it (not for `tiny`), and the GEMM kernel alone at the predictor's qkv shape.
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use hilewm::backend::gpu::kernels::GemmParams;
use hilewm::backend::gpu::program::ProgramBuilder;
use hilewm::backend::gpu::{GpuBackend, GpuContext, GpuOptions};
use hilewm::backend::{CandShape, Latents, WorldModel};
use hilewm::model::config::ModelConfig;
use hilewm::model::init::random_params;
use hilewm::model::load::LoadedWeights;
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let ctx = match GpuContext::open(None) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("*** SKIPPED GPU benchmarks: {e} ***");
            return;
        }
    };
    let preset = std::env::var("HILEWM_BENCH_PRESET").unwrap_or_else(|_| "tiny".into());
    let cfg = ModelConfig::preset(&preset).unwrap();
    let w = LoadedWeights { params: random_params(&cfg, 0), config: cfg.clone(), dtypes: Default::default() };
    let mut be = GpuBackend::with_context(ctx.clone(), &w, GpuOptions::default()).unwrap();
    let mut g = c.benchmark_group(format!("gpu-{preset}"));
    g.sample_size(10);
    let d = cfg.latent_dim();
    // 50 envs only at a real size: on the software adapter one such tiny call takes ~10 s.
    let env_counts: &[usize] = if preset == "tiny" { &[1] } else { &[1, 50] };
    for &envs in env_counts {
        let z = Latents::new(envs, d, (0..envs * d).map(|i| (i as f32 * 0.37).sin()).collect()).unwrap();
        let shape = CandShape { envs, cands: 300, horizon: 5, dim: cfg.block_dim() };
        let cands: Vec<f32> = (0..shape.len()).map(|i| (i as f32 * 0.11).cos()).collect();
        g.throughput(Throughput::Elements((envs * 300 * 9) as u64));
        g.bench_function(format!("low-costs-E{envs}x300xh5-token-passes"), |b| b.iter(|| black_box(be.low_costs(&z, &z, &cands, shape).unwrap())));
    }
    let p = &cfg.predictor;
    let (m, k, n) = (900, p.dim, 3 * p.inner());
    let x = ctx.buffer("x", (m * k * 4) as u64);
    let wb = ctx.buffer("w", (n * k * 4) as u64);
    let y = ctx.buffer("y", (m * n * 4) as u64);
    let mut pb = ProgramBuilder::new(&ctx);
    for _ in 0..20 {
        pb.gemm(GemmParams::new(m, n, k), &x, &wb, None, None, &y);
    }
    let prog = pb.finish();
    g.throughput(Throughput::Elements((20 * 2 * m * n * k) as u64));
    g.bench_function(format!("gemm-{m}x{k}x{n}-x20-flops"), |b| b.iter(|| ctx.run(&[&prog], None).unwrap()));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
