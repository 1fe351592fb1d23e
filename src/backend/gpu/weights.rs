//! The model's weights, resident on the device: uploaded once at load from the same
//! validated tensors (and the same BatchNorm folding) as the CPU reference.
use super::GpuContext;
use crate::model::cnn::Cnn;
use crate::model::config::{CnnConfig, EncoderConfig, MacroEncoderConfig, ModelConfig, PredictorConfig, VitConfig};
use crate::model::embedder::Embedder;
use crate::model::ops::{LayerNorm, Linear};
use crate::model::params::Params;
use crate::model::predictor::Predictor;
use crate::model::proj::ProjMlp;
use crate::tensor::Tensor;
use std::collections::HashMap;

pub struct GLinear {
    pub w: wgpu::Buffer,
    pub b: Option<wgpu::Buffer>,
    pub din: usize,
    pub dout: usize,
}

impl GLinear {
    fn up(ctx: &GpuContext, l: &Linear) -> Self {
        GLinear { w: ctx.upload("weight", &l.w), b: l.b.as_ref().map(|b| ctx.upload("bias", b)), din: l.din, dout: l.dout }
    }
}

/// Affine LayerNorm: `gb` holds gamma then beta.
pub struct GNorm {
    pub gb: wgpu::Buffer,
    pub eps: f32,
}

impl GNorm {
    fn up(ctx: &GpuContext, n: &LayerNorm) -> Self {
        let mut v = n.weight.clone().unwrap_or_else(|| vec![1.0; n.dim]);
        v.extend(n.bias.clone().unwrap_or_else(|| vec![0.0; n.dim]));
        GNorm { gb: ctx.upload("layernorm", &v), eps: n.eps }
    }
}

pub struct GBlock {
    pub ada: GLinear,
    pub attn_norm: GNorm,
    pub qkv: GLinear,
    pub out: GLinear,
    pub mlp_norm: GNorm,
    pub fc1: GLinear,
    pub fc2: GLinear,
}

pub struct GPredictor {
    pub cfg: PredictorConfig,
    pub pos: wgpu::Buffer,
    pub blocks: Vec<GBlock>,
    pub norm: GNorm,
}

impl GPredictor {
    fn up(ctx: &GpuContext, p: &Predictor) -> Self {
        let blocks = p
            .blocks
            .iter()
            .map(|b| GBlock {
                ada: GLinear::up(ctx, &b.ada),
                attn_norm: GNorm::up(ctx, &b.attn_norm),
                qkv: GLinear::up(ctx, &b.qkv),
                out: GLinear::up(ctx, &b.out),
                mlp_norm: GNorm::up(ctx, &b.mlp_norm),
                fc1: GLinear::up(ctx, &b.fc1),
                fc2: GLinear::up(ctx, &b.fc2),
            })
            .collect();
        GPredictor { cfg: p.cfg.clone(), pos: ctx.upload("pos", &p.pos), blocks, norm: GNorm::up(ctx, &p.norm) }
    }
}

pub struct GProj {
    pub fc1: GLinear,
    pub fc2: GLinear,
}

impl GProj {
    fn up(ctx: &GpuContext, p: &ProjMlp) -> Self {
        GProj { fc1: GLinear::up(ctx, &p.fc1), fc2: GLinear::up(ctx, &p.fc2) }
    }
}

pub struct GVitLayer {
    pub ln1: GNorm,
    /// query, key and value stacked into one `[3*hidden, hidden]` Linear.
    pub qkv: GLinear,
    pub o: GLinear,
    pub ln2: GNorm,
    pub fc1: GLinear,
    pub fc2: GLinear,
}

pub struct GVit {
    pub cfg: VitConfig,
    pub patch: GLinear,
    pub cls: wgpu::Buffer,
    pub pos: wgpu::Buffer,
    pub layers: Vec<GVitLayer>,
    pub norm: GNorm,
}

/// The conv encoder, with the CPU reference's channels-last weight layout.
pub struct GCnn {
    pub cfg: CnnConfig,
    /// Per layer `[c_out, (ky, kx, c_in)]`.
    pub convs: Vec<GLinear>,
    pub fc: GLinear,
}

pub enum GEncoder {
    Vit(GVit),
    Cnn(GCnn),
}

pub struct GMacroLayer {
    pub in_proj: GLinear,
    pub out_proj: GLinear,
    pub fc1: GLinear,
    pub fc2: GLinear,
    pub norm1: GNorm,
    pub norm2: GNorm,
}

pub struct GMacro {
    pub cfg: MacroEncoderConfig,
    pub input: GLinear,
    pub cls: wgpu::Buffer,
    pub pos: wgpu::Buffer,
    pub layers: Vec<GMacroLayer>,
    pub output: GLinear,
}

pub struct GHigh {
    pub predictor: GPredictor,
    pub pred_proj: GProj,
    pub macro_encoder: GMacro,
    pub macro_to_condition: GLinear,
}

pub struct GModel {
    pub config: ModelConfig,
    pub encoder: GEncoder,
    pub projector: GProj,
    pub embedder: [GLinear; 3],
    pub predictor: GPredictor,
    pub pred_proj: GProj,
    pub high: Option<GHigh>,
    pub bytes: u64,
}

const VIT_EPS: f32 = 1e-12;

