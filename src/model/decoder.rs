//! The latent-to-pixel decoder probe (docs/models.md section 5; trained by
//! train/train_decoder.py, a diagnostic only): one latent `[D]` -> Linear -> the single memory
//! token; a learned grid of patch queries through pre-LayerNorm blocks (self-attention over the
//! queries, cross-attention to the memory token, GELU MLP), a final LayerNorm and a linear patch
//! head -> an ImageNet-normalized image `[S, S, 3]`.
//!
//! With one memory token each query's softmax weight on it is exactly 1, so the cross-attention
//! adds `proj(v(memory))` to every query (as the predictor's `first_token_value`): its query
//! projection and `norm2` are validated but do not change the output.
use super::constants::{DECODER_KIND as KIND, DECODER_LN_EPS as EPS, IMAGENET_MEAN, IMAGENET_STD};
use super::load::check_tensors;
use super::names::ParamSpec;
use super::ops::{attention, gelu_in_place, LayerNorm, Linear};
use super::params::Params;
use crate::weights::{format_error, TensorFile};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// `__metadata__["config"]` of a decoder file (with `"kind": "latent_decoder"`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DecoderConfig {
    pub latent_dim: usize,
    pub image_size: usize,
    pub patch_size: usize,
    pub width: usize,
    pub depth: usize,
    pub heads: usize,
    pub mlp_ratio: usize,
}

impl DecoderConfig {
    pub fn grid(&self) -> usize {
        self.image_size / self.patch_size
    }

    /// The config of a file's metadata JSON; another `kind` (a world model file) or a bad
    /// field is an error naming it.
    pub fn from_json(v: &serde_json::Value) -> Result<Self> {
        let kind = v.get("kind").and_then(|k| k.as_str());
        if kind != Some(KIND) {
            return Err(Error::config(format!(
                "not a latent decoder config (its \"kind\" is {}, not \"{KIND}\"; decoders are made by train/train_decoder.py)",
                kind.map(|k| format!("\"{k}\"")).unwrap_or_else(|| "absent".into())
            )));
        }
        let mut v = v.clone();
        v.as_object_mut().expect("an object: it has a kind").remove("kind");
        let c: DecoderConfig = serde_json::from_value(v).map_err(|e| Error::config(format!("decoder config: {e}")))?;
        c.validate()?;
        Ok(c)
    }

    pub fn to_json(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(self).expect("plain fields");
        v["kind"] = KIND.into();
        v
    }

    pub fn validate(&self) -> Result<()> {
        let fields = [
            ("latent_dim", self.latent_dim),
            ("image_size", self.image_size),
            ("patch_size", self.patch_size),
            ("width", self.width),
            ("depth", self.depth),
            ("heads", self.heads),
            ("mlp_ratio", self.mlp_ratio),
        ];
        if let Some((k, _)) = fields.iter().find(|(_, v)| *v == 0) {
            return Err(Error::config(format!("decoder config: {k} must be >= 1")));
        }
        if !self.image_size.is_multiple_of(self.patch_size) {
            return Err(Error::config(format!("decoder config: image_size {} is not a multiple of patch_size {}", self.image_size, self.patch_size)));
        }
        if !self.width.is_multiple_of(self.heads) {
            return Err(Error::config(format!("decoder config: width {} is not a multiple of heads {}", self.width, self.heads)));
        }
        Ok(())
    }

    /// Every tensor of a decoder file: name and shape (the PyTorch state_dict).
    pub fn expected_tensors(&self) -> Vec<ParamSpec> {
        let (w, p) = (self.width, self.patch_size);
        let mut v: Vec<(String, Vec<usize>)> = Vec::new();
        let mut linear = |name: &str, out: usize, inp: usize| {
            v.push((format!("{name}.weight"), vec![out, inp]));
            v.push((format!("{name}.bias"), vec![out]));
        };
        linear("latent_proj", w, self.latent_dim);
        for i in 0..self.depth {
            let b = format!("blocks.{i}");
            linear(&format!("{b}.self_attn.qkv"), 3 * w, w);
            linear(&format!("{b}.self_attn.proj"), w, w);
            linear(&format!("{b}.cross_attn.q"), w, w);
            linear(&format!("{b}.cross_attn.kv"), 2 * w, w);
            linear(&format!("{b}.cross_attn.proj"), w, w);
            linear(&format!("{b}.mlp.fc1"), self.mlp_ratio * w, w);
            linear(&format!("{b}.mlp.fc2"), w, self.mlp_ratio * w);
        }
        linear("head", p * p * 3, w);
        // LayerNorms: weight and bias [width].
        let norms = (0..self.depth).flat_map(|i| (1..=3).map(move |k| format!("blocks.{i}.norm{k}"))).chain(["norm".to_string()]);
        for n in norms {
            v.push((format!("{n}.weight"), vec![w]));
            v.push((format!("{n}.bias"), vec![w]));
        }
        v.push(("queries".into(), vec![self.grid() * self.grid(), w]));
        v.into_iter()
            .map(|(name, shape)| {
                let module = name.split('.').next().unwrap_or("").to_string();
                ParamSpec { name, shape, trainable: true, module }
            })
            .collect()
    }
}

