//! Projector / pred_proj: Linear -> BatchNorm1d (eval) -> GELU -> Linear, with the BatchNorm
//! folded into the first Linear at load (`W' = s W`, `b' = s (b - mean) + beta`,
//! `s = gamma / sqrt(var + eps)`).
use super::constants::BN_EPS;
use super::ops::{gelu_in_place, Linear};
use super::params::Params;

#[derive(Clone, Debug)]
pub struct ProjMlp {
    pub fc1: Linear,
    pub fc2: Linear,
}

impl ProjMlp {
    pub fn load(p: &Params) -> Self {
        // The first layer's raw tensors: it is packed once, after the fold.
        let fc1 = p.sub("net.0");
        let wt = fc1.t("weight");
        let (dout, mut w) = (wt.shape[0], wt.data.clone());
        let din = w.len() / dout.max(1);
        let mut b = fc1.get("bias").map_or_else(|| vec![0.0; dout], |t| t.data.clone());
        let bn = p.sub("net.1");
        let (g, beta, mean, var) = (bn.t("weight"), bn.t("bias"), bn.t("running_mean"), bn.t("running_var"));
        for o in 0..dout {
            // Fold in f64 so the folded weights are the exact f32 rounding of the BN formula.
            let s = g.data[o] as f64 / (var.data[o] as f64 + BN_EPS as f64).sqrt();
            for w in &mut w[o * din..(o + 1) * din] {
                *w = (*w as f64 * s) as f32;
            }
            b[o] = (s * (b[o] as f64 - mean.data[o] as f64) + beta.data[o] as f64) as f32;
        }
        // The folded first layer stays f32 whatever the tree's operands: BatchNorm's mean shift
        // makes its outputs small differences of large sums, which bf16 weights would swamp.
        ProjMlp { fc1: Linear::from_parts(w, Some(b), din, dout), fc2: p.linear("net.3") }
    }

    pub fn forward(&self, x: &[f32], rows: usize) -> Vec<f32> {
        let mut h = self.fc1.apply(x, rows);
        gelu_in_place(&mut h);
        self.fc2.apply(&h, rows)
    }
}
