//! The GEMM kernel alone at given shapes (the predictor's), as GFLOP/s, and the fraction of a
//! device's fp32 peak. Timing: many dispatches in one submit, wall clock around submit+wait,
//! so per-submit overhead is amortised; repetitions adapt to the device's speed.
use super::kernels::{Elem, GemmParams};
use super::program::ProgramBuilder;
use super::GpuContext;
use crate::Result;
use std::time::Instant;

/// Known fp32 FMA peaks (TFLOP/s) by adapter-name substring; None for unknown adapters
/// (software adapters have no meaningful peak). Pass `--peak-tflops` to override.
pub fn known_fp32_peak_tflops(adapter: &str) -> Option<f64> {
    let a = adapter.to_lowercase();
    let table: [(&str, f64); 10] = [
        ("h200", 67.0),
        ("h100 pcie", 51.2),
        ("h100", 67.0),
        ("a100", 19.5),
        ("l40s", 91.6),
        ("rtx 4090", 82.6),
        ("a10g", 31.2),
        ("l4", 30.3),
        ("t4", 8.1),
        ("v100", 15.7),
    ];
    table.iter().find(|(k, _)| a.contains(k)).map(|(_, v)| *v)
}

/// (rows, in, out) of one measured GEMM; None for the FLOP-weighted mean.
pub type GemmShape = Option<(usize, usize, usize)>;

/// GFLOP/s of `y[rows, dout] = x[rows, din] W^T + b` for each `(din, dout)`, then the
/// FLOP-weighted mean as the last entry (`shape` None); the weights and operand tiles in
/// `elem` (f16 needs the device's shader-f16).
pub fn gemm_gflops(ctx: &GpuContext, rows: usize, shapes: &[(usize, usize)], elem: Elem) -> Result<Vec<(GemmShape, f64)>> {
    let mut out = Vec::new();
    let (mut tf, mut tt) = (0.0, 0.0);
    for &(din, dout) in shapes {
        let x = ctx.buffer("bench x", (rows * din * 4) as u64);
        let w = ctx.buffer("bench w", (din * dout * 4) as u64);
        let b = ctx.buffer("bench b", (dout * 4) as u64);
        let y = ctx.buffer("bench y", (rows * dout * 4) as u64);
        let p = GemmParams::new(rows, dout, din).with_flags(true, super::kernels::Act::None, super::kernels::Residual::None);
        let flops = 2.0 * (rows * din * dout) as f64;
        let prog = |reps: usize| {
            let mut pb = ProgramBuilder::with_operands(ctx, elem);
            pb.stage("bench.gemm");
            for _ in 0..reps {
                pb.gemm(p, &x, &w, Some(&b), None, &y);
            }
            pb.finish()
        };
        // Warm-up (pipeline compile), then an estimate, then a run of ~0.3 s.
        let one = prog(1);
        ctx.run(&[&one], None)?;
        let t = Instant::now();
        ctx.run(&[&one], None)?;
        let est = t.elapsed().as_secs_f64().max(1e-6);
        let reps = ((0.3 / est) as usize).clamp(3, 2000);
        let many = prog(reps);
        ctx.run(&[&many], None)?;
        let t = Instant::now();
        ctx.run(&[&many], None)?;
        let dt = t.elapsed().as_secs_f64() / reps as f64;
        tf += flops;
        tt += dt;
        out.push((Some((rows, din, dout)), flops / dt / 1e9));
    }
    out.push((None, tf / tt.max(1e-12) / 1e9));
    Ok(out)
}

#[cfg(test)]
mod tests {
    #[test]
    fn peaks_by_name() {
        assert_eq!(super::known_fp32_peak_tflops("NVIDIA H100 80GB HBM3"), Some(67.0));
        assert_eq!(super::known_fp32_peak_tflops("NVIDIA H100 PCIe"), Some(51.2));
        assert_eq!(super::known_fp32_peak_tflops("llvmpipe (LLVM 15.0.6, 256 bits)"), None);
    }
}