#[derive(Clone, Debug)]
struct Block {
    norm1: LayerNorm,
    qkv: Linear,
    proj: Linear,
    /// The value half of `cross_attn.kv` (rows width..2 width).
    cross_v: Linear,
    cross_proj: Linear,
    norm3: LayerNorm,
    fc1: Linear,
    fc2: Linear,
}

#[derive(Clone, Debug)]
pub struct Decoder {
    pub config: DecoderConfig,
    latent_proj: Linear,
    queries: Vec<f32>,
    blocks: Vec<Block>,
    norm: LayerNorm,
    head: Linear,
}

impl Decoder {
    /// Reads and validates a decoder file: a file that is not a decoder, or one with missing,
    /// unexpected, mis-shaped or non-finite tensors, is an error naming every problem.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let file = TensorFile::read(path)?;
        let text = file.metadata.get("config").ok_or_else(|| format_error(path, "is not a latent decoder file: no 'config' in its metadata".into()))?;
        let v: serde_json::Value = serde_json::from_str(text).map_err(|e| format_error(path, format!("config is not valid JSON: {e}")))?;
        let config = DecoderConfig::from_json(&v).map_err(|e| format_error(path, format!("is not a usable latent decoder file: {e}")))?;
        let checked = check_tensors(&file, &config.expected_tensors())?;
        if !checked.problems.is_empty() {
            return Err(Error::Validation { path: file.path.clone(), count: checked.problems.len(), report: checked.problems.join("\n") });
        }
        let p = Params::new(&checked.params, "");
        let w = config.width;
        let blocks = (0..config.depth)
            .map(|i| {
                let b = p.sub(&format!("blocks.{i}"));
                let kv = b.sub("cross_attn.kv");
                let (kw, kb) = (kv.t("weight"), kv.t("bias"));
                Block {
                    norm1: b.layernorm("norm1", EPS),
                    qkv: b.linear("self_attn.qkv"),
                    proj: b.linear("self_attn.proj"),
                    cross_v: Linear::from_parts(kw.data[w * w..].to_vec(), Some(kb.data[w..].to_vec()), w, w),
                    cross_proj: b.linear("cross_attn.proj"),
                    norm3: b.layernorm("norm3", EPS),
                    fc1: b.linear("mlp.fc1"),
                    fc2: b.linear("mlp.fc2"),
                }
            })
            .collect();
        Ok(Decoder {
            latent_proj: p.linear("latent_proj"),
            queries: p.t("queries").data.clone(),
            blocks,
            norm: p.layernorm("norm", EPS),
            head: p.linear("head"),
            config,
        })
    }

    /// Refuses a decoder that was not made for a model's latents and frames (`model` names it).
    pub fn check_fits(&self, latent_dim: usize, image_size: usize, model: &str) -> Result<()> {
        let c = &self.config;
        if c.latent_dim != latent_dim {
            return Err(Error::input(format!("the decoder decodes {}-dim latents, but {model} has {latent_dim}-dim latents", c.latent_dim)));
        }
        if c.image_size != image_size {
            return Err(Error::input(format!("the decoder draws {} px images, but {model} encodes {image_size} px frames", c.image_size)));
        }
        Ok(())
    }

    /// ImageNet-normalized images `[n, S, S, 3]` of `n` latents `[n, D]`.
    pub fn forward(&self, z: &[f32], n: usize) -> Result<Vec<f32>> {
        let c = &self.config;
        if z.len() != n * c.latent_dim {
            return Err(Error::Shape { what: "decoder latents".into(), expected: vec![n, c.latent_dim], got: vec![z.len()] });
        }
        let (w, g, p) = (c.width, c.grid(), c.patch_size);
        let q = g * g;
        let memory = self.latent_proj.apply(z, n);
        let mut x: Vec<f32> = (0..n).flat_map(|_| self.queries.iter().copied()).collect();
        let mut a = vec![0.0f32; q * w];
        for b in &self.blocks {
            let h = b.norm1.apply(&x);
            let qkv = b.qkv.apply(&h, n * q);
            for i in 0..n {
                let s = &qkv[i * q * 3 * w..(i + 1) * q * 3 * w];
                attention(s, 3 * w, &s[w..], &s[2 * w..], 3 * w, q, q, c.heads, w / c.heads, None, None, &mut a);
                b.proj.forward_add(&a, q, &mut x[i * q * w..(i + 1) * q * w]);
            }
            // One memory token: the same cross-attention output for every query of an image.
            let cross = b.cross_proj.apply(&b.cross_v.apply(&memory, n), n);
            for (xi, ci) in x.chunks_exact_mut(q * w).zip(cross.chunks_exact(w)) {
                xi.chunks_exact_mut(w).for_each(|r| r.iter_mut().zip(ci).for_each(|(v, d)| *v += d));
            }
            let h = b.norm3.apply(&x);
            let mut m = b.fc1.apply(&h, n * q);
            gelu_in_place(&mut m);
            b.fc2.forward_add(&m, n * q, &mut x);
        }
        let patches = self.head.apply(&self.norm.apply(&x), n * q);
        // Patch (gy, gx), pixel (ky, kx, channel) -> image row gy p + ky, column gx p + kx.
        let s = c.image_size;
        let mut img = vec![0.0f32; n * s * s * 3];
        for i in 0..n {
            for gy in 0..g {
                for gx in 0..g {
                    let src = &patches[((i * g + gy) * g + gx) * p * p * 3..][..p * p * 3];
                    for ky in 0..p {
                        let dst = ((i * s + gy * p + ky) * s + gx * p) * 3;
                        img[dst..dst + p * 3].copy_from_slice(&src[ky * p * 3..(ky + 1) * p * 3]);
                    }
                }
            }
        }
        Ok(img)
    }
}

