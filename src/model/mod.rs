//! Model configs, parameters and the CPU reference math (the numerical truth, docs/models.md).
//! `Model` holds every module of a LeWM or Hi-LeWM file, built once from validated weights
//! (BatchNorm folded). Its methods work on one block of inputs, single-threaded; the CPU
//! backend parallelises over blocks.
#[macro_use]
mod simd;
pub mod cnn;
pub mod config;
pub mod constants;
pub mod cpu_path;
pub mod decoder;
pub mod embedder;
pub mod gemm;
pub mod gemm_bf16;
pub mod init;
pub mod inspect;
pub mod load;
pub mod macro_encoder;
pub mod names;
pub mod ops;
pub mod params;
pub mod predictor;
pub mod proj;
pub mod schedule;
pub mod vit;
pub mod vq;

use load::LoadedWeights;
use cnn::Cnn;
use config::{EncoderConfig, ModelConfig};
use embedder::Embedder;
use macro_encoder::MacroEncoder;
use ops::Linear;
use params::Params;
use predictor::{Predictor, Savings, Scratch};
use proj::ProjMlp;
use vit::Vit;

/// The image encoder of a model: an image `[S, S, 3]` u8 -> a `hidden`-wide embedding.
#[derive(Clone, Debug)]
pub enum Encoder {
    Vit(Vit),
    Cnn(Cnn),
}

impl Encoder {
    fn load(p: &Params, cfg: &EncoderConfig) -> Self {
        match cfg {
            EncoderConfig::Vit(c) => Encoder::Vit(Vit::load(p, c)),
            EncoderConfig::Cnn(c) => Encoder::Cnn(Cnn::load(p, c)),
        }
    }

    /// Embeddings `[n, hidden]` of `n` images `[n, S, S, 3]`.
    pub fn forward(&self, imgs: &[u8], n: usize) -> Vec<f32> {
        match self {
            Encoder::Vit(v) => v.forward(imgs, n),
            Encoder::Cnn(c) => c.forward(imgs, n),
        }
    }
}

#[derive(Clone, Debug)]
pub struct HighLevel {
    pub predictor: Predictor,
    pub pred_proj: ProjMlp,
    pub macro_encoder: MacroEncoder,
    pub macro_to_condition: Linear,
}

#[derive(Clone, Debug)]
pub struct Model {
    pub config: ModelConfig,
    pub encoder: Encoder,
    pub projector: ProjMlp,
    pub action_encoder: Embedder,
    pub predictor: Predictor,
    pub pred_proj: ProjMlp,
    pub high: Option<HighLevel>,
}

impl Model {
    pub fn new(w: &LoadedWeights) -> Self {
        Self::new_with(w, gemm_bf16::Operands::F32)
    }

    /// With the operand type of the transformers' GEMMs (bf16: `gemm_bf16::available()` must
    /// hold): both predictors, the macro encoder and its projection. The rest stays f32, as
    /// measured on the shipped models: the image encoder and its projector run once per
    /// observation, and in bf16 the conv encoder's latents of rendered scenes moved by 10-40 %
    /// (flat d = 25 planned 52 % instead of 86 %); with the action encoder and the pred_proj
    /// heads in bf16 too, flat d = 25 planned 78 %; with them in f32, 86 %, as f32 does.
    pub fn new_with(w: &LoadedWeights, operands: gemm_bf16::Operands) -> Self {
        let c = &w.config;
        let root = Params::with_operands(&w.params, "", operands);
        let root32 = Params::new(&w.params, "");
        let high = c.high.as_ref().map(|h| HighLevel {
            predictor: Predictor::load(&root.sub("high_predictor"), &h.predictor),
            pred_proj: ProjMlp::load(&root32.sub("high_pred_proj")),
            macro_encoder: MacroEncoder::load(&root.sub("latent_action_encoder"), &h.macro_encoder),
            macro_to_condition: root.linear("macro_to_condition"),
        });
        Model {
            config: c.clone(),
            encoder: Encoder::load(&root32.sub("encoder"), &c.encoder),
            projector: ProjMlp::load(&root32.sub("projector")),
            action_encoder: Embedder::load(&root32.sub("action_encoder")),
            predictor: Predictor::load(&root.sub(c.low_predictor_prefix()), &c.predictor),
            pred_proj: ProjMlp::load(&root32.sub(c.low_pred_proj_prefix())),
            high,
        }
    }

    /// Latents `[n, D]` of `n` images `[n, S, S, 3]` (S = the encoder's image size).
    pub fn encode(&self, imgs: &[u8], n: usize) -> Vec<f32> {
        let emb = self.encoder.forward(imgs, n);
        self.projector.forward(&emb, n)
    }

    /// Low-level rollout of `b` candidates from `z0 [b, D]` with normalized action blocks
    /// `[b, h, A]`: all predicted latents `[b, h, D]`.
    pub fn low_rollout(&self, z0: &[f32], actions: &[f32], b: usize, h: usize, sv: Savings, scratch: &mut Scratch) -> Vec<f32> {
        let conds = self.action_encoder.forward(actions, b * h);
        self.predictor.rollout(z0, &conds, b, h, &self.pred_proj, sv, scratch)
    }

    /// High-level rollout with macro latents `[b, h, d_l]`: waypoints `[b, h, D]`.
    /// Panics if the model has no high level (the backend checks first).
    pub fn high_rollout(&self, z0: &[f32], macros: &[f32], b: usize, h: usize, sv: Savings, scratch: &mut Scratch) -> Vec<f32> {
        let hl = self.high.as_ref().expect("high level present");
        let conds = hl.macro_to_condition.apply(macros, b * h);
        hl.predictor.rollout(z0, &conds, b, h, &hl.pred_proj, sv, scratch)
    }

    /// Macro latents `[b, d_l]`: for a VQ encoder the chosen codes' rows.
    pub fn encode_macros(&self, chunks: &[f32], lens: &[u32], b: usize, max_len: usize) -> Vec<f32> {
        self.encode_macro_codes(chunks, lens, b, max_len).latents
    }

    /// As `encode_macros`, with the chosen code per chunk for a VQ encoder (else no codes).
    pub fn encode_macro_codes(&self, chunks: &[f32], lens: &[u32], b: usize, max_len: usize) -> vq::MacroOut {
        self.high.as_ref().expect("high level present").macro_encoder.encode(chunks, lens, b, max_len)
    }
}

/// Terminal cost: sum over dims of (z - goal)^2.
pub fn terminal_cost(z: &[f32], goal: &[f32]) -> f32 {
    z.iter().zip(goal).map(|(a, b)| (a - b) * (a - b)).sum()
}
