//! ViT encoder in the Hugging Face `ViTModel` layout (pre-norm, LayerNorm eps 1e-12, no
//! pooler); the embedding is the CLS token of the final LayerNorm.
use super::config::VitConfig;
use super::constants::{normalize_pixel, VIT_LN_EPS as EPS};
use super::ops::{attention, gelu_in_place, LayerNorm, Linear};
use super::params::Params;

#[derive(Clone, Debug)]
pub struct VitLayer {
    pub ln1: LayerNorm,
    pub q: Linear,
    pub k: Linear,
    pub v: Linear,
    pub o: Linear,
    pub ln2: LayerNorm,
    pub fc1: Linear,
    pub fc2: Linear,
}

#[derive(Clone, Debug)]
pub struct Vit {
    pub cfg: VitConfig,
    /// The patch conv as a Linear over (channel, row, column) patches.
    pub patch: Linear,
    pub cls: Vec<f32>,
    pub pos: Vec<f32>,
    pub layers: Vec<VitLayer>,
    pub norm: LayerNorm,
}

impl Vit {
    pub fn load(p: &Params, cfg: &VitConfig) -> Self {
        let e = p.sub("embeddings");
        let pw = e.t("patch_embeddings.projection.weight");
        // Conv weight [D, 3, p, p] flattened per output row is a Linear over (c, ky, kx).
        let patch = e.linear_from(pw.data.clone(), Some(e.t("patch_embeddings.projection.bias").data.clone()), pw.data.len() / pw.shape[0], pw.shape[0]);
        let layers = (0..cfg.layers)
            .map(|i| {
                let l = p.sub(&format!("encoder.layer.{i}"));
                VitLayer {
                    ln1: l.layernorm("layernorm_before", EPS),
                    q: l.linear("attention.attention.query"),
                    k: l.linear("attention.attention.key"),
                    v: l.linear("attention.attention.value"),
                    o: l.linear("attention.output.dense"),
                    ln2: l.layernorm("layernorm_after", EPS),
                    fc1: l.linear("intermediate.dense"),
                    fc2: l.linear("output.dense"),
                }
            })
            .collect();
        Vit {
            cfg: cfg.clone(),
            patch,
            cls: e.t("cls_token").data.clone(),
            pos: e.t("position_embeddings").data.clone(),
            layers,
            norm: p.layernorm("layernorm", EPS),
        }
    }

    /// Patches `[grid*grid, 3*p*p]` of one HxWx3 u8 image, ImageNet-normalised, ordered as the
    /// conv weight (channel, row, column) and patches row-major over the grid.
    fn patches(&self, img: &[u8]) -> Vec<f32> {
        let (s, p, g) = (self.cfg.image_size, self.cfg.patch_size, self.cfg.grid());
        let mut out = vec![0.0f32; g * g * 3 * p * p];
        for gy in 0..g {
            for gx in 0..g {
                let row = &mut out[(gy * g + gx) * 3 * p * p..(gy * g + gx + 1) * 3 * p * p];
                for c in 0..3 {
                    for ky in 0..p {
                        for kx in 0..p {
                            row[(c * p + ky) * p + kx] = normalize_pixel(img[((gy * p + ky) * s + gx * p + kx) * 3 + c], c);
                        }
                    }
                }
            }
        }
        out
    }

    /// CLS outputs `[n, hidden]` of `n` images `[n, S, S, 3]`, one image at a time.
    pub fn forward(&self, imgs: &[u8], n: usize) -> Vec<f32> {
        let s = self.cfg.image_size;
        let d = self.cfg.hidden;
        let mut out = vec![0.0f32; n * d];
        for i in 0..n {
            let cls = self.forward_one(&imgs[i * s * s * 3..(i + 1) * s * s * 3]);
            out[i * d..(i + 1) * d].copy_from_slice(&cls);
        }
        out
    }

    fn forward_one(&self, img: &[u8]) -> Vec<f32> {
        let d = self.cfg.hidden;
        let t = self.cfg.tokens();
        let heads = self.cfg.heads;
        let dh = d / heads;
        let np = t - 1;
        let emb = self.patch.apply(&self.patches(img), np);
        let mut x = vec![0.0f32; t * d];
        x[..d].copy_from_slice(&self.cls);
        x[d..].copy_from_slice(&emb);
        x.iter_mut().zip(&self.pos).for_each(|(a, b)| *a += b);
        let nl = self.layers.len();
        for (li, l) in self.layers.iter().enumerate() {
            // Only the CLS row matters after the last layer's attention.
            let nq = if li + 1 == nl { 1 } else { t };
            let h = l.ln1.apply(&x);
            let q = l.q.apply(&h[..nq * d], nq);
            let k = l.k.apply(&h, t);
            let v = l.v.apply(&h, t);
            let mut a = vec![0.0f32; nq * d];
            attention(&q, d, &k, &v, d, nq, t, heads, dh, None, None, &mut a);
            x.truncate(nq * d);
            l.o.forward_add(&a, nq, &mut x);
            let h2 = l.ln2.apply(&x);
            let mut m = l.fc1.apply(&h2, nq);
            gelu_in_place(&mut m);
            l.fc2.forward_add(&m, nq, &mut x);
        }
        self.norm.apply(&x[..d])
    }
}
