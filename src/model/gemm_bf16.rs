//! bf16 GEMM for the CPU backend's `--precision bf16`, with the AVX512-BF16 instruction
//! `vdpbf16ps` (two bf16 products summed into each f32 lane): the same contract as the f32
//! packed GEMM (`gemm.rs`), `out[r, c] = beta * out[r, c] + bias[c] + sum_k x[r, k] * W[c, k]`,
//! with W and x rounded to bf16 (to nearest, ties to even) and every sum in f32.
//!
//! W is packed once, at load, into column panels of 32 whose k runs are interleaved in pairs
//! (`vdpbf16ps` consumes k two at a time); x is rounded to bf16 once per call, before the
//! column parts split, each row padded to an even length. On Zen 4 this runs twice the f32
//! kernel's FLOP rate (the instruction does twice the work of an FMA at the same rate).
//!
//! As in the f32 kernel a row's result depends only on that row, so the planners' exact
//! savings (which drop rows) give the same numbers in bf16 too.
//!
//! AMX-BF16 (`tdpbf16ps`) is not built: no machine this project runs on has it to test with.
use super::gemm::{blocks, for_rows, NR};

/// The operand type of a model's GEMMs on the CPU backend.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Operands {
    #[default]
    F32,
    /// bf16 operands, f32 sums (`available()` must hold).
    Bf16,
}

/// Environment variable that turns the bf16 kernel off (`HILEWM_BF16=off`): `--precision bf16`
/// is then refused as on a CPU without AVX512-BF16, which lets tests and users check the
/// refusal on any machine.
pub const BF16_ENV: &str = "HILEWM_BF16";

/// Whether this process can run the bf16 kernel: x86-64 with AVX512-F, -VL and -BF16, and
/// `HILEWM_BF16` is not `off`.
pub fn available() -> bool {
    static USE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *USE.get_or_init(|| cpu_has_avx512_bf16() && !std::env::var(BF16_ENV).is_ok_and(|v| v == "off"))
}

/// For test suites: whether the bf16 kernel runs in this process; if not, the skip is reported
/// (or fails under `HILEWM_REQUIRE_CPU_FEATURES=avx512_bf16`, see `cpu_path::skip_unless_required`).
pub fn test_can_run(what: &str) -> bool {
    if available() {
        return true;
    }
    let why = if cpu_has_avx512_bf16() { format!("{BF16_ENV}=off turned the kernel off") } else { super::cpu_path::lacking() };
    super::cpu_path::skip_unless_required("avx512_bf16", what, &why);
    false
}

/// The CPU's own answer, whatever the environment says.
pub fn cpu_has_avx512_bf16() -> bool {
    super::cpu_path::has_bf16_kernel_features()
}

/// f32 -> bf16 bits, to nearest with ties to even (what `vcvtneps2bf16` does), NaN kept a NaN.
pub fn to_bf16(v: f32) -> u16 {
    half::bf16::from_f32(v).to_bits()
}

/// bf16 bits -> f32 (exact).
pub fn from_bf16(b: u16) -> f32 {
    f32::from_bits((b as u32) << 16)
}

/// W `[n, k]` as `ceil(n / NR)` panels of `kp = ceil(k / 2)` pair runs:
/// `data[((p * kp + q) * NR + j) * 2 + t] = bf16(W[p * NR + j, 2 q + t])`, zero beyond n and k.
#[derive(Clone, Debug)]
pub struct PackedBf16 {
    data: Vec<u16>,
    pub k: usize,
    pub n: usize,
}

impl PackedBf16 {
    pub fn pack(w: &[f32], n: usize, k: usize) -> Self {
        assert_eq!(w.len(), n * k, "weight matrix is not [n, k]");
        let kp = k.div_ceil(2);
        let mut data = vec![0u16; n.div_ceil(NR) * kp * NR * 2];
        for c in 0..n {
            let (p, j) = (c / NR, c % NR);
            for kk in 0..k {
                data[((p * kp + kk / 2) * NR + j) * 2 + kk % 2] = to_bf16(w[c * k + kk]);
            }
        }
        PackedBf16 { data, k, n }
    }

    pub fn panels(&self) -> usize {
        self.n.div_ceil(NR)
    }

    /// Pairs per row of the activations this matrix multiplies.
    pub fn pairs(&self) -> usize {
        self.k.div_ceil(2)
    }
}

