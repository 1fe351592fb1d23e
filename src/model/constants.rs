//! The fixed numbers of the model definitions (docs/models.md): the input normalisation and
//! every LayerNorm / BatchNorm epsilon. Both backends take them from here, so a change to a
//! model's numerics is made once.

/// ImageNet channel means of frames scaled to [0, 1] (RGB).
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet channel standard deviations (RGB).
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// LayerNorm epsilon of the ViT encoder (the Hugging Face `ViTModel` default).
pub const VIT_LN_EPS: f32 = 1e-12;
/// Epsilon of the predictor's affine LayerNorms (`attn.norm`, `mlp.net.0`, `transformer.norm`).
pub const PREDICTOR_LN_EPS: f32 = 1e-5;
/// Epsilon of the affine-free LayerNorm under every AdaLN modulation of the predictor.
pub const MODULATION_LN_EPS: f32 = 1e-6;
/// Epsilon of the macro encoder's post-norm LayerNorms (`norm1`, `norm2`).
pub const MACRO_LN_EPS: f32 = 1e-5;
/// The config `kind` that marks a latent decoder probe file (`model::decoder`).
pub const DECODER_KIND: &str = "latent_decoder";
/// Epsilon of the latent decoder probe's LayerNorms (PyTorch's default; `model::decoder`).
pub const DECODER_LN_EPS: f32 = 1e-5;
/// Epsilon of the projectors' BatchNorm1d (folded into their first Linear at load).
pub const BN_EPS: f32 = 1e-5;

/// Channel `c` of a u8 pixel, scaled to [0, 1] and ImageNet-normalised.
#[inline]
pub fn normalize_pixel(v: u8, c: usize) -> f32 {
    (v as f32 / 255.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c]
}

/// Per-channel `(mean, 1 / std)` padded to four lanes, as the GPU kernels apply the
/// normalisation (a multiply by the reciprocal; within the parity tolerance of the division).
pub fn imagenet_mean_inv_std() -> ([f32; 4], [f32; 4]) {
    let (m, s) = (IMAGENET_MEAN, IMAGENET_STD);
    ([m[0], m[1], m[2], 0.0], [1.0 / s[0], 1.0 / s[1], 1.0 / s[2], 0.0])
}
