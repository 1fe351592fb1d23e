//! f32 GEMM on weight matrices packed once, for the linear layers of the CPU backend:
//! `out[r, c] = beta * out[r, c] + bias[c] + sum_k x[r, k] * W[c, k]`, W in PyTorch
//! `[out, in]` layout.
//!
//! Why not a library: the predictor's products are short and wide (a few hundred rows,
//! K = 192 for qkv / fc1 / adaLN), where general-purpose GEMMs spend a tenth of their time
//! re-packing W on every call and, in matrixmultiply's case, use 256-bit vectors only. Packing
//! W once at load into column panels and running a 12 x 32 AVX-512 microkernel straight on the
//! row-major activations removes both. Machines without AVX-512 keep matrixmultiply
//! (`Linear` decides; see `available`).
//!
//! Each output element is one FMA chain over k in order, so a row's result does not depend on
//! how many rows are computed with it (the exact-savings tests rely on that).

/// Columns per packed panel: two 16-lane vectors.
pub const NR: usize = 32;
/// Rows per microkernel call: 12 x 2 accumulators + 2 weight vectors fit the 32 registers.
pub const MR: usize = 12;

/// W `[n, k]` as `ceil(n / NR)` panels, each `k` runs of NR consecutive columns
/// (`data[(p * k + kk) * NR + j] = W[p * NR + j, kk]`), zero beyond column n.
#[derive(Clone, Debug)]
pub struct PackedW {
    data: Vec<f32>,
    pub k: usize,
    pub n: usize,
}

impl PackedW {
    pub fn pack(w: &[f32], n: usize, k: usize) -> Self {
        assert_eq!(w.len(), n * k, "weight matrix is not [n, k]");
        let panels = n.div_ceil(NR);
        let mut data = vec![0.0f32; panels * k * NR];
        for c in 0..n {
            let (p, j) = (c / NR, c % NR);
            for kk in 0..k {
                data[(p * k + kk) * NR + j] = w[c * k + kk];
            }
        }
        PackedW { data, k, n }
    }

    pub fn panels(&self) -> usize {
        self.n.div_ceil(NR)
    }
}

/// Whether linear layers use the packed kernel: the CPU is x86-64 with AVX-512F and the
/// environment does not say `HILEWM_GEMM=matrixmultiply` (to compare both on one machine).
/// Decided once per process.
pub fn available() -> bool {
    static USE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *USE.get_or_init(|| {
        let forced_off = std::env::var("HILEWM_GEMM").is_ok_and(|v| v == "matrixmultiply");
        #[cfg(target_arch = "x86_64")]
        let cpu = std::is_x86_feature_detected!("avx512f");
        #[cfg(not(target_arch = "x86_64"))]
        let cpu = false;
        cpu && !forced_off
    })
}

/// The GEMM the linear layers use, for benchmark reports.
pub fn library() -> &'static str {
    if available() {
        "packed AVX-512 (hilewm)"
    } else {
        "matrixmultiply"
    }
}

/// Calls `kernel::<R>(args)` with R = `rows` (1 to MR): the microkernels are const generic in
/// their row count, so the accumulators of every R stay in registers.
macro_rules! for_rows {
    ($rows:expr, $($kernel:ident)::+, $args:expr) => {
        match $rows {
            12 => $($kernel)::+::<12>($args),
            11 => $($kernel)::+::<11>($args),
            10 => $($kernel)::+::<10>($args),
            9 => $($kernel)::+::<9>($args),
            8 => $($kernel)::+::<8>($args),
            7 => $($kernel)::+::<7>($args),
            6 => $($kernel)::+::<6>($args),
            5 => $($kernel)::+::<5>($args),
            4 => $($kernel)::+::<4>($args),
            3 => $($kernel)::+::<3>($args),
            2 => $($kernel)::+::<2>($args),
            _ => $($kernel)::+::<1>($args),
        }
    };
}
pub(crate) use for_rows;

