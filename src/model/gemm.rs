//! f32 GEMM on weight matrices packed once, for the linear layers of the CPU backend:
//! `out[r, c] = beta * out[r, c] + bias[c] + sum_k x[r, k] * W[c, k]`, W in PyTorch
//! `[out, in]` layout.
//!
//! Why not a library: the predictor's products are short and wide (a few hundred rows,
//! K = 192 for qkv / fc1 / adaLN), where general-purpose GEMMs spend a tenth of their time
//! re-packing W on every call and, in matrixmultiply's case, use 256-bit vectors only. Packing
//! W once at load into column panels and running a register-blocked microkernel straight on the
//! row-major activations removes both.
//!
//! Each output element is one FMA chain over k in order, so a row's result does not depend on
//! how many rows are computed with it (the exact-savings tests rely on that), nor on which
//! microkernel runs it: the AVX-512, AVX2 + FMA and portable kernels (`cpu_path`) give the same
//! bits.
#[cfg(target_arch = "x86_64")]
mod avx2;
mod call;
#[cfg(target_arch = "x86_64")]
pub(crate) mod avx512;
mod portable;

use super::cpu_path::{self, CpuPath};

pub use call::{MR, NR};
use call::Args;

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

/// The GEMM the linear layers use, for benchmark reports.
pub fn library() -> &'static str {
    cpu_path::path().describe()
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

/// Output columns of panels `[p0, p1)` for `rows` rows, on `path` (the process's
/// `cpu_path::path()`; tests compare the paths in one process).
///
/// # Safety
/// `path` is packed and runs on this CPU (`CpuPath::runs_here`); `x` holds `rows` rows of
/// `w.k` floats at stride `x_stride`; `out` holds `rows` rows at stride `out_stride` covering the
/// columns of the panels (clipped at `w.n`); `bias`, when given, has `w.n` entries; no other
/// thread writes those columns.
#[allow(clippy::too_many_arguments)]
pub unsafe fn gemm_panels(
    path: CpuPath,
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
    debug_assert!(path.packed() && path.runs_here());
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
            accumulate: beta != 0.0,
            out: out.add(r0 * out_stride + col),
            os: out_stride,
            ncols: NR.min(w.n - col),
        };
        match path {
            #[cfg(target_arch = "x86_64")]
            CpuPath::Avx512 => for_rows!(mr, avx512::kernel, a),
            #[cfg(target_arch = "x86_64")]
            CpuPath::Avx2 => avx2::block(a, mr),
            _ => portable::block(a, mr),
        }
    });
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

    /// The reference chain written out here, independently of the portable kernel.
    fn chain(x: &[f32], rows: usize, w: &[f32], n: usize, k: usize, bias: Option<&[f32]>, init: Option<&[f32]>) -> Vec<f32> {
        (0..rows * n)
            .map(|i| {
                let (r, c) = (i / n, i % n);
                let start = bias.map_or(0.0, |b| b[c]);
                let start = init.map_or(start, |o| start + o[i]);
                (0..k).fold(start, |acc, kk| x[r * k + kk].mul_add(w[c * k + kk], acc))
            })
            .collect()
    }

    /// Every packed path this CPU runs, on shapes that are not multiples of the kernels' 6 / 12
    /// rows or 8 / 16 / 32 columns, with strided rows: within 1e-5 of the f64 sum, bit for bit
    /// the reference chain, and no write outside the output's columns.
    #[test]
    fn every_path_is_the_reference_chain_bit_for_bit() {
        let mut seed = 1u32;
        let mut rnd = || {
            seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
            (seed >> 8) as f32 / (1u32 << 24) as f32 - 0.5
        };
        let paths = cpu_path::testable_paths("the GEMM kernel test");
        let shapes = [(1, 1, 1), (13, 7, 33), (25, 64, 48), (12, 192, 64), (5, 3, 17), (37, 40, 96), (7, 9, 15), (6, 5, 16), (11, 2, 31), (19, 33, 65), (2, 192, 8)];
        for &(rows, k, n) in &shapes {
            let (xs, os) = (k + 3, n + 5);
            let x: Vec<f32> = (0..rows * xs).map(|_| rnd()).collect();
            let xd: Vec<f32> = (0..rows * k).map(|i| x[i / k * xs + i % k]).collect();
            let w: Vec<f32> = (0..n * k).map(|_| rnd()).collect();
            let bias: Vec<f32> = (0..n).map(|_| rnd()).collect();
            let init: Vec<f32> = (0..rows * n).map(|_| rnd()).collect();
            let pw = PackedW::pack(&w, n, k);
            for (b, beta) in [(None, 0.0f32), (Some(&bias[..]), 0.0), (Some(&bias[..]), 1.0), (None, 1.0)] {
                let acc = (beta == 1.0).then_some(&init[..]);
                let want = chain(&xd, rows, &w, n, k, b, acc);
                let zero = vec![0.0; rows * n];
                let exact = naive(&xd, rows, &w, n, k, b, acc.unwrap_or(&zero));
                for &path in &paths {
                    let sentinel = 7.25f32;
                    let mut out = vec![sentinel; rows * os];
                    for i in 0..rows * n {
                        out[i / n * os + i % n] = init[i];
                    }
                    unsafe { gemm_panels(path, x.as_ptr(), rows, xs, &pw, b, beta, out.as_mut_ptr(), os, 0, pw.panels()) };
                    for i in 0..rows * n {
                        let (g, e) = (out[i / n * os + i % n], want[i]);
                        assert_eq!(g.to_bits(), e.to_bits(), "{}: {rows}x{k}x{n} beta {beta} bias {}: element {i} {g} vs {e}", path.name(), b.is_some());
                        assert!((g - exact[i]).abs() <= 1e-5 * (1.0 + exact[i].abs()), "{rows}x{k}x{n}: {g} vs f64 {}", exact[i]);
                    }
                    for r in 0..rows {
                        assert!(out[r * os + n..(r + 1) * os].iter().all(|v| *v == sentinel), "{}: {rows}x{k}x{n} wrote past column {n}", path.name());
                    }
                }
            }
        }
    }
}
