//! The model's weights, resident on the device: uploaded once at load from the same
//! validated tensors (and the same BatchNorm folding) as the CPU reference. GEMM weights are
//! stored in the operand type (f16: converted once, here); norms, biases, positions and
//! CLS tokens stay f32.
use super::kernels::{to_f16_bits, Elem};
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
use crate::model::vq::Codebook;
use crate::tensor::Tensor;
use std::cell::Cell;
use std::collections::HashMap;

/// One upload pass: the device, the GEMM weights' element type, and the bytes uploaded so far.
pub struct Upload<'a> {
    ctx: &'a GpuContext,
    pub elem: Elem,
    bytes: Cell<u64>,
}

impl<'a> Upload<'a> {
    pub fn new(ctx: &'a GpuContext, elem: Elem) -> Self {
        Upload { ctx, elem, bytes: Cell::new(0) }
    }

    /// f32 data (norms, biases, positions, tokens).
    fn f32s(&self, label: &str, v: &[f32]) -> wgpu::Buffer {
        self.bytes.set(self.bytes.get() + 4 * v.len() as u64);
        self.ctx.upload(label, v)
    }

    /// GEMM weights, in the operand type.
    fn weights(&self, label: &str, v: &[f32]) -> wgpu::Buffer {
        match self.elem {
            Elem::F32 => self.f32s(label, v),
            Elem::F16 => {
                self.bytes.set(self.bytes.get() + 2 * v.len() as u64);
                self.ctx.upload(label, &to_f16_bits(v))
            }
        }
    }
}

pub struct GLinear {
    pub w: wgpu::Buffer,
    pub b: Option<wgpu::Buffer>,
    pub din: usize,
    pub dout: usize,
}

impl GLinear {
    fn up(u: &Upload, l: &Linear) -> Self {
        GLinear { w: u.weights("weight", &l.w), b: l.b.as_ref().map(|b| u.f32s("bias", b)), din: l.din, dout: l.dout }
    }
}

/// Affine LayerNorm: `gb` holds gamma then beta.
pub struct GNorm {
    pub gb: wgpu::Buffer,
    pub eps: f32,
}