/// The microkernel calls of panels `[p0, p1)` x `rows` rows, as `f(panel, first row, rows <=
/// MR)`: rows in chunks whose activations (`row_bytes` each) stay in L2 (~512 KB), within a
/// chunk panels outside and row blocks inside, so each weight panel is read once per chunk.
pub(crate) fn blocks(rows: usize, row_bytes: usize, p0: usize, p1: usize, mut f: impl FnMut(usize, usize, usize)) {
    let mc = ((512 * 1024 / row_bytes.max(1)) / MR * MR).max(MR);
    for c0 in (0..rows).step_by(mc) {
        for p in p0..p1 {
            for r0 in (c0..rows.min(c0 + mc)).step_by(MR) {
                f(p, r0, MR.min(rows - r0));
            }
        }
    }
}

/// Output columns of panels `[p0, p1)` for `rows` rows.
///
/// # Safety
/// `available()` is true; `x` holds `rows` rows of `w.k` floats at stride `x_stride`; `out`
/// holds `rows` rows at stride `out_stride` covering the columns of the panels (clipped at
/// `w.n`); `bias`, when given, has `w.n` entries; no other thread writes those columns.
#[allow(clippy::too_many_arguments)]
pub unsafe fn gemm_panels(
    x: *const f32,
    rows: usize,
    x_stride: usize,
    w: &PackedW,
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
        let accumulate = beta != 0.0;
        debug_assert!(beta == 0.0 || beta == 1.0, "beta is 0 (overwrite) or 1 (accumulate)");
        let k = w.k;
        // Each weight panel is read once per row chunk (from L3 the first time: a layer's W is
        // evicted by the other layers') and then from L1/L2.
        blocks(rows, 4 * k, p0, p1, |p, r0, mr| {
            let col = p * NR;
            let a = Args {
                x: x.add(r0 * x_stride),
                xs: x_stride,
                k,
                b: w.data.as_ptr().add(p * k * NR),
                bias: bias.map_or(std::ptr::null(), |v| v.as_ptr().add(col)),
                accumulate,
                out: out.add(r0 * out_stride + col),
                os: out_stride,
                ncols: NR.min(w.n - col),
            };
            for_rows!(mr, avx512::kernel, a);
        });
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = (x, rows, x_stride, w, bias, beta, out, out_stride, p0, p1);
        unreachable!("the packed GEMM is only available on x86-64");
    }
}

/// One microkernel call: `R` rows x one panel.
#[derive(Clone, Copy)]
struct Args {
    x: *const f32,
    xs: usize,
    k: usize,
    b: *const f32,
    bias: *const f32,
    accumulate: bool,
    out: *mut f32,
    os: usize,
    ncols: usize,
}

#[cfg(target_arch = "x86_64")]
pub(crate) mod avx512 {
    use super::{Args, NR};
    use std::arch::x86_64::*;

    /// The lane masks of the two 16-column halves of a panel with `ncols` live columns.
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(crate) fn masks(ncols: usize) -> (__mmask16, __mmask16) {
        let lo = if ncols >= 16 { 0xffff } else { ((1u32 << ncols) - 1) as __mmask16 };
        let hi = if ncols >= NR { 0xffff } else if ncols > 16 { ((1u32 << (ncols - 16)) - 1) as __mmask16 } else { 0 };
        (lo, hi)
    }

    /// The accumulators' start: the bias (or 0), plus the old output when accumulating.
    ///
    /// # Safety
    /// `bias` (unless null) and `R` rows of `out` at stride `os` cover the masked columns.
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(crate) unsafe fn start<const R: usize>(bias: *const f32, accumulate: bool, out: *const f32, os: usize, (lo, hi): (__mmask16, __mmask16)) -> ([__m512; R], [__m512; R]) {
        let mut acc0 = [_mm512_setzero_ps(); R];
        let mut acc1 = [_mm512_setzero_ps(); R];
        if !bias.is_null() {
            let (b0, b1) = (_mm512_maskz_loadu_ps(lo, bias), _mm512_maskz_loadu_ps(hi, bias.add(16)));
            for r in 0..R {
                acc0[r] = b0;
                acc1[r] = b1;
            }
        }
        if accumulate {
            for r in 0..R {
                let o = out.add(r * os);
                acc0[r] = _mm512_add_ps(acc0[r], _mm512_maskz_loadu_ps(lo, o));
                acc1[r] = _mm512_add_ps(acc1[r], _mm512_maskz_loadu_ps(hi, o.add(16)));
            }
        }
        (acc0, acc1)
    }

