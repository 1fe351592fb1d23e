//! Model configs. The on-disk form is the upstream hydra model tree as JSON (docs/models.md
//! section 3), stored in a safetensors file's `__metadata__["config"]` or in a `config.json`
//! beside it. hilewm adds optional top-level keys: `frameskip`, `action_dim`, `action_stats`
//! ({"mean": [..], "std": [..]}), and explicit ViT sizes (`hidden_size`, `num_hidden_layers`,
//! `num_attention_heads`, `intermediate_size`) that override the `size` preset.
//!
//! `json` reads and writes that form, `validate` checks the sizes fit together, `presets` holds
//! the published models and the tiny test model.
mod json;
mod presets;
mod validate;


#[derive(Clone, Debug, PartialEq)]
pub struct VitConfig {
    pub image_size: usize,
    pub patch_size: usize,
    pub hidden: usize,
    pub layers: usize,
    pub heads: usize,
    pub mlp: usize,
}

impl VitConfig {
    pub fn grid(&self) -> usize {
        self.image_size / self.patch_size
    }
    pub fn tokens(&self) -> usize {
        self.grid() * self.grid() + 1
    }
}

/// hilewm's own conv encoder (not an upstream model): per layer a Conv2d(k, stride 2,
/// padding k / 2, bias) and exact GELU; the last map (`final_size` squared, `channels.last()`
/// deep) flattened in (channel, row, column) order -> Linear -> `hidden`. A ViT on 64 px frames
/// cannot learn the block's angle within a CPU training budget; this small CNN does.
#[derive(Clone, Debug, PartialEq)]
pub struct CnnConfig {
    pub image_size: usize,
    /// Output channels per conv layer.
    pub channels: Vec<usize>,
    /// Square kernel size per conv layer (odd).
    pub kernels: Vec<usize>,
    pub hidden: usize,
}

impl CnnConfig {
    /// Input channels of conv layer `i` (3 for the RGB image).
    pub fn in_channels(&self, i: usize) -> usize {
        if i == 0 { 3 } else { self.channels[i - 1] }
    }
    /// Side of the map after conv layer `i` (each stride-2 conv halves it).
    pub fn size_after(&self, i: usize) -> usize {
        self.image_size >> (i + 1)
    }
    /// Side of the last feature map.
    pub fn final_size(&self) -> usize {
        self.image_size >> self.channels.len()
    }
    /// Width of the flattened last feature map (the fc layer's input).
    pub fn flat(&self) -> usize {
        self.channels.last().copied().unwrap_or(0) * self.final_size() * self.final_size()
    }
}

/// Which image encoder a model has. Both end in a `hidden`-wide embedding per image that
/// the projector maps to the latent.
#[derive(Clone, Debug, PartialEq)]
pub enum EncoderConfig {
    Vit(VitConfig),
    Cnn(CnnConfig),
}

impl EncoderConfig {
    /// Side of the square input frames.
    pub fn image_size(&self) -> usize {
        match self {
            EncoderConfig::Vit(v) => v.image_size,
            EncoderConfig::Cnn(c) => c.image_size,
        }
    }
    /// Width of the embedding handed to the projector.
    pub fn hidden(&self) -> usize {
        match self {
            EncoderConfig::Vit(v) => v.hidden,
            EncoderConfig::Cnn(c) => c.hidden,
        }
    }
    /// The config's `encoder.kind`.
    pub fn kind(&self) -> &'static str {
        match self {
            EncoderConfig::Vit(_) => "vit",
            EncoderConfig::Cnn(_) => "cnn",
        }
    }
    /// Multiply-adds per image, for throughput figures.
    pub fn macs_per_image(&self) -> f64 {
        match self {
            EncoderConfig::Vit(v) => {
                let (d, t, m) = (v.hidden as f64, v.tokens() as f64, v.mlp as f64);
                let p = (3 * v.patch_size * v.patch_size) as f64;
                (t - 1.0) * p * d + v.layers as f64 * t * (4.0 * d * d + 2.0 * d * m + 2.0 * t * d)
            }
            EncoderConfig::Cnn(c) => {
                let convs: usize = (0..c.channels.len())
                    .map(|i| c.size_after(i).pow(2) * c.channels[i] * c.in_channels(i) * c.kernels[i].pow(2))
                    .sum();
                (convs + c.flat() * c.hidden) as f64
            }
        }
    }
}

