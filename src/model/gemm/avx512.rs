//! The 12 x 32 AVX-512F microkernel: two 16-lane accumulators per row.
use super::call::{Args, NR};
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
