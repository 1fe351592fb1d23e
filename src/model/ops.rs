//! Dense building blocks of the reference math, single-threaded: callers parallelise over
//! independent row blocks (images, candidate chunks), which keeps every GEMM large and
//! free of synchronisation.
use super::cpu_path;
use super::gemm::{self, PackedW};
use super::gemm_bf16::{self, Operands, PackedBf16};
use crate::tensor::Tensor;

/// `y = x W^T + b` with W in PyTorch `[out, in]` layout. Fields are read-only after
/// construction: `packed` is W packed for the GEMM that runs it.
#[derive(Clone, Debug)]
pub struct Linear {
    pub w: Vec<f32>,
    pub b: Option<Vec<f32>>,
    pub din: usize,
    pub dout: usize,
    packed: Packed,
}

/// Which GEMM a Linear runs, with W packed for it.
#[derive(Clone, Debug)]
enum Packed {
    /// matrixmultiply on the f32 W (`CpuPath::Matrixmultiply`).
    Library,
    F32(PackedW),
    Bf16(PackedBf16),
}

impl Linear {
    pub fn new_with(w: &Tensor, b: Option<&Tensor>, operands: Operands) -> Self {
        let dout = w.shape[0];
        let din = w.data.len() / dout.max(1);
        Self::from_parts_with(w.data.clone(), b.map(|t| t.data.clone()), din, dout, operands)
    }

    pub fn from_parts(w: Vec<f32>, b: Option<Vec<f32>>, din: usize, dout: usize) -> Self {
        Self::from_parts_with(w, b, din, dout, Operands::F32)
    }

    /// With bf16 operands W is packed in bf16 (`gemm_bf16::available()` must hold: the
    /// backend checks before building a bf16 model).
    pub fn from_parts_with(w: Vec<f32>, b: Option<Vec<f32>>, din: usize, dout: usize, operands: Operands) -> Self {
        assert_eq!(w.len(), din * dout, "weight is not [dout, din]");
        let packed = match operands {
            _ if din * dout == 0 => Packed::Library,
            Operands::Bf16 => {
                assert!(gemm_bf16::available(), "bf16 operands on a CPU without the bf16 kernel");
                Packed::Bf16(PackedBf16::pack(&w, dout, din))
            }
            Operands::F32 if cpu_path::path().packed() => Packed::F32(PackedW::pack(&w, dout, din)),
            Operands::F32 => Packed::Library,
        };
        Linear { w, b, din, dout, packed }
    }

    /// `out[rows, dout] = x[rows, din] W^T + b` (overwrites `out`).
    pub fn forward(&self, x: &[f32], rows: usize, out: &mut [f32]) {
        self.forward_strided(x, rows, self.din, out, self.dout, 0.0);
    }

    /// As `forward` but adds into `out` (a residual): `out += x W^T + b`.
    pub fn forward_add(&self, x: &[f32], rows: usize, out: &mut [f32]) {
        self.forward_strided(x, rows, self.din, out, self.dout, 1.0);
    }

    pub fn apply(&self, x: &[f32], rows: usize) -> Vec<f32> {
        let mut out = vec![0.0; rows * self.dout];
        self.forward(x, rows, &mut out);
        out
    }

    /// GEMM with explicit row strides of x and out; `beta` 0 overwrites, 1 accumulates.
    /// Large products are split by output columns over the current rayon pool: each part
    /// packs only its share of W, so small row counts (a few hundred candidates) do not pay
    /// for packing the whole weight matrix once per thread. Inside an already busy pool the
    /// halves simply run one after the other.
    pub fn forward_strided(&self, x: &[f32], rows: usize, x_stride: usize, out: &mut [f32], out_stride: usize, beta: f32) {
        self.forward_range(x, rows, x_stride, out, out_stride, beta, 0);
    }

    /// Output columns from `col0` on (e.g. the key / value part of a fused qkv projection),
    /// for callers to whom the columns before `col0` do not matter: whole GEMM panels are
    /// computed, so when `col0` is not a multiple of 32 a few columns before it are written too.
    pub fn forward_cols(&self, x: &[f32], rows: usize, x_stride: usize, out: &mut [f32], out_stride: usize, col0: usize) {
        self.forward_range(x, rows, x_stride, out, out_stride, 0.0, col0);
    }

