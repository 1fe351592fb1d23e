//! The AVX2 + FMA microkernel on the AVX-512 kernel's packed panels: a panel's 32 columns as
//! two halves of 16 (two 8-lane accumulators per row), at most 6 rows per call, so 12
//! accumulators, 2 weight vectors and the broadcast fit the 16 registers. Each output is the
//! same FMA chain over k as in the AVX-512 kernel: the same bits.
use super::call::{Args, NR};
use std::arch::x86_64::*;

/// Rows per microkernel call.
const MR2: usize = 6;
/// Columns per half panel.
const HALF: usize = NR / 2;

/// The `MR` x 32 block `a` (as `gemm_panels` hands it to every path): halves, then rows by 6.
///
/// # Safety
/// The CPU has AVX2 and FMA; `a` satisfies `gemm_panels`'s contract for `rows` rows.
pub(super) unsafe fn block(a: Args, rows: usize) {
    for half in 0..2 {
        let col = half * HALF;
        if col >= a.ncols {
            break;
        }
        for r0 in (0..rows).step_by(MR2) {
            let h = Args {
                x: a.x.add(r0 * a.xs),
                b: a.b.add(col),
                bias: if a.bias.is_null() { a.bias } else { a.bias.add(col) },
                out: a.out.add(r0 * a.os + col),
                ncols: (a.ncols - col).min(HALF),
                ..a
            };
            match (rows - r0).min(MR2) {
                6 => kernel::<6>(h),
                5 => kernel::<5>(h),
                4 => kernel::<4>(h),
                3 => kernel::<3>(h),
                2 => kernel::<2>(h),
                _ => kernel::<1>(h),
            }
        }
    }
}

/// Lane masks of the two 8-column vectors of a half panel with `ncols` (1 to 16) live columns.
#[target_feature(enable = "avx2,fma")]
#[inline]
fn masks(ncols: usize) -> (__m256i, __m256i) {
    let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
    let n = ncols as i32;
    (_mm256_cmpgt_epi32(_mm256_set1_epi32(n), lanes), _mm256_cmpgt_epi32(_mm256_set1_epi32(n - 8), lanes))
}

/// `R` rows x one half panel, accumulators in registers for the whole K.
#[target_feature(enable = "avx2,fma")]
unsafe fn kernel<const R: usize>(a: Args) {
    let (m0, m1) = masks(a.ncols);
    // As the AVX-512 kernel: the bias (0 where there is none), then the old output added.
    let mut acc0 = [_mm256_setzero_ps(); R];
    let mut acc1 = [_mm256_setzero_ps(); R];
    if !a.bias.is_null() {
        let (b0, b1) = (_mm256_maskload_ps(a.bias, m0), _mm256_maskload_ps(a.bias.add(8), m1));
        acc0 = [b0; R];
        acc1 = [b1; R];
    }
    if a.accumulate {
        for r in 0..R {
            let o = a.out.add(r * a.os);
            acc0[r] = _mm256_add_ps(acc0[r], _mm256_maskload_ps(o, m0));
            acc1[r] = _mm256_add_ps(acc1[r], _mm256_maskload_ps(o.add(8), m1));
        }
    }
    let mut b = a.b;
    for kk in 0..a.k {
        let w0 = _mm256_loadu_ps(b);
        let w1 = _mm256_loadu_ps(b.add(8));
        for r in 0..R {
            let v = _mm256_broadcast_ss(&*a.x.add(r * a.xs + kk));
            acc0[r] = _mm256_fmadd_ps(v, w0, acc0[r]);
            acc1[r] = _mm256_fmadd_ps(v, w1, acc1[r]);
        }
        b = b.add(NR);
    }
    for r in 0..R {
        let o = a.out.add(r * a.os);
        _mm256_maskstore_ps(o, m0, acc0[r]);
        _mm256_maskstore_ps(o.add(8), m1, acc1[r]);
    }
}