impl GNorm {
    fn up(u: &Upload, n: &LayerNorm) -> Self {
        let mut v = n.weight.clone().unwrap_or_else(|| vec![1.0; n.dim]);
        v.extend(n.bias.clone().unwrap_or_else(|| vec![0.0; n.dim]));
        GNorm { gb: u.f32s("layernorm", &v), eps: n.eps }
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
    /// The GEMM weights' and q/k/v cache's element type.
    pub elem: Elem,
    pub pos: wgpu::Buffer,
    pub blocks: Vec<GBlock>,
    pub norm: GNorm,
}

impl GPredictor {
    fn up(u: &Upload, p: &Predictor) -> Self {
        let blocks = p
            .blocks
            .iter()
            .map(|b| GBlock {
                ada: GLinear::up(u, &b.ada),
                attn_norm: GNorm::up(u, &b.attn_norm),
                qkv: GLinear::up(u, &b.qkv),
                out: GLinear::up(u, &b.out),
                mlp_norm: GNorm::up(u, &b.mlp_norm),
                fc1: GLinear::up(u, &b.fc1),
                fc2: GLinear::up(u, &b.fc2),
            })
            .collect();
        GPredictor { cfg: p.cfg.clone(), elem: u.elem, pos: u.f32s("pos", &p.pos), blocks, norm: GNorm::up(u, &p.norm) }
    }
}

pub struct GProj {
    pub fc1: GLinear,
    pub fc2: GLinear,
}

impl GProj {
    fn up(u: &Upload, p: &ProjMlp) -> Self {
        GProj { fc1: GLinear::up(u, &p.fc1), fc2: GLinear::up(u, &p.fc2) }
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
    pub elem: Elem,
    pub patch: GLinear,
    pub cls: wgpu::Buffer,
    pub pos: wgpu::Buffer,
    pub layers: Vec<GVitLayer>,
    pub norm: GNorm,
}

/// The conv encoder, with the CPU reference's channels-last weight layout.
pub struct GCnn {
    pub cfg: CnnConfig,
    pub elem: Elem,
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
    pub elem: Elem,
    pub input: GLinear,
    pub cls: wgpu::Buffer,
    pub pos: wgpu::Buffer,
    pub layers: Vec<GMacroLayer>,
    pub output: GLinear,
    /// A VQ encoder's codebook `[K, d_l]`: always f32 on the device (the chosen rows are handed
    /// on as they are), and on the host for the planners that search over codes.
    pub codebook: Option<(wgpu::Buffer, Codebook)>,
}

pub struct GHigh {
    pub predictor: GPredictor,
    pub pred_proj: GProj,
    pub macro_encoder: GMacro,
    pub macro_to_condition: GLinear,
}

pub struct GModel {
    pub config: ModelConfig,
    /// The operand type of every GEMM and attention (`Elem::F16` for `--precision f16`).
    pub elem: Elem,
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
    /// reference loads it: names, epsilons and foldings come from `model`; GEMM weights in
    /// `elem`.
    pub fn upload(ctx: &GpuContext, config: &ModelConfig, params: &HashMap<String, Tensor>, elem: Elem) -> Self {
        let u = &Upload::new(ctx, elem);
        let root = Params::new(params, "");
        let encoder = match &config.encoder {
            EncoderConfig::Vit(c) => GEncoder::Vit(upload_vit(u, &Vit::load(&root.sub("encoder"), c))),
            EncoderConfig::Cnn(c) => {
                let cnn = Cnn::load(&root.sub("encoder"), c);
                GEncoder::Cnn(GCnn { cfg: c.clone(), elem, convs: cnn.convs.iter().map(|l| GLinear::up(u, l)).collect(), fc: GLinear::up(u, &cnn.fc) })
            }
        };
        let emb = Embedder::load(&root.sub("action_encoder"));
        let high = config.high.as_ref().map(|h| GHigh {
            predictor: GPredictor::up(u, &Predictor::load(&root.sub("high_predictor"), &h.predictor)),
            pred_proj: GProj::up(u, &ProjMlp::load(&root.sub("high_pred_proj"))),
            macro_encoder: upload_macro(u, &MacroEncoder::load(&root.sub("latent_action_encoder"), &h.macro_encoder)),
            macro_to_condition: GLinear::up(u, &root.linear("macro_to_condition")),
        });
        GModel {
            config: config.clone(),
            elem,
            encoder,
            projector: GProj::up(u, &ProjMlp::load(&root.sub("projector"))),
            embedder: [GLinear::up(u, &emb.patch), GLinear::up(u, &emb.fc1), GLinear::up(u, &emb.fc2)],
            predictor: GPredictor::up(u, &Predictor::load(&root.sub(config.low_predictor_prefix()), &config.predictor)),
            pred_proj: GProj::up(u, &ProjMlp::load(&root.sub(config.low_pred_proj_prefix()))),
            high,
            bytes: u.bytes.get(),
        }
    }
}

/// The ViT with query, key and value stacked into one GEMM per layer.
fn upload_vit(u: &Upload, v: &Vit) -> GVit {
    let layers = v
        .layers
        .iter()
        .map(|l| GVitLayer {
            ln1: GNorm::up(u, &l.ln1),
            qkv: GLinear::up(u, &stack(&[&l.q, &l.k, &l.v])),
            o: GLinear::up(u, &l.o),
            ln2: GNorm::up(u, &l.ln2),
            fc1: GLinear::up(u, &l.fc1),
            fc2: GLinear::up(u, &l.fc2),
        })
        .collect();
    GVit { cfg: v.cfg.clone(), elem: u.elem, patch: GLinear::up(u, &v.patch), cls: u.f32s("cls", &v.cls), pos: u.f32s("pos", &v.pos), layers, norm: GNorm::up(u, &v.norm) }
}

fn upload_macro(u: &Upload, g: &MacroEncoder) -> GMacro {
    let layers = g
        .layers
        .iter()
        .map(|l| GMacroLayer {
            in_proj: GLinear::up(u, &l.in_proj),
            out_proj: GLinear::up(u, &l.out_proj),
            fc1: GLinear::up(u, &l.fc1),
            fc2: GLinear::up(u, &l.fc2),
            norm1: GNorm::up(u, &l.norm1),
            norm2: GNorm::up(u, &l.norm2),
        })
        .collect();
    GMacro {
        cfg: g.cfg.clone(),
        elem: u.elem,
        input: GLinear::up(u, &g.input),
        cls: u.f32s("cls", &g.cls),
        pos: u.f32s("pos", &g.pos),
        layers,
        output: GLinear::up(u, &g.output),
        codebook: g.codebook.as_ref().map(|cb| (u.f32s("codebook", &cb.codes), cb.clone())),
    }
}
