//! hilewm's conv encoder (config `encoder.kind = "cnn"`): stride-2 Conv2d + exact GELU layers,
//! then a Linear over the flattened last map. The math runs channels-last (NHWC): each conv is
//! an im2col into rows of (ky, kx, channel) patches and one GEMM over all images, so the conv
//! weights are permuted once at load from PyTorch's [out, in, ky, kx], and the fc weight's
//! columns from PyTorch's (channel, row, column) flatten order to (row, column, channel).
use super::config::CnnConfig;
use super::ops::{gelu_in_place, Linear};
use super::params::Params;
use super::constants::normalize_pixel;

#[derive(Clone, Debug)]
pub struct Cnn {
    pub cfg: CnnConfig,
    /// Per layer: `[c_out, k*k*c_in]` over (ky, kx, c_in) patches.
    pub convs: Vec<Linear>,
    /// `[hidden, s*s*C]` over the NHWC-flattened last map.
    pub fc: Linear,
}

/// PyTorch conv weight `[co, ci, k, k]` -> `[co, (ky, kx, ci)]`.
pub fn conv_weight_nhwc(w: &[f32], co: usize, ci: usize, k: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; w.len()];
    for o in 0..co {
        for c in 0..ci {
            for t in 0..k * k {
                out[(o * k * k + t) * ci + c] = w[(o * ci + c) * k * k + t];
            }
        }
    }
    out
}

/// fc weight `[h, (c, y, x)]` -> `[h, (y, x, c)]` for a last map of `c` channels, `s*s` cells.
pub fn fc_weight_nhwc(w: &[f32], h: usize, c: usize, s: usize) -> Vec<f32> {
    let cells = s * s;
    let mut out = vec![0.0f32; w.len()];
    for r in 0..h {
        for ch in 0..c {
            for cell in 0..cells {
                out[(r * cells + cell) * c + ch] = w[(r * c + ch) * cells + cell];
            }
        }
    }
    out
}

impl Cnn {
    pub fn load(p: &Params, cfg: &CnnConfig) -> Self {
        let convs = (0..cfg.channels.len())
            .map(|i| {
                let l = p.sub(&format!("convs.{i}"));
                let (co, ci, k) = (cfg.channels[i], cfg.in_channels(i), cfg.kernels[i]);
                let w = conv_weight_nhwc(&l.t("weight").data, co, ci, k);
                l.linear_from(w, Some(l.t("bias").data.clone()), k * k * ci, co)
            })
            .collect();
        let f = p.sub("fc");
        let c = *cfg.channels.last().expect("validated: at least one conv");
        let w = fc_weight_nhwc(&f.t("weight").data, cfg.hidden, c, cfg.final_size());
        let fc = f.linear_from(w, Some(f.t("bias").data.clone()), cfg.flat(), cfg.hidden);
        Cnn { cfg: cfg.clone(), convs, fc }
    }

    /// Embeddings `[n, hidden]` of `n` images `[n, S, S, 3]`, all images in each GEMM.
    pub fn forward(&self, imgs: &[u8], n: usize) -> Vec<f32> {
        let s = self.cfg.image_size;
        // ImageNet-normalised NHWC input; the convs' zero padding lies outside it.
        let mut x: Vec<f32> = imgs[..n * s * s * 3].iter().enumerate().map(|(i, &v)| normalize_pixel(v, i % 3)).collect();
        let mut side = s;
        for (i, conv) in self.convs.iter().enumerate() {
            let (ci, k) = (self.cfg.in_channels(i), self.cfg.kernels[i]);
            let cols = im2col(&x, n, side, ci, k);
            side /= 2;
            x = conv.apply(&cols, n * side * side);
            gelu_in_place(&mut x);
        }
        self.fc.apply(&x, n)
    }
}

