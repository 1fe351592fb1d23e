//! Action `Embedder`: Conv1d(kernel 1) = per-token Linear, then Linear, SiLU, Linear.
use super::ops::{silu_in_place, Linear};
use super::params::Params;

#[derive(Clone, Debug)]
pub struct Embedder {
    pub patch: Linear,
    pub fc1: Linear,
    pub fc2: Linear,
}

impl Embedder {
    pub fn load(p: &Params) -> Self {
        // Conv1d weight [out, in, 1] is a Linear weight [out, in].
        let w = p.t("patch_embed.weight");
        let patch = p.linear_from(w.data.clone(), Some(p.t("patch_embed.bias").data.clone()), w.shape[1], w.shape[0]);
        Embedder { patch, fc1: p.linear("embed.0"), fc2: p.linear("embed.2") }
    }

    /// `[rows, input_dim]` normalized action blocks -> `[rows, emb_dim]`.
    pub fn forward(&self, x: &[f32], rows: usize) -> Vec<f32> {
        let s = self.patch.apply(x, rows);
        let mut h = self.fc1.apply(&s, rows);
        silu_in_place(&mut h);
        self.fc2.apply(&h, rows)
    }
}
