//! The published PushT models and the tiny model the tests use.
use super::{ActionStats, EmbedderConfig, EncoderConfig, HighConfig, Layout, MacroEncoderConfig, ModelConfig, PredictorConfig, ProjConfig, VitConfig};
use crate::{Error, Result};

impl ModelConfig {
    /// The published PushT LeWM (18,034,478 parameters).
    pub fn lewm_pusht() -> Self {
        ModelConfig {
            layout: Layout::Lewm,
            encoder: EncoderConfig::Vit(VitConfig { image_size: 224, patch_size: 14, hidden: 192, layers: 12, heads: 3, mlp: 768 }),
            projector: ProjConfig { input: 192, hidden: 2048, output: 192 },
            action_encoder: EmbedderConfig { input_dim: 10, smoothed_dim: 10, emb_dim: 192, mlp_scale: 4 },
            predictor: PredictorConfig { num_frames: 3, dim: 192, depth: 6, heads: 16, dim_head: 64, mlp_dim: 2048 },
            pred_proj: ProjConfig { input: 192, hidden: 2048, output: 192 },
            history: 3,
            frameskip: 5,
            action_dim: 2,
            action_stats: None,
            high: None,
        }
    }

    /// The published PushT Hi-LeWM (LeWM + a 12,491,936-parameter high level).
    pub fn hilewm_pusht() -> Self {
        let mut c = Self::lewm_pusht();
        c.layout = Layout::HiLewm;
        c.high = Some(HighConfig {
            predictor: PredictorConfig { num_frames: 4, ..c.predictor.clone() },
            pred_proj: c.pred_proj.clone(),
            macro_encoder: MacroEncoderConfig {
                input_dim: 10,
                latent_dim: 32,
                model_dim: 192,
                num_layers: 2,
                num_heads: 4,
                mlp_dim: 768,
                max_seq_len: 15,
                vq: None,
            },
            history: 4,
        });
        c
    }

    /// A tiny Hi-LeWM for tests: width 32, one block, 28x28 images.
    pub fn tiny() -> Self {
        ModelConfig {
            layout: Layout::HiLewm,
            encoder: EncoderConfig::Vit(VitConfig { image_size: 28, patch_size: 7, hidden: 32, layers: 1, heads: 2, mlp: 64 }),
            projector: ProjConfig { input: 32, hidden: 64, output: 32 },
            action_encoder: EmbedderConfig { input_dim: 10, smoothed_dim: 10, emb_dim: 32, mlp_scale: 4 },
            predictor: PredictorConfig { num_frames: 3, dim: 32, depth: 1, heads: 2, dim_head: 16, mlp_dim: 64 },
            pred_proj: ProjConfig { input: 32, hidden: 64, output: 32 },
            history: 3,
            frameskip: 5,
            action_dim: 2,
            action_stats: Some(ActionStats { mean: vec![0.0, 0.0], std: vec![1.0, 1.0] }),
            high: Some(HighConfig {
                predictor: PredictorConfig { num_frames: 4, dim: 32, depth: 1, heads: 2, dim_head: 16, mlp_dim: 64 },
                pred_proj: ProjConfig { input: 32, hidden: 64, output: 32 },
                macro_encoder: MacroEncoderConfig {
                    input_dim: 10,
                    latent_dim: 8,
                    model_dim: 32,
                    num_layers: 1,
                    num_heads: 2,
                    mlp_dim: 64,
                    max_seq_len: 15,
                    vq: None,
                },
                history: 4,
            }),
        }
    }

    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "lewm-pusht" => Ok(Self::lewm_pusht()),
            "hilewm-pusht" => Ok(Self::hilewm_pusht()),
            "tiny" => Ok(Self::tiny()),
            other => Err(Error::config(format!("unknown model preset '{other}' (known: lewm-pusht, hilewm-pusht, tiny)"))),
        }
    }
}
