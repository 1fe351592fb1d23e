//! Macro-action encoder g (`latent_action_encoder`): input projection, CLS, learned positions,
//! post-norm `nn.TransformerEncoderLayer`s with a key padding mask, output projection of CLS;
//! for a VQ encoder then the nearest code of the codebook (`vq`).
use super::config::MacroEncoderConfig;
use super::constants::MACRO_LN_EPS;
use super::ops::{attention, gelu_in_place, LayerNorm, Linear};
use super::params::Params;
use super::vq::{Codebook, MacroOut};

#[derive(Clone, Debug)]
pub struct MacroLayer {
    pub in_proj: Linear,
    pub out_proj: Linear,
    pub fc1: Linear,
    pub fc2: Linear,
    pub norm1: LayerNorm,
    pub norm2: LayerNorm,
}

#[derive(Clone, Debug)]
pub struct MacroEncoder {
    pub cfg: MacroEncoderConfig,
    pub input: Linear,
    pub cls: Vec<f32>,
    pub pos: Vec<f32>,
    pub layers: Vec<MacroLayer>,
    pub output: Linear,
    /// The VQ codebook `latent_action_encoder.codebook.weight` (a VQ config only).
    pub codebook: Option<Codebook>,
}

impl MacroEncoder {
    pub fn load(p: &Params, cfg: &MacroEncoderConfig) -> Self {
        let layers = (0..cfg.num_layers)
            .map(|i| {
                let l = p.sub(&format!("encoder.layers.{i}"));
                let sa = l.sub("self_attn");
                MacroLayer {
                    in_proj: sa.linear_from(sa.t("in_proj_weight").data.clone(), Some(sa.t("in_proj_bias").data.clone()), sa.t("in_proj_weight").shape[1], sa.t("in_proj_weight").shape[0]),
                    out_proj: sa.linear("out_proj"),
                    fc1: l.linear("linear1"),
                    fc2: l.linear("linear2"),
                    norm1: l.layernorm("norm1", MACRO_LN_EPS),
                    norm2: l.layernorm("norm2", MACRO_LN_EPS),
                }
            })
            .collect();
        MacroEncoder {
            cfg: cfg.clone(),
            input: p.linear("input_proj"),
            cls: p.t("cls_token").data.clone(),
            pos: p.t("pos_embedding").data.clone(),
            layers,
            output: p.linear("output_proj"),
            codebook: cfg.vq.as_ref().map(|q| Codebook::new(q.codebook_size, q.code_dim, p.t("codebook.weight").data.clone())),
        }
    }

    /// What the encoder hands the high predictor: the latents of `forward`, or for a VQ
    /// encoder their nearest codes' rows with the code indices.
    pub fn encode(&self, chunks: &[f32], lens: &[u32], b: usize, max_len: usize) -> MacroOut {
        let z = self.forward(chunks, lens, b, max_len);
        match &self.codebook {
            None => MacroOut { latents: z, codes: None },
            Some(cb) => {
                let q = cb.quantize(&z);
                MacroOut { latents: q.latents, codes: Some(q.codes) }
            }
        }
    }

    /// Continuous latents (before any codebook) `[b, latent_dim]` of chunks `[b, max_len, input_dim]` with true lengths `lens`
    /// (validated by the caller: 1 <= len <= max_len <= max_seq_len).
    pub fn forward(&self, chunks: &[f32], lens: &[u32], b: usize, max_len: usize) -> Vec<f32> {
        let md = self.cfg.model_dim;
        let t = max_len + 1;
        let heads = self.cfg.num_heads;
        let tok = self.input.apply(chunks, b * max_len);
        let mut x = vec![0.0f32; b * t * md];
        for i in 0..b {
            let xi = &mut x[i * t * md..(i + 1) * t * md];
            xi[..md].copy_from_slice(&self.cls);
            xi[md..].copy_from_slice(&tok[i * max_len * md..(i + 1) * max_len * md]);
            xi.iter_mut().zip(&self.pos[..t * md]).for_each(|(v, p)| *v += p);
        }
        let masks: Vec<Vec<bool>> = lens.iter().map(|&l| (0..t).map(|j| j <= l as usize).collect()).collect();
        for l in &self.layers {
            let qkv = l.in_proj.apply(&x, b * t);
            let mut att = vec![0.0f32; b * t * md];
            for i in 0..b {
                let q = &qkv[i * t * 3 * md..(i + 1) * t * 3 * md];
                attention(q, 3 * md, &q[md..], &q[2 * md..], 3 * md, t, t, heads, md / heads, None, Some(&masks[i]), &mut att[i * t * md..(i + 1) * t * md]);
            }
            l.out_proj.forward_add(&att, b * t, &mut x);
            l.norm1.in_place(&mut x);
            let mut h = l.fc1.apply(&x, b * t);
            gelu_in_place(&mut h);
            l.fc2.forward_add(&h, b * t, &mut x);
            l.norm2.in_place(&mut x);
        }
        let cls: Vec<f32> = (0..b).flat_map(|i| x[i * t * md..i * t * md + md].to_vec()).collect();
        self.output.apply(&cls, b)
    }
}
