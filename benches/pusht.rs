//! PushT speed: env steps/s (one env; 64 envs on 2 threads) and rendered frames/s (64, 224 px).
//! `cargo bench --bench pusht`; numbers go to docs/pusht.md.
use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use hilewm::env::pusht::expert::{expert_episode, ExpertConfig};
use hilewm::env::pusht::{step_many, PushT, Renderer, State};

/// A realistic action stream with contacts: the scripted expert's actions.
fn expert_actions() -> Vec<[f32; 2]> {
    let cfg = ExpertConfig { min_steps: 200, max_steps: 200, ..ExpertConfig::default() };
    (0..4).flat_map(|s| expert_episode(s, &cfg).unwrap().actions).collect()
}

fn expert_states(n: usize) -> Vec<State> {
    let cfg = ExpertConfig::default();
    (0..).flat_map(|s| expert_episode(s, &cfg).unwrap().states).step_by(7).take(n).collect()
}

fn bench_env(c: &mut Criterion) {
    let actions = expert_actions();
    let mut g = c.benchmark_group("pusht_env");
    g.throughput(Throughput::Elements(1));
    g.bench_function("step_single_env", |b| {
        let mut env = PushT::new();
        env.reset(0);
        let mut i = 0;
        b.iter(|| {
            i = (i + 1) % actions.len();
            if i % 200 == 0 {
                env.reset(i as u64);
            }
            env.step(actions[i])
        })
    });
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    g.throughput(Throughput::Elements(64));
    g.bench_function("step_64_envs_2_threads", |b| {
        let mut envs: Vec<PushT> = (0..64).map(|_| PushT::new()).collect();
        for (k, e) in envs.iter_mut().enumerate() {
            e.reset(k as u64);
        }
        let mut i = 0;
        b.iter(|| {
            i = (i + 1) % 200;
            let acts: Vec<[f32; 2]> = (0..64).map(|k| actions[(i + 13 * k) % actions.len()]).collect();
            pool.install(|| step_many(&mut envs, &acts).unwrap())
        })
    });
    g.finish();
}

fn bench_render(c: &mut Criterion) {
    let states = expert_states(64);
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    let two = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    let mut g = c.benchmark_group("pusht_render");
    g.throughput(Throughput::Elements(64));
    for size in [64usize, 224] {
        let r = Renderer::new(size).unwrap();
        g.bench_function(format!("frames_{size}px_1_thread"), |b| {
            b.iter_batched(|| (), |_| one.install(|| r.render_batch(&states)), BatchSize::SmallInput)
        });
        g.bench_function(format!("frames_{size}px_2_threads"), |b| {
            b.iter_batched(|| (), |_| two.install(|| r.render_batch(&states)), BatchSize::SmallInput)
        });
    }
    g.finish();
}

criterion_group!(benches, bench_env, bench_render);
criterion_main!(benches);