/// Patches of a stride-2, padding k/2 convolution over `n` NHWC maps `side x side x c`:
/// rows (image, oy, ox), columns (ky, kx, channel); taps outside the map are 0.
pub fn im2col(x: &[f32], n: usize, side: usize, c: usize, k: usize) -> Vec<f32> {
    let (so, pad) = (side / 2, k / 2);
    let width = k * k * c;
    let mut out = vec![0.0f32; n * so * so * width];
    for (r, row) in out.chunks_exact_mut(width).enumerate() {
        let (b, oy, ox) = (r / (so * so), r / so % so, r % so);
        for ky in 0..k {
            let Some(iy) = (2 * oy + ky).checked_sub(pad).filter(|&y| y < side) else { continue };
            for kx in 0..k {
                let Some(ix) = (2 * ox + kx).checked_sub(pad).filter(|&v| v < side) else { continue };
                let src = ((b * side + iy) * side + ix) * c;
                row[(ky * k + kx) * c..][..c].copy_from_slice(&x[src..src + c]);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A direct PyTorch-layout convolution (NCHW weights, stride 2, zero padding k/2) of one
    /// map, the definition the im2col + permuted weights must reproduce.
    fn direct_conv(x_chw: &[f32], side: usize, ci: usize, w: &[f32], bias: &[f32], co: usize, k: usize) -> Vec<f32> {
        let (so, pad) = (side / 2, (k / 2) as isize);
        let mut out = vec![0.0f32; co * so * so];
        for o in 0..co {
            for oy in 0..so {
                for ox in 0..so {
                    let mut acc = bias[o];
                    for c in 0..ci {
                        for ky in 0..k {
                            for kx in 0..k {
                                let (iy, ix) = (2 * oy as isize + ky as isize - pad, 2 * ox as isize + kx as isize - pad);
                                if iy >= 0 && ix >= 0 && (iy as usize) < side && (ix as usize) < side {
                                    acc += w[((o * ci + c) * k + ky) * k + kx] * x_chw[(c * side + iy as usize) * side + ix as usize];
                                }
                            }
                        }
                    }
                    out[(o * so + oy) * so + ox] = acc;
                }
            }
        }
        out
    }

    #[test]
    fn im2col_gemm_matches_a_direct_convolution() {
        let (side, ci, co, k) = (6, 2, 3, 5);
        let x_chw: Vec<f32> = (0..ci * side * side).map(|i| ((i * 7919) % 23) as f32 / 11.0 - 1.0).collect();
        let w: Vec<f32> = (0..co * ci * k * k).map(|i| ((i * 104_729) % 17) as f32 / 8.0 - 1.0).collect();
        let bias = [0.5, -0.25, 0.125];
        let want = direct_conv(&x_chw, side, ci, &w, &bias, co, k);
        let mut x_hwc = vec![0.0f32; x_chw.len()];
        for c in 0..ci {
            for p in 0..side * side {
                x_hwc[p * ci + c] = x_chw[c * side * side + p];
            }
        }
        let lin = Linear::from_parts(conv_weight_nhwc(&w, co, ci, k), Some(bias.to_vec()), k * k * ci, co);
        let got = lin.apply(&im2col(&x_hwc, 1, side, ci, k), 9);
        for o in 0..co {
            for p in 0..9 {
                assert!((got[p * co + o] - want[o * 9 + p]).abs() < 1e-5, "channel {o} cell {p}: {} vs {}", got[p * co + o], want[o * 9 + p]);
            }
        }
    }

    #[test]
    fn fc_permutation_matches_the_pytorch_flatten() {
        let (h, c, s) = (2, 3, 2);
        let w: Vec<f32> = (0..h * c * s * s).map(|i| i as f32).collect();
        let x_chw: Vec<f32> = (0..c * s * s).map(|i| (i as f32).sin()).collect();
        let mut x_hwc = vec![0.0f32; x_chw.len()];
        for ch in 0..c {
            for p in 0..s * s {
                x_hwc[p * c + ch] = x_chw[ch * s * s + p];
            }
        }
        let wp = fc_weight_nhwc(&w, h, c, s);
        for r in 0..h {
            let a: f32 = (0..c * s * s).map(|j| w[r * c * s * s + j] * x_chw[j]).sum();
            let b: f32 = (0..c * s * s).map(|j| wp[r * c * s * s + j] * x_hwc[j]).sum();
            assert!((a - b).abs() < 1e-5);
        }
    }
}