    #[allow(clippy::too_many_arguments)]
    fn forward_range(&self, x: &[f32], rows: usize, x_stride: usize, out: &mut [f32], out_stride: usize, beta: f32, col0: usize) {
        if rows == 0 || col0 >= self.dout {
            return;
        }
        assert!(x.len() >= (rows - 1) * x_stride + self.din && out.len() >= (rows - 1) * out_stride + self.dout);
        let parts = rayon::current_num_threads().min(self.dout / 64).max(1);
        let big = rows * self.din * self.dout >= 1 << 22;
        let out_ptr = SendPtr(out.as_mut_ptr());
        // Split unit: packed panels, or 16 columns for matrixmultiply.
        let (unit, units) = match &self.packed {
            Packed::F32(p) => (gemm::NR, p.panels()),
            Packed::Bf16(p) => (gemm::NR, p.panels()),
            Packed::Library => (16, self.dout.div_ceil(16)),
        };
        let first = col0 / unit;
        // bf16: x rounded once, before the column parts split.
        let pairs = match &self.packed {
            Packed::Bf16(_) => gemm_bf16::round_rows(x, rows, x_stride, self.din),
            _ => Vec::new(),
        };
        let run = |u0: usize, u1: usize| {
            // SAFETY: parts write disjoint column ranges of `out`; bounds asserted above; a
            // bf16 Linear exists only where its kernel runs (`from_parts_with`).
            unsafe {
                match &self.packed {
                    Packed::F32(p) => gemm::gemm_panels(cpu_path::path(), x.as_ptr(), rows, x_stride, p, self.b.as_deref(), beta, out_ptr.0, out_stride, u0, u1),
                    Packed::Bf16(p) => gemm_bf16::gemm_panels(pairs.as_ptr(), rows, p.pairs(), p, self.b.as_deref(), beta, out_ptr.0, out_stride, u0, u1),
                    Packed::Library => self.gemm_cols(x, rows, x_stride, out_ptr, out_stride, beta, u0 * unit, (u1 * unit).min(self.dout)),
                }
            }
        };
        if parts > 1 && big {
            let step = (units - first).div_ceil(parts);
            rayon::scope(|s| {
                for u0 in (first..units).step_by(step) {
                    let u1 = (u0 + step).min(units);
                    let run = &run;
                    s.spawn(move |_| run(u0, u1));
                }
            });
        } else {
            run(first, units);
        }
    }

    /// Output columns `[c0, c1)` with matrixmultiply (`CpuPath::Matrixmultiply`): bias (when beta
    /// is 0 it replaces the old values), then sgemm.
    #[allow(clippy::too_many_arguments)]
    unsafe fn gemm_cols(&self, x: &[f32], rows: usize, x_stride: usize, out: SendPtr, out_stride: usize, beta: f32, c0: usize, c1: usize) {
        let out = out.0;
        let mut beta = beta;
        if let Some(b) = &self.b {
            for r in 0..rows {
                let o = std::slice::from_raw_parts_mut(out.add(r * out_stride + c0), c1 - c0);
                if beta == 0.0 {
                    o.copy_from_slice(&b[c0..c1]);
                } else {
                    o.iter_mut().zip(&b[c0..c1]).for_each(|(v, bi)| *v += bi);
                }
            }
            beta = 1.0;
        }
        matrixmultiply::sgemm(
            rows,
            self.din,
            c1 - c0,
            1.0,
            x.as_ptr(),
            x_stride as isize,
            1,
            self.w.as_ptr().add(c0 * self.din),
            1,
            self.din as isize,
            beta,
            out.add(c0),
            out_stride as isize,
            1,
        );
    }
}

#[derive(Clone, Copy)]
struct SendPtr(*mut f32);
// SAFETY: only used to hand disjoint column ranges of one output buffer to scoped threads.
unsafe impl Send for SendPtr {}
unsafe impl Sync for SendPtr {}