fn stack(ls: &[Linear]) -> Linear {
    let mut w = Vec::new();
    let mut b = Vec::new();
    for l in ls {
        w.extend_from_slice(&l.w);
        b.extend(l.b.clone().unwrap_or_else(|| vec![0.0; l.dout]));
    }
    Linear::from_parts(w, Some(b), ls[0].din, ls.iter().map(|l| l.dout).sum())
}

impl GModel {
    /// Uploads every tensor of a validated weight set (canonical names).
    pub fn upload(ctx: &GpuContext, config: &ModelConfig, params: &HashMap<String, Tensor>) -> Self {
        let root = Params::new(params, "");
        let encoder = match &config.encoder {
            EncoderConfig::Vit(c) => GEncoder::Vit(upload_vit(ctx, &root, c)),
            EncoderConfig::Cnn(c) => {
                let cnn = Cnn::load(&root.sub("encoder"), c);
                GEncoder::Cnn(GCnn { cfg: c.clone(), convs: cnn.convs.iter().map(|l| GLinear::up(ctx, l)).collect(), fc: GLinear::up(ctx, &cnn.fc) })
            }
        };
        let emb = Embedder::load(&root.sub("action_encoder"));
        let high = config.high.as_ref().map(|h| {
            let g = root.sub("latent_action_encoder");
            let layers = (0..h.macro_encoder.num_layers)
                .map(|i| {
                    let l = g.sub(&format!("encoder.layers.{i}"));
                    let sa = l.sub("self_attn");
                    GMacroLayer {
                        in_proj: GLinear::up(ctx, &Linear::new(sa.t("in_proj_weight"), Some(sa.t("in_proj_bias")))),
                        out_proj: GLinear::up(ctx, &sa.linear("out_proj")),
                        fc1: GLinear::up(ctx, &l.linear("linear1")),
                        fc2: GLinear::up(ctx, &l.linear("linear2")),
                        norm1: GNorm::up(ctx, &l.layernorm("norm1", 1e-5)),
                        norm2: GNorm::up(ctx, &l.layernorm("norm2", 1e-5)),
                    }
                })
                .collect();
            GHigh {
                predictor: GPredictor::up(ctx, &Predictor::load(&root.sub("high_predictor"), &h.predictor)),
                pred_proj: GProj::up(ctx, &ProjMlp::load(&root.sub("high_pred_proj"))),
                macro_encoder: GMacro {
                    cfg: h.macro_encoder.clone(),
                    input: GLinear::up(ctx, &g.linear("input_proj")),
                    cls: ctx.upload("cls", &g.t("cls_token").data),
                    pos: ctx.upload("pos", &g.t("pos_embedding").data),
                    layers,
                    output: GLinear::up(ctx, &g.linear("output_proj")),
                },
                macro_to_condition: GLinear::up(ctx, &root.linear("macro_to_condition")),
            }
        });
        GModel {
            config: config.clone(),
            encoder,
            projector: GProj::up(ctx, &ProjMlp::load(&root.sub("projector"))),
            embedder: [GLinear::up(ctx, &emb.patch), GLinear::up(ctx, &emb.fc1), GLinear::up(ctx, &emb.fc2)],
            predictor: GPredictor::up(ctx, &Predictor::load(&root.sub(config.low_predictor_prefix()), &config.predictor)),
            pred_proj: GProj::up(ctx, &ProjMlp::load(&root.sub(config.low_pred_proj_prefix()))),
            high,
            bytes: params.values().map(|t| t.data.len() as u64 * 4).sum(),
        }
    }
}

/// The ViT with query, key and value stacked into one GEMM per layer.
fn upload_vit(ctx: &GpuContext, root: &Params, c: &VitConfig) -> GVit {
    let enc = root.sub("encoder");
    let e = enc.sub("embeddings");
    let pw = e.t("patch_embeddings.projection.weight");
    let patch = Linear::new(&Tensor { shape: vec![pw.shape[0], pw.data.len() / pw.shape[0].max(1)], data: pw.data.clone() }, Some(e.t("patch_embeddings.projection.bias")));
    let layers = (0..c.layers)
        .map(|i| {
            let l = enc.sub(&format!("encoder.layer.{i}"));
            let qkv = stack(&[l.linear("attention.attention.query"), l.linear("attention.attention.key"), l.linear("attention.attention.value")]);
            GVitLayer {
                ln1: GNorm::up(ctx, &l.layernorm("layernorm_before", VIT_EPS)),
                qkv: GLinear::up(ctx, &qkv),
                o: GLinear::up(ctx, &l.linear("attention.output.dense")),
                ln2: GNorm::up(ctx, &l.layernorm("layernorm_after", VIT_EPS)),
                fc1: GLinear::up(ctx, &l.linear("intermediate.dense")),
                fc2: GLinear::up(ctx, &l.linear("output.dense")),
            }
        })
        .collect();
    GVit {
        cfg: c.clone(),
        patch: GLinear::up(ctx, &patch),
        cls: ctx.upload("cls", &e.t("cls_token").data),
        pos: ctx.upload("pos", &e.t("position_embeddings").data),
        layers,
        norm: GNorm::up(ctx, &enc.layernorm("layernorm", VIT_EPS)),
    }
}
