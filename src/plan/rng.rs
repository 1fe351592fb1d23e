//! Seeded random streams. Every episode gets its own ChaCha8 stream per purpose, keyed by the
//! run seed and the episode's id, so an episode's candidates do not depend on how many other
//! episodes share its batch, and per-env sampling can run in parallel deterministically.
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// What a stream is used for; separate purposes never share numbers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Purpose {
    Low = 1,
    High = 2,
    Bank = 3,
}

/// The stream for `purpose` of episode `id` under `seed`.
pub fn stream(seed: u64, purpose: Purpose, id: u64) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    key[8..16].copy_from_slice(&(purpose as u64).to_le_bytes());
    let mut r = ChaCha8Rng::from_seed(key);
    r.set_stream(id);
    r
}

/// One stream per episode id.
pub fn streams(seed: u64, purpose: Purpose, ids: &[u64]) -> Vec<ChaCha8Rng> {
    ids.iter().map(|&id| stream(seed, purpose, id)).collect()
}
