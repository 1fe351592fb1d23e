//! The promise of docs/planning.md: the same numbers for any thread count. The CPU backend at
//! 1, 2 and 5 threads (5 > the cores of a CI machine, and a count that splits no batch evenly)
//! gives every output of every `WorldModel` call bit for bit, on the tiny fixture model with
//! batches large enough that each thread count cuts them into different blocks.
use crate::fixture_support;
use hilewm::backend::cpu::CpuBackend;
use hilewm::backend::{CandShape, ChunkShape, Frames, Latents, WorldModel};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Every output of one run of each call, named, as bit patterns (so -0.0 and NaN compare too).
fn outputs(be: &mut CpuBackend) -> Vec<(&'static str, Vec<u32>)> {
    let cfg = be.config().clone();
    let (d, s) = (cfg.latent_dim(), cfg.encoder.image_size());
    let high = cfg.high.as_ref().expect("the tiny fixture is a Hi-LeWM");
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let mut r = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-1.5f32..1.5)).collect() };
    let (envs, cands) = (3, 41);
    let ctx = Latents::new(envs, d, r(envs * d)).unwrap();
    let goal = Latents::new(envs, d, r(envs * d)).unwrap();
    let low = CandShape { envs, cands, horizon: 5, dim: cfg.block_dim() };
    let acts = r(low.len());
    let hs = CandShape { envs, cands, horizon: 3, dim: high.macro_encoder.latent_dim };
    let macros = r(hs.len());
    let cs = ChunkShape { batch: 23, max_len: high.macro_encoder.max_seq_len.min(9), dim: cfg.block_dim() };
    let chunks = r(cs.batch * cs.max_len * cs.dim);
    let lens: Vec<u32> = (0..cs.batch).map(|i| 1 + (i * 5 % cs.max_len) as u32).collect();
    let mut px = ChaCha8Rng::seed_from_u64(22);
    let frames = Frames { count: 7, height: s, width: s, data: (0..7 * s * s * 3).map(|_| px.random::<u8>()).collect() };
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    vec![
        ("encode", bits(&be.encode(&frames).unwrap().data)),
        ("low_rollout", bits(&be.low_rollout(&ctx, &acts, low).unwrap().data)),
        ("low_costs", bits(&be.low_costs(&ctx, &goal, &acts, low).unwrap())),
        ("high_rollout", bits(&be.high_rollout(&ctx, &macros, hs).unwrap().data)),
        ("high_costs", bits(&be.high_costs(&ctx, &goal, &macros, hs).unwrap())),
        ("encode_macros", bits(&be.encode_macros(&chunks, &lens, cs).unwrap())),
    ]
}

#[test]
fn one_two_and_five_threads_give_the_same_bits() {
    let w = fixture_support::weights("tiny");
    let one = outputs(&mut CpuBackend::new(&w, 1).unwrap());
    for threads in [2, 5] {
        let got = outputs(&mut CpuBackend::new(&w, threads).unwrap());
        for ((name, a), (_, b)) in one.iter().zip(&got) {
            assert_eq!(a.len(), b.len(), "{name}: lengths");
            let first = a.iter().zip(b).position(|(x, y)| x != y);
            assert!(first.is_none(), "{name}: {threads} threads differ from 1 thread first at value {}: {} vs {}", first.unwrap(), f32::from_bits(b[first.unwrap()]), f32::from_bits(a[first.unwrap()]));
        }
    }
}
