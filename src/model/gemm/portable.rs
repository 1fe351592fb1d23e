//! The reference arithmetic of the packed GEMM in plain Rust: per output, the bias (or 0), plus
//! the old output when accumulating, then `mul_add` over k in order. `f32::mul_add` rounds once
//! (IEEE fusedMultiplyAdd) whether or not the CPU has FMA, so this is what the vector kernels
//! must equal bit for bit, and what a CPU without them runs.
use super::call::{Args, MR, NR};

/// `rows` (at most MR) rows x one panel.
///
/// # Safety
/// `a` satisfies `gemm_panels`'s contract for `rows` rows.
pub(super) unsafe fn block(a: Args, rows: usize) {
    debug_assert!(rows <= MR);
    let n = a.ncols;
    let mut acc = [[0.0f32; NR]; MR];
    for (r, row) in acc.iter_mut().enumerate().take(rows) {
        let o = a.out.add(r * a.os);
        for (j, v) in row.iter_mut().enumerate().take(n) {
            let start = if a.bias.is_null() { 0.0 } else { *a.bias.add(j) };
            *v = if a.accumulate { start + *o.add(j) } else { start };
        }
    }
    for kk in 0..a.k {
        let w = std::slice::from_raw_parts(a.b.add(kk * NR), NR);
        for (r, row) in acc.iter_mut().enumerate().take(rows) {
            let xv = *a.x.add(r * a.xs + kk);
            for (v, wj) in row.iter_mut().zip(w) {
                *v = xv.mul_add(*wj, *v);
            }
        }
    }
    for (r, row) in acc.iter().enumerate().take(rows) {
        std::ptr::copy_nonoverlapping(row.as_ptr(), a.out.add(r * a.os), n);
    }
}