    /// Writes the accumulators' live columns to `R` rows of `out`.
    ///
    /// # Safety
    /// `R` rows of `out` at stride `os` cover the masked columns.
    #[target_feature(enable = "avx512f")]
    #[inline]
    pub(crate) unsafe fn finish<const R: usize>(acc0: &[__m512; R], acc1: &[__m512; R], out: *mut f32, os: usize, (lo, hi): (__mmask16, __mmask16)) {
        for r in 0..R {
            let o = out.add(r * os);
            _mm512_mask_storeu_ps(o, lo, acc0[r]);
            _mm512_mask_storeu_ps(o.add(16), hi, acc1[r]);
        }
    }

    /// `R` rows x 32 columns, accumulators in registers for the whole K.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn kernel<const R: usize>(a: Args) {
        let m = masks(a.ncols);
        let (mut acc0, mut acc1) = start::<R>(a.bias, a.accumulate, a.out, a.os, m);
        let mut b = a.b;
        for kk in 0..a.k {
            let b0 = _mm512_loadu_ps(b);
            let b1 = _mm512_loadu_ps(b.add(16));
            for r in 0..R {
                let v = _mm512_set1_ps(*a.x.add(r * a.xs + kk));
                acc0[r] = _mm512_fmadd_ps(v, b0, acc0[r]);
                acc1[r] = _mm512_fmadd_ps(v, b1, acc1[r]);
            }
            b = b.add(NR);
        }
        finish(&acc0, &acc1, a.out, a.os, m);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(x: &[f32], rows: usize, w: &[f32], n: usize, k: usize, bias: Option<&[f32]>, init: &[f32]) -> Vec<f32> {
        (0..rows * n)
            .map(|i| {
                let (r, c) = (i / n, i % n);
                let s: f64 = (0..k).map(|kk| x[r * k + kk] as f64 * w[c * k + kk] as f64).sum();
                (s + bias.map_or(0.0, |b| b[c] as f64) + init[i] as f64) as f32
            })
            .collect()
    }

    #[test]
    fn matches_naive_on_ragged_shapes() {
        if !available() {
            return;
        }
        let mut seed = 1u32;
        let mut rnd = || {
            seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
            (seed >> 8) as f32 / (1u32 << 24) as f32 - 0.5
        };
        for &(rows, k, n) in &[(1, 1, 1), (13, 7, 33), (25, 64, 48), (12, 192, 64), (5, 3, 17), (37, 40, 96)] {
            let x: Vec<f32> = (0..rows * k).map(|_| rnd()).collect();
            let w: Vec<f32> = (0..n * k).map(|_| rnd()).collect();
            let bias: Vec<f32> = (0..n).map(|_| rnd()).collect();
            let init: Vec<f32> = (0..rows * n).map(|_| rnd()).collect();
            let pw = PackedW::pack(&w, n, k);
            for (b, beta) in [(None, 0.0f32), (Some(&bias[..]), 0.0), (Some(&bias[..]), 1.0), (None, 1.0)] {
                let mut out = init.clone();
                unsafe { gemm_panels(x.as_ptr(), rows, k, &pw, b, beta, out.as_mut_ptr(), n, 0, pw.panels()) };
                let zero = vec![0.0; rows * n];
                let want = naive(&x, rows, &w, n, k, b, if beta == 0.0 { &zero } else { &init });
                for (g, e) in out.iter().zip(&want) {
                    assert!((g - e).abs() <= 1e-5 * (1.0 + e.abs()), "{rows}x{k}x{n}: {g} vs {e}");
                }
            }
        }
    }
}