/// Linear -> BatchNorm1d -> GELU -> Linear (projector, pred_proj, high_pred_proj).
#[derive(Clone, Debug, PartialEq)]
pub struct ProjConfig {
    pub input: usize,
    pub hidden: usize,
    pub output: usize,
}

/// Action `Embedder`: Conv1d(k=1) input_dim -> smoothed_dim, Linear -> mlp_scale*emb, SiLU, Linear -> emb.
#[derive(Clone, Debug, PartialEq)]
pub struct EmbedderConfig {
    pub input_dim: usize,
    pub smoothed_dim: usize,
    pub emb_dim: usize,
    pub mlp_scale: usize,
}

/// `ARPredictor` with AdaLN-zero blocks. Input, hidden and output widths are equal (`dim`).
#[derive(Clone, Debug, PartialEq)]
pub struct PredictorConfig {
    pub num_frames: usize,
    pub dim: usize,
    pub depth: usize,
    pub heads: usize,
    pub dim_head: usize,
    pub mlp_dim: usize,
}

impl PredictorConfig {
    pub fn inner(&self) -> usize {
        self.heads * self.dim_head
    }
}

/// Macro-action encoder g (`latent_action_encoder`): post-norm transformer with CLS.
#[derive(Clone, Debug, PartialEq)]
pub struct MacroEncoderConfig {
    pub input_dim: usize,
    pub latent_dim: usize,
    pub model_dim: usize,
    pub num_layers: usize,
    pub num_heads: usize,
    pub mlp_dim: usize,
    pub max_seq_len: usize,
    /// A VQ codebook after the output projection (the paper's VQ macro-actions); `None` for
    /// the continuous encoder.
    pub vq: Option<VqConfig>,
}

/// The codebook of a VQ macro encoder (`latent_action_encoder.vq` in the JSON): each latent
/// is replaced by its nearest of `codebook_size` codes, `code_dim` wide (= `latent_dim`,
/// since the code stands where the latent stood).
#[derive(Clone, Debug, PartialEq)]
pub struct VqConfig {
    pub codebook_size: usize,
    pub code_dim: usize,
}

#[derive(Clone, Debug, PartialEq)]
pub struct HighConfig {
    pub predictor: PredictorConfig,
    pub pred_proj: ProjConfig,
    pub macro_encoder: MacroEncoderConfig,
    pub history: usize,
}

