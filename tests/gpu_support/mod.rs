//! Shared by the GPU test binaries: one context per binary, loud skips without an adapter,
//! a hard failure with HILEWM_REQUIRE_GPU=1 (CI), and f64 reference helpers.
#![allow(dead_code)]
use hilewm::backend::gpu::{GpuContext, REQUIRE_GPU_ENV};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::{Arc, OnceLock};

static CTX: OnceLock<Result<Arc<GpuContext>, String>> = OnceLock::new();

/// The shared context, or None (after printing a loud SKIPPED line) when there is no adapter.
pub fn gpu(test: &str) -> Option<Arc<GpuContext>> {
    let r = CTX.get_or_init(|| GpuContext::open(None).map_err(|e| e.to_string()));
    match r {
        Ok(c) => Some(c.clone()),
        Err(e) => {
            if std::env::var(REQUIRE_GPU_ENV).as_deref() == Ok("1") {
                panic!("{REQUIRE_GPU_ENV}=1 but no GPU adapter: {e}");
            }
            // Written to the real stderr, past the test harness's capture, so a run without
            // an adapter says loudly what it did not test.
            use std::io::Write;
            let _ = writeln!(std::io::stderr(), "\n*** SKIPPED GPU TEST {test}: no adapter ({e}); set {REQUIRE_GPU_ENV}=1 to fail instead ***");
            None
        }
    }
}

pub fn rand_vec(rng: &mut ChaCha8Rng, n: usize, scale: f32) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-scale..scale)).collect()
}

pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// max_i |a_i - b_i| / max(|b_i|, 1e-2 * max_j |b_j|) within `tol`: relative error, with a
/// floor so entries that cancel to ~0 are judged against the data's scale; every value finite
/// (a NaN fails naming its position).
pub fn assert_close(what: &str, got: &[f32], want: &[f64], tol: f64) {
    let e = hilewm::tensor::assert_close(what, got, want, hilewm::tensor::Floor::OfScale(1e-2), tol);
    eprintln!("{what}: relative error {e:.3e} (tolerance {tol:.0e})");
}

/// erf in f64: Taylor series near 0, continued fraction for erfc in the tail.
pub fn erf64(x: f64) -> f64 {
    let a = x.abs();
    let r = if a < 2.5 {
        let mut term = a;
        let mut sum = a;
        let mut n = 0.0;
        loop {
            n += 1.0;
            term *= -a * a / n;
            let t = term / (2.0 * n + 1.0);
            sum += t;
            if t.abs() <= 1e-17 * sum.abs() || n > 300.0 {
                break;
            }
        }
        sum * 2.0 / std::f64::consts::PI.sqrt()
    } else {
        1.0 - erfc_tail(a)
    };
    r.copysign(x)
}

/// erfc(x) for x >= 2.5 by the Laplace continued fraction, evaluated backwards.
pub fn erfc_tail(x: f64) -> f64 {
    let mut f = 0.0;
    for k in (1..=120).rev() {
        f = (k as f64 / 2.0) / (x + f);
    }
    (-x * x).exp() / std::f64::consts::PI.sqrt() / (x + f)
}

/// 0.5 x (1 + erf(x/sqrt2)), precise on the negative tail too.
pub fn gelu64(x: f64) -> f64 {
    let u = x / std::f64::consts::SQRT_2;
    let one_plus_erf = if u < -2.5 { erfc_tail(-u) } else { 1.0 + erf64(u) };
    0.5 * x * one_plus_erf
}

pub fn silu64(x: f64) -> f64 {
    x / (1.0 + (-x).exp())
}