/// ImageNet-normalized values (channel last) -> u8 pixels: `v * std + mean`, clamped to
/// [0, 1], times 255, rounded.
pub fn to_pixels(normalized: &[f32]) -> Vec<u8> {
    normalized
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let c = i % 3;
            ((v * IMAGENET_STD[c] + IMAGENET_MEAN[c]).clamp(0.0, 1.0) * 255.0).round() as u8
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn tiny() -> DecoderConfig {
        DecoderConfig { latent_dim: 4, image_size: 6, patch_size: 3, width: 4, depth: 1, heads: 2, mlp_ratio: 2 }
    }

    #[test]
    fn config_json_round_trip_and_errors() {
        let c = tiny();
        assert_eq!(DecoderConfig::from_json(&c.to_json()).unwrap(), c);
        let err = |v: serde_json::Value| DecoderConfig::from_json(&v).unwrap_err().to_string();
        assert!(err(json!({"encoder": {}})).contains("\"kind\" is absent, not \"latent_decoder\""));
        let mut v = c.to_json();
        v["patch_size"] = json!(4);
        assert!(err(v).contains("image_size 6 is not a multiple of patch_size 4"));
        let mut v = c.to_json();
        v["depthh"] = json!(1);
        assert!(err(v).contains("unknown field `depthh`"));
        let mut v = c.to_json();
        v.as_object_mut().unwrap().remove("width");
        assert!(err(v).contains("missing field `width`"));
    }

    #[test]
    fn pixels_round_trip_normalization() {
        let px: Vec<u8> = vec![0, 128, 255, 7, 200, 31];
        let norm: Vec<f32> = px.iter().enumerate().map(|(i, v)| super::super::constants::normalize_pixel(*v, i % 3)).collect();
        assert_eq!(to_pixels(&norm), px);
        assert_eq!(to_pixels(&[-100.0, 100.0, 0.0]), vec![0, 255, (0.406f32 * 255.0).round() as u8]);
    }

    #[test]
    fn expected_tensors_count() {
        // latent_proj 2 + per block 7 linears x 2 + 3 norms x 2, head 2, final norm 2, queries 1.
        assert_eq!(tiny().expected_tensors().len(), 2 + 14 + 6 + 2 + 2 + 1);
    }
}