/// Per-dimension statistics of env actions (population std), for z-scoring.
#[derive(Clone, Debug, PartialEq)]
pub struct ActionStats {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

/// Which top-level names the state_dict uses: a LeWM file (`predictor`, `pred_proj`) or a
/// combined Hi-LeWM file (`low_predictor`, `low_pred_proj`, `high_*`, ...).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    Lewm,
    HiLewm,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ModelConfig {
    pub layout: Layout,
    pub encoder: EncoderConfig,
    pub projector: ProjConfig,
    pub action_encoder: EmbedderConfig,
    pub predictor: PredictorConfig,
    pub pred_proj: ProjConfig,
    pub history: usize,
    pub frameskip: usize,
    pub action_dim: usize,
    pub action_stats: Option<ActionStats>,
    pub high: Option<HighConfig>,
}

impl ModelConfig {
    /// Latent width D.
    pub fn latent_dim(&self) -> usize {
        self.projector.output
    }
    /// Width of one normalized action block (frameskip * action_dim).
    pub fn block_dim(&self) -> usize {
        self.action_encoder.input_dim
    }
    pub fn low_predictor_prefix(&self) -> &'static str {
        match self.layout {
            Layout::Lewm => "predictor",
            Layout::HiLewm => "low_predictor",
        }
    }
    pub fn low_pred_proj_prefix(&self) -> &'static str {
        match self.layout {
            Layout::Lewm => "pred_proj",
            Layout::HiLewm => "low_pred_proj",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::{json, Value};

    /// The tiny preset with the conv encoder of the `tiny-cnn` fixture (train/make_fixtures.py).
    fn tiny_cnn() -> ModelConfig {
        let mut c = ModelConfig::tiny();
        c.encoder = EncoderConfig::Cnn(CnnConfig { image_size: 24, channels: vec![4, 6, 8], kernels: vec![5, 3, 3], hidden: 20 });
        c.projector = ProjConfig { input: 20, hidden: 48, output: 32 };
        c
    }

    #[test]
    fn cnn_config_json_round_trip() {
        let c = tiny_cnn();
        c.validate().unwrap();
        let v = c.to_json();
        assert_eq!(
            v["encoder"],
            json!({"_target_": "hilewm.cnn", "kind": "cnn", "image_size": 24, "channels": [4, 6, 8], "kernel_sizes": [5, 3, 3], "hidden_size": 20})
        );
        assert_eq!(ModelConfig::from_json(&v).unwrap(), c);
        // An explicit kind "vit" is the default spelled out.
        let mut v = ModelConfig::tiny().to_json();
        v["encoder"]["kind"] = json!("vit");
        assert_eq!(ModelConfig::from_json(&v).unwrap(), ModelConfig::tiny());
    }

    #[test]
    fn bad_cnn_configs_name_the_problem() {
        let cases: [(&str, Value, &str); 8] = [
            ("kind", json!("resnet"), "encoder.kind 'resnet' is not one of vit, cnn"),
            ("image_size", json!(20), "image_size 20 is not a multiple of 2^3"),
            ("kernel_sizes", json!([5, 3]), "3 channels and 2 kernel_sizes"),
            ("kernel_sizes", json!([5, 4, 3]), "kernel_sizes must be odd"),
            ("channels", json!([4, 0, 8]), "channels and hidden_size > 0"),
            ("channels", json!([4, "6", 8]), "'encoder.channels' must be a list of non-negative integers"),
            ("channels", json!([]), "0 channels and 3 kernel_sizes"),
            ("hidden_size", Value::Null, "missing 'encoder.hidden_size'"),
        ];
        for (key, val, needle) in cases {
            let mut v = tiny_cnn().to_json();
            v["encoder"][key] = val;
            let e = ModelConfig::from_json(&v).unwrap_err().to_string();
            assert!(e.contains(needle), "{key}: {e}");
        }
        let mut v = tiny_cnn().to_json();
        v["encoder"]["hidden_size"] = json!(24);
        let e = ModelConfig::from_json(&v).unwrap_err().to_string();
        assert!(e.contains("projector input_dim 20 != encoder hidden 24"), "{e}");
    }

    #[test]
    fn cnn_sizes_and_macs_by_hand() {
        let EncoderConfig::Cnn(c) = tiny_cnn().encoder else { unreachable!() };
        assert_eq!((c.final_size(), c.flat(), c.in_channels(0), c.in_channels(2)), (3, 72, 3, 6));
        // 12x12x4 x (3*25) + 6x6x6 x (4*9) + 3x3x8 x (6*9) + 72*20.
        let macs = 144 * 4 * 75 + 36 * 6 * 36 + 9 * 8 * 54 + 72 * 20;
        assert_eq!(tiny_cnn().encoder.macs_per_image(), macs as f64);
        // tiny ViT: 16 patches x 147 x 32, then 17 tokens x (4 d^2 + 2 d mlp + 2 t d).
        assert_eq!(ModelConfig::tiny().encoder.macs_per_image(), (16 * 147 * 32 + 17 * (4 * 1024 + 2 * 32 * 64 + 2 * 17 * 32)) as f64);
    }
}