/// `rows` rows of `k` floats at stride `x_stride`, rounded to bf16 and laid out as
/// `ceil(k / 2)` pairs per row (a pair is one u32, the lower k in its low half), zero padded.
pub fn round_rows(x: &[f32], rows: usize, x_stride: usize, k: usize) -> Vec<u32> {
    let kp = k.div_ceil(2);
    let mut out = vec![0u32; rows * kp];
    if rows == 0 || k == 0 {
        return out;
    }
    assert!(x.len() >= (rows - 1) * x_stride + k, "activations shorter than rows x k");
    for r in 0..rows {
        let src = &x[r * x_stride..r * x_stride + k];
        let dst = &mut out[r * kp..(r + 1) * kp];
        #[cfg(target_arch = "x86_64")]
        if available() {
            // SAFETY: AVX512-F, -VL and -BF16 present (available()); src has k floats, dst room for ceil(k / 2) pairs.
            unsafe { avx512::round_row(src, dst) };
            continue;
        }
        for (q, d) in dst.iter_mut().enumerate() {
            let lo = to_bf16(src[2 * q]) as u32;
            let hi = src.get(2 * q + 1).map_or(0, |&v| to_bf16(v) as u32);
            *d = lo | hi << 16;
        }
    }
    out
}

/// Output columns of panels `[p0, p1)` for `rows` rows of pairs `xp` (from `round_rows`).
///
/// # Safety
/// `available()` is true; `xp` holds `rows` rows of `w.pairs()` pairs at stride `xp_stride`;
/// `out` holds `rows` rows at stride `out_stride` covering the columns of the panels (clipped
/// at `w.n`); `bias`, when given, has `w.n` entries; no other thread writes those columns.
#[allow(clippy::too_many_arguments)]
pub unsafe fn gemm_panels(
    xp: *const u32,
    rows: usize,
    xp_stride: usize,
    w: &PackedBf16,
    bias: Option<&[f32]>,
    beta: f32,
    out: *mut f32,
    out_stride: usize,
    p0: usize,
    p1: usize,
) {
    #[cfg(target_arch = "x86_64")]
    {
        debug_assert!(available());
        debug_assert!(beta == 0.0 || beta == 1.0, "beta is 0 (overwrite) or 1 (accumulate)");
        let kp = w.pairs();
        // As the f32 kernel: row chunks whose activations stay in L2, panels outside.
        blocks(rows, 4 * kp, p0, p1, |p, r0, mr| {
            let col = p * NR;
            let a = avx512::Args {
                x: xp.add(r0 * xp_stride),
                xs: xp_stride,
                kp,
                b: w.data.as_ptr().add(p * kp * NR * 2),
                bias: bias.map_or(std::ptr::null(), |v| v.as_ptr().add(col)),
                accumulate: beta != 0.0,
                out: out.add(r0 * out_stride + col),
                os: out_stride,
                ncols: NR.min(w.n - col),
            };
            for_rows!(mr, avx512::kernel, a);
        });
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (xp, rows, xp_stride, w, bias, beta, out, out_stride, p0, p1);
        unreachable!("the bf16 GEMM is only available on x86-64");
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::NR;
    use crate::model::gemm::avx512 as f32k;
    use std::arch::x86_64::*;

    /// One microkernel call: `R` rows x one panel.
    #[derive(Clone, Copy)]
    pub(super) struct Args {
        pub x: *const u32,
        pub xs: usize,
        pub kp: usize,
        pub b: *const u16,
        pub bias: *const f32,
        pub accumulate: bool,
        pub out: *mut f32,
        pub os: usize,
        pub ncols: usize,
    }

    /// `R` rows x 32 columns; each step takes one k pair: two 16-column vectors of W pairs,
    /// and per row its x pair broadcast to every lane.
    #[target_feature(enable = "avx512f,avx512bf16")]
    pub(super) unsafe fn kernel<const R: usize>(a: Args) {
        // Masks, start and store are the f32 kernel's: only the K loop differs.
        let m = f32k::masks(a.ncols);
        let (mut acc0, mut acc1) = f32k::start::<R>(a.bias, a.accumulate, a.out, a.os, m);
        let mut b = a.b;
        for q in 0..a.kp {
            let b0: __m512bh = std::mem::transmute(_mm512_loadu_si512(b as *const _));
            let b1: __m512bh = std::mem::transmute(_mm512_loadu_si512(b.add(2 * 16) as *const _));
            for r in 0..R {
                let v: __m512bh = std::mem::transmute(_mm512_set1_epi32(*a.x.add(r * a.xs + q) as i32));
                acc0[r] = _mm512_dpbf16_ps(acc0[r], v, b0);
                acc1[r] = _mm512_dpbf16_ps(acc1[r], v, b1);
            }
            b = b.add(2 * NR);
        }
        f32k::finish(&acc0, &acc1, a.out, a.os, m);
    }

    /// One row of floats to bf16 pairs, 16 floats (8 pairs) per instruction; the tail masked
    /// (masked-off floats read as 0, which is also the padding of an odd row). AVX512-VL for
    /// the 256-bit masked store: without it the store is a call, not an instruction.
    #[target_feature(enable = "avx512f,avx512bf16,avx512vl")]
    pub(super) unsafe fn round_row(src: &[f32], dst: &mut [u32]) {
        let k = src.len();
        let mut i = 0;
        while i < k {
            let n = (k - i).min(16);
            let m: __mmask16 = if n == 16 { 0xffff } else { ((1u32 << n) - 1) as __mmask16 };
            let v = _mm512_maskz_loadu_ps(m, src.as_ptr().add(i));
            let h: __m256i = std::mem::transmute(_mm512_cvtneps_pbh(v));
            let pairs = n.div_ceil(2);
            let pm: __mmask8 = if pairs == 8 { 0xff } else { ((1u32 << pairs) - 1) as __mmask8 };
            _mm256_mask_storeu_epi32(dst.as_mut_ptr().add(i / 2) as *mut i32, pm, h);
            i += 16;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// f64 sums of the bf16-rounded operands (what the kernel computes, up to f32 summation)
    /// and the sum of the magnitudes added (what that summation's error scales with).
    fn reference(x: &[f32], rows: usize, w: &[f32], n: usize, k: usize, bias: Option<&[f32]>, init: &[f32]) -> Vec<(f64, f64)> {
        let r16 = |v: f32| from_bf16(to_bf16(v)) as f64;
        (0..rows * n)
            .map(|i| {
                let (r, c) = (i / n, i % n);
                let terms: Vec<f64> = (0..k).map(|kk| r16(x[r * k + kk]) * r16(w[c * k + kk])).collect();
                let extra = bias.map_or(0.0, |b| b[c] as f64) + init[i] as f64;
                (terms.iter().sum::<f64>() + extra, terms.iter().map(|t| t.abs()).sum::<f64>() + extra.abs())
            })
            .collect()
    }

    fn rnd(seed: &mut u32) -> f32 {
        *seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
        (*seed >> 8) as f32 / (1u32 << 24) as f32 - 0.5
    }

    #[test]
    fn rounding_is_to_nearest_even_and_rows_pad_to_pairs() {
        assert_eq!(to_bf16(1.0), 0x3f80);
        // 1 + 2^-8 is halfway between 1 and 1 + 2^-7: ties to the even one, 1.
        assert_eq!(to_bf16(1.0 + 1.0 / 256.0), 0x3f80);
        // 1 + 3 * 2^-8 is halfway between 1 + 2^-7 (odd) and 1 + 2^-6: up to the even one.
        assert_eq!(to_bf16(1.0 + 3.0 / 256.0), 0x3f82);
        assert!(from_bf16(to_bf16(f32::NAN)).is_nan());
        let mut seed = 5;
        for k in [1usize, 2, 15, 16, 17, 33, 192] {
            let x: Vec<f32> = (0..3 * (k + 1)).map(|_| rnd(&mut seed) * 100.0).collect();
            let got = round_rows(&x, 3, k + 1, k);
            let kp = k.div_ceil(2);
            for r in 0..3 {
                for q in 0..kp {
                    let want_lo = to_bf16(x[r * (k + 1) + 2 * q]) as u32;
                    let want_hi = if 2 * q + 1 < k { to_bf16(x[r * (k + 1) + 2 * q + 1]) as u32 } else { 0 };
                    assert_eq!(got[r * kp + q], want_lo | want_hi << 16, "k {k} row {r} pair {q}");
                }
            }
        }
    }

    #[test]
    fn matches_the_rounded_f64_product_on_ragged_shapes() {
        if !test_can_run("the bf16 GEMM kernel test") {
            return;
        }
        let mut seed = 1u32;
        for &(rows, k, n) in &[(1, 1, 1), (13, 7, 33), (25, 64, 48), (12, 192, 64), (5, 3, 17), (37, 41, 96), (30, 1024, 40)] {
            let x: Vec<f32> = (0..rows * k).map(|_| rnd(&mut seed)).collect();
            let w: Vec<f32> = (0..n * k).map(|_| rnd(&mut seed)).collect();
            let bias: Vec<f32> = (0..n).map(|_| rnd(&mut seed)).collect();
            let init: Vec<f32> = (0..rows * n).map(|_| rnd(&mut seed)).collect();
            let pw = PackedBf16::pack(&w, n, k);
            let xp = round_rows(&x, rows, k, k);
            for (b, beta) in [(None, 0.0f32), (Some(&bias[..]), 0.0), (Some(&bias[..]), 1.0), (None, 1.0)] {
                let mut out = init.clone();
                unsafe { gemm_panels(xp.as_ptr(), rows, pw.pairs(), &pw, b, beta, out.as_mut_ptr(), n, 0, pw.panels()) };
                let zero = vec![0.0; rows * n];
                let want = reference(&x, rows, &w, n, k, b, if beta == 0.0 { &zero } else { &init });
                // Only the f32 sums differ from the reference: their rounding grows like sqrt(k)
                // ulps of the magnitudes summed (bf16 rounding of the operands would be ~2^-9).
                for (g, (e, mag)) in out.iter().zip(&want) {
                    let tol = 4.0 * (k as f64).sqrt() * f32::EPSILON as f64 * mag + 1e-7;
                    assert!((*g as f64 - e).abs() <= tol, "{rows}x{k}x{n}: {g} vs {e} (tolerance {tol:.1e})");
                }
            }
        }
    }
}
