//! The model's weights, resident on the device: uploaded once at load from the same
//! validated tensors (and the same BatchNorm folding) as the CPU reference.
use super::GpuContext;
use crate::model::cnn::Cnn;
use crate::model::config::{CnnConfig, EncoderConfig, MacroEncoderConfig, ModelConfig, PredictorConfig, VitConfig};
use crate::model::embedder::Embedder;
use crate::model::macro_encoder::MacroEncoder;
use crate::model::ops::{LayerNorm, Linear};
use crate::model::params::Params;
use crate::model::predictor::Predictor;
use crate::model::proj::ProjMlp;
use crate::model::vit::Vit;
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

fn stack(ls: &[&Linear]) -> Linear {
    let mut w = Vec::new();
    let mut b = Vec::new();
    for l in ls {
        w.extend_from_slice(&l.w);
        b.extend(l.b.clone().unwrap_or_else(|| vec![0.0; l.dout]));
    }
    Linear::from_parts(w, Some(b), ls[0].din, ls.iter().map(|l| l.dout).sum())
}

impl GModel {
    /// Uploads every module of a validated weight set (canonical names), as the CPU
    /// reference loads it: names, epsilons and foldings come from `model`.
    pub fn upload(ctx: &GpuContext, config: &ModelConfig, params: &HashMap<String, Tensor>) -> Self {
        let root = Params::new(params, "");
        let encoder = match &config.encoder {
            EncoderConfig::Vit(c) => GEncoder::Vit(upload_vit(ctx, &Vit::load(&root.sub("encoder"), c))),
            EncoderConfig::Cnn(c) => {
                let cnn = Cnn::load(&root.sub("encoder"), c);
                GEncoder::Cnn(GCnn { cfg: c.clone(), convs: cnn.convs.iter().map(|l| GLinear::up(ctx, l)).collect(), fc: GLinear::up(ctx, &cnn.fc) })
            }
        };
        let emb = Embedder::load(&root.sub("action_encoder"));
        let high = config.high.as_ref().map(|h| GHigh {
            predictor: GPredictor::up(ctx, &Predictor::load(&root.sub("high_predictor"), &h.predictor)),
            pred_proj: GProj::up(ctx, &ProjMlp::load(&root.sub("high_pred_proj"))),
            macro_encoder: upload_macro(ctx, &MacroEncoder::load(&root.sub("latent_action_encoder"), &h.macro_encoder)),
            macro_to_condition: GLinear::up(ctx, &root.linear("macro_to_condition")),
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
fn upload_vit(ctx: &GpuContext, v: &Vit) -> GVit {
    let layers = v
        .layers
        .iter()
        .map(|l| GVitLayer {
            ln1: GNorm::up(ctx, &l.ln1),
            qkv: GLinear::up(ctx, &stack(&[&l.q, &l.k, &l.v])),
            o: GLinear::up(ctx, &l.o),
            ln2: GNorm::up(ctx, &l.ln2),
            fc1: GLinear::up(ctx, &l.fc1),
            fc2: GLinear::up(ctx, &l.fc2),
        })
        .collect();
    GVit { cfg: v.cfg.clone(), patch: GLinear::up(ctx, &v.patch), cls: ctx.upload("cls", &v.cls), pos: ctx.upload("pos", &v.pos), layers, norm: GNorm::up(ctx, &v.norm) }
}

fn upload_macro(ctx: &GpuContext, g: &MacroEncoder) -> GMacro {
    let layers = g
        .layers
        .iter()
        .map(|l| GMacroLayer {
            in_proj: GLinear::up(ctx, &l.in_proj),
            out_proj: GLinear::up(ctx, &l.out_proj),
            fc1: GLinear::up(ctx, &l.fc1),
            fc2: GLinear::up(ctx, &l.fc2),
            norm1: GNorm::up(ctx, &l.norm1),
            norm2: GNorm::up(ctx, &l.norm2),
        })
        .collect();
    GMacro {
        cfg: g.cfg.clone(),
        input: GLinear::up(ctx, &g.input),
        cls: ctx.upload("cls", &g.cls),
        pos: ctx.upload("pos", &g.pos),
        layers,
        output: GLinear::up(ctx, &g.output),
    }
}