/// LayerNorm over the last dimension, optional affine.
#[derive(Clone, Debug)]
pub struct LayerNorm {
    pub weight: Option<Vec<f32>>,
    pub bias: Option<Vec<f32>>,
    pub eps: f32,
    pub dim: usize,
}

impl LayerNorm {
    pub fn affine(w: &Tensor, b: &Tensor, eps: f32) -> Self {
        LayerNorm { weight: Some(w.data.clone()), bias: Some(b.data.clone()), eps, dim: w.data.len() }
    }
    pub fn plain(dim: usize, eps: f32) -> Self {
        LayerNorm { weight: None, bias: None, eps, dim }
    }

    /// Normalizes each row of `x` into `out` (same shape).
    pub fn forward(&self, x: &[f32], out: &mut [f32]) {
        let d = self.dim;
        for (xr, or) in x.chunks_exact(d).zip(out.chunks_exact_mut(d)) {
            self.row(xr, or);
        }
    }

    #[inline]
    pub fn row(&self, xr: &[f32], or: &mut [f32]) {
        let d = self.dim as f32;
        let mean = lanes_sum(xr, |v| v) / d;
        let var = lanes_sum(xr, |v| (v - mean) * (v - mean)) / d;
        let inv = 1.0 / (var + self.eps).sqrt();
        match (&self.weight, &self.bias) {
            (Some(w), Some(b)) => {
                for i in 0..self.dim {
                    or[i] = (xr[i] - mean) * inv * w[i] + b[i];
                }
            }
            _ => {
                for i in 0..self.dim {
                    or[i] = (xr[i] - mean) * inv;
                }
            }
        }
    }

    pub fn apply(&self, x: &[f32]) -> Vec<f32> {
        let mut out = vec![0.0; x.len()];
        self.forward(x, &mut out);
        out
    }

    pub fn in_place(&self, x: &mut [f32]) {
        ln_in_place(self, x)
    }
}

/// Lanes of partial sums: a plain `iter().sum()` of f32 is one dependent add per element
/// (LLVM may not reassociate floats), which made the attention and the norms cost a fifth of
/// a rollout. 16 lanes vectorise.
const LANES: usize = 16;

#[inline(always)]
pub fn dot(a: &[f32], b: &[f32]) -> f32 {
    debug_assert_eq!(a.len(), b.len());
    let mut acc = [0.0f32; LANES];
    let (ca, cb) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let tail: f32 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ca.zip(cb) {
        for l in 0..LANES {
            acc[l] += x[l] * y[l];
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// Asks the CPU to bring `s` into cache (a hint: no effect on results, none off x86-64).
#[inline]
pub fn prefetch(s: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    for c in (0..s.len()).step_by(16) {
        // SAFETY: the address is inside `s`; prefetching never faults or writes.
        unsafe { std::arch::x86_64::_mm_prefetch::<{ std::arch::x86_64::_MM_HINT_T0 }>(s.as_ptr().add(c) as *const i8) }
    }
}

/// `sum_i f(x_i)` in lanes (see `dot`).
#[inline]
fn lanes_sum(x: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    let mut acc = [0.0f32; LANES];
    let c = x.chunks_exact(LANES);
    let tail: f32 = c.remainder().iter().map(|v| f(*v)).sum();
    for ch in c {
        for l in 0..LANES {
            acc[l] += f(ch[l]);
        }
    }
    acc.iter().sum::<f32>() + tail
}

multiversion! {
    fn ln_in_place(ln: &LayerNorm, x: &mut [f32]) {
        // Rows are normalised through a copy: `row` reads the whole row before writing.
        let (mut stack, mut heap) = ([0.0f32; 1024], Vec::new());
        let tmp: &mut [f32] = if ln.dim <= stack.len() {
            &mut stack[..ln.dim]
        } else {
            heap.resize(ln.dim, 0.0);
            &mut heap
        };
        for r in x.chunks_exact_mut(ln.dim) {
            ln.row(r, tmp);
            r.copy_from_slice(tmp);
        }
    }
}

/// GELU in its erf form, as PyTorch's default (not the tanh approximation).
#[inline]
pub fn gelu(x: f32) -> f32 {
    0.5 * x * (1.0 + erf(x * std::f32::consts::FRAC_1_SQRT_2))
}

/// erf for f32: x * P(x^2) / Q(x^2) on [-4, 4] (erf(4) = 1 - 1.5e-8), the rational form used
/// by Eigen and XLA. Max abs error 3.7e-7 against f64 erf (a few f32 ulp); branch-free so the
/// GELU loops vectorise, 10-15x faster than libm's erff, which dominated the MLP time.
#[inline(always)]
pub fn erf(x: f32) -> f32 {
    let x = x.clamp(-4.0, 4.0);
    let x2 = x * x;
    let mut p = x2 * -2.726_142_3e-10 + 2.770_681_4e-8;
    p = p * x2 + -2.101_024e-6;
    p = p * x2 + -5.692_506_4e-5;
    p = p * x2 + -7.349_906_3e-4;
    p = p * x2 + -2.954_6e-3;
    p = p * x2 + -1.609_603_3e-2;
    let mut q = x2 * -1.456_607_2e-5 + -2.133_740_6e-4;
    q = q * x2 + -1.682_827e-3;
    q = q * x2 + -7.373_329_2e-3;
    q = q * x2 + -1.426_474e-2;
    x * p / q
}

#[inline]
pub fn silu(x: f32) -> f32 {
    x / (1.0 + (-x).exp())
}

multiversion! {
    pub fn gelu_in_place(x: &mut [f32]) {
        x.iter_mut().for_each(|v| *v = gelu(*v));
    }
}

pub fn silu_in_place(x: &mut [f32]) {
    x.iter_mut().for_each(|v| *v = silu(*v));
}

multiversion! {
    /// Multi-head attention for one sequence group. `q` rows `[nq, qs]`, `k`/`v` rows `[nk, ks]`
    /// (row strides `qs`, `ks`, heads at `h*dh` inside a row). Query i may attend to keys
    /// `0..=limit(i)` (causal: `limit(i) = key_offset + i`), masked keys are skipped.
    /// Writes `out[nq, heads*dh]`.
    #[allow(clippy::too_many_arguments)]
    pub fn attention(
        q: &[f32],
        qs: usize,
        k: &[f32],
        v: &[f32],
        ks: usize,
        nq: usize,
        nk: usize,
        heads: usize,
        dh: usize,
        causal_offset: Option<usize>,
        key_mask: Option<&[bool]>,
        out: &mut [f32],
    ) {
        let scale = 1.0 / (dh as f32).sqrt();
        let inner = heads * dh;
        // Windows are a few tokens: scores live on the stack unless they are long.
        let (mut stack, mut heap) = ([0.0f32; 32], Vec::new());
        let scores: &mut [f32] = if nk <= stack.len() {
            &mut stack[..nk]
        } else {
            heap.resize(nk, 0.0);
            &mut heap
        };
        for i in 0..nq {
            let kmax = match causal_offset {
                Some(off) => (off + i + 1).min(nk),
                None => nk,
            };
            for h in 0..heads {
                let qi = &q[i * qs + h * dh..i * qs + (h + 1) * dh];
                let mut m = f32::NEG_INFINITY;
                for j in 0..kmax {
                    if key_mask.is_some_and(|km| !km[j]) {
                        scores[j] = f32::NEG_INFINITY;
                        continue;
                    }
                    let kj = &k[j * ks + h * dh..j * ks + (h + 1) * dh];
                    let s = dot(qi, kj) * scale;
                    scores[j] = s;
                    m = m.max(s);
                }
                let mut z = 0.0;
                for s in scores[..kmax].iter_mut() {
                    *s = if *s == f32::NEG_INFINITY { 0.0 } else { (*s - m).exp() };
                    z += *s;
                }
                let o = &mut out[i * inner + h * dh..i * inner + (h + 1) * dh];
                o.iter_mut().for_each(|x| *x = 0.0);
                for j in 0..kmax {
                    let p = scores[j] / z;
                    if p == 0.0 {
                        continue;
                    }
                    let vj = &v[j * ks + h * dh..j * ks + (h + 1) * dh];
                    o.iter_mut().zip(vj).for_each(|(x, y)| *x += p * y);
                }
            }
        }
    }
}
