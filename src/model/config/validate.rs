//! The checks a config passes before any tensor is read: every size fits the others.
use super::{EncoderConfig, ModelConfig, PredictorConfig, ProjConfig};
use crate::{Error, Result};

/// The largest any single size of a config may be (a width, a count of heads or layers, a
/// sequence length): published models stay below 2^13, and with every size below 2^20 no
/// product of the shapes' arithmetic (a few factors each) can overflow 64 bits.
pub const MAX_SIZE: usize = 1 << 20;

/// The largest image side a config may name: a real encoder's images are a few hundred pixels,
/// and pixel counts of larger sides overflow the frame arithmetic long before memory runs out.
pub const MAX_IMAGE_SIZE: usize = 4096;

impl ModelConfig {
    /// The repeated layers a config names (what `names::expected_tensors` enumerates once each):
    /// (field, count).
    pub fn layer_counts(&self) -> Vec<(&'static str, usize)> {
        let mut v = match &self.encoder {
            EncoderConfig::Vit(e) => vec![("encoder.num_hidden_layers", e.layers)],
            EncoderConfig::Cnn(e) => vec![("encoder.channels", e.channels.len())],
        };
        v.push(("predictor.depth", self.predictor.depth));
        if let Some(h) = &self.high {
            v.push(("high_predictor.depth", h.predictor.depth));
            v.push(("latent_action_encoder.num_layers", h.macro_encoder.num_layers));
        }
        v
    }

    /// A weight file of `tensors` tensors can hold this config: every repeated layer has tensors
    /// of its own, so no layer count can exceed the file's tensor count. Checked before the
    /// expected tensor list is built, whose size the counts drive (a corrupt depth of 1e9 would
    /// otherwise allocate gigabytes before any tensor is compared).
    pub fn check_layer_counts(&self, tensors: usize, file: &str) -> Result<()> {
        let too_many: Vec<String> = self
            .layer_counts()
            .into_iter()
            .filter(|(_, n)| *n > tensors)
            .map(|(f, n)| format!("{f} = {n}"))
            .collect();
        if too_many.is_empty() {
            return Ok(());
        }
        Err(Error::config(format!(
            "{file}: config names more layers than the file has tensors ({tensors}): {}; each layer has tensors of its own, so the config does not describe this file",
            too_many.join(", ")
        )))
    }

    /// Every size field of the config, by its name in the JSON.
    fn sizes(&self) -> Vec<(String, usize)> {
        let mut v: Vec<(String, usize)> = Vec::new();
        let mut add = |name: &str, x: usize| v.push((name.to_string(), x));
        match &self.encoder {
            EncoderConfig::Vit(e) => {
                for (n, x) in [("image_size", e.image_size), ("patch_size", e.patch_size), ("hidden_size", e.hidden), ("num_hidden_layers", e.layers), ("num_attention_heads", e.heads), ("intermediate_size", e.mlp)] {
                    add(&format!("encoder.{n}"), x);
                }
            }
            EncoderConfig::Cnn(e) => {
                add("encoder.image_size", e.image_size);
                add("encoder.hidden_size", e.hidden);
                add("encoder.channels (count)", e.channels.len());
                e.channels.iter().for_each(|&c| add("encoder.channels", c));
                e.kernels.iter().for_each(|&k| add("encoder.kernel_sizes", k));
            }
        }
        let proj = |v: &mut Vec<(String, usize)>, name: &str, c: &ProjConfig| {
            for (n, x) in [("input_dim", c.input), ("hidden_dim", c.hidden), ("output_dim", c.output)] {
                v.push((format!("{name}.{n}"), x));
            }
        };
        let pred = |v: &mut Vec<(String, usize)>, name: &str, c: &PredictorConfig| {
            for (n, x) in [("num_frames", c.num_frames), ("hidden_dim", c.dim), ("depth", c.depth), ("heads", c.heads), ("dim_head", c.dim_head), ("mlp_dim", c.mlp_dim)] {
                v.push((format!("{name}.{n}"), x));
            }
        };
        proj(&mut v, "projector", &self.projector);
        proj(&mut v, "pred_proj", &self.pred_proj);
        pred(&mut v, "predictor", &self.predictor);
        let a = &self.action_encoder;
        for (n, x) in [("input_dim", a.input_dim), ("smoothed_dim", a.smoothed_dim), ("emb_dim", a.emb_dim), ("mlp_scale", a.mlp_scale)] {
            v.push((format!("action_encoder.{n}"), x));
        }
        for (n, x) in [("history_size", self.history), ("frameskip", self.frameskip), ("action_dim", self.action_dim)] {
            v.push((n.to_string(), x));
        }
        if let Some(h) = &self.high {
            pred(&mut v, "high_predictor", &h.predictor);
            proj(&mut v, "high_pred_proj", &h.pred_proj);
            let m = &h.macro_encoder;
            for (n, x) in [("input_dim", m.input_dim), ("latent_dim", m.latent_dim), ("model_dim", m.model_dim), ("num_layers", m.num_layers), ("num_heads", m.num_heads), ("mlp_dim", m.mlp_dim), ("max_seq_len", m.max_seq_len)] {
                v.push((format!("latent_action_encoder.{n}"), x));
            }
            if let Some(q) = &m.vq {
                v.push(("latent_action_encoder.vq.codebook_size".into(), q.codebook_size));
                v.push(("latent_action_encoder.vq.code_dim".into(), q.code_dim));
            }
            v.push(("high_history_size".into(), h.history));
        }
        v
    }

    /// Checks the sizes fit together; every problem is reported at once. Sizes beyond
    /// `MAX_SIZE` are reported before anything is computed from them.
    pub fn validate(&self) -> Result<()> {
        let huge: Vec<String> = self.sizes().into_iter().filter(|(_, x)| *x > MAX_SIZE).map(|(n, x)| format!("{n} = {x}")).collect();
        if !huge.is_empty() {
            return Err(Error::config(format!("config sizes larger than {MAX_SIZE}: {}", huge.join(", "))));
        }
        let mut p = Vec::new();
        self.encoder_problems(&mut p);
        self.low_problems(&mut p);
        self.high_problems(&mut p);
        if p.is_empty() {
            Ok(())
        } else {
            Err(Error::config(p.join("; ")))
        }
    }

    /// The image encoder's sizes: patches tile the image, heads split the width, convs halve it.
    fn encoder_problems(&self, p: &mut Vec<String>) {
        let side = match &self.encoder {
            EncoderConfig::Vit(e) => e.image_size,
            EncoderConfig::Cnn(e) => e.image_size,
        };
        if side > MAX_IMAGE_SIZE {
            p.push(format!("encoder image_size {side} is larger than {MAX_IMAGE_SIZE} pixels"));
        }
        match &self.encoder {
            EncoderConfig::Vit(e) => {
                if e.patch_size == 0 || !e.image_size.is_multiple_of(e.patch_size) {
                    p.push(format!("encoder image_size {} is not a multiple of patch_size {}", e.image_size, e.patch_size));
                }
                if e.heads == 0 || !e.hidden.is_multiple_of(e.heads) {
                    p.push(format!("encoder hidden {} is not divisible by its {} heads", e.hidden, e.heads));
                }
            }
            EncoderConfig::Cnn(e) => {
                let n = e.channels.len();
                if n == 0 || e.kernels.len() != n {
                    p.push(format!("encoder: {n} channels and {} kernel_sizes; give one of each per conv layer", e.kernels.len()));
                } else if n >= usize::BITS as usize || e.image_size == 0 || !e.image_size.is_multiple_of(1 << n) {
                    p.push(format!("encoder image_size {} is not a multiple of 2^{n} ({n} stride-2 convs)", e.image_size));
                }
                if e.kernels.iter().any(|k| k % 2 == 0) || e.channels.contains(&0) || e.hidden == 0 {
                    p.push("encoder kernel_sizes must be odd, channels and hidden_size > 0".into());
                }
            }
        }
    }

    /// The LeWM's widths: projector, predictor, action encoder and action statistics agree.
    fn low_problems(&self, p: &mut Vec<String>) {
        let d = self.latent_dim();
        if self.projector.input != self.encoder.hidden() {
            p.push(format!("projector input_dim {} != encoder hidden {}", self.projector.input, self.encoder.hidden()));
        }
        let pr = &self.predictor;
        if pr.dim != d {
            p.push(format!("predictor width {} != latent dim {}", pr.dim, d));
        }
        if self.pred_proj.input != d || self.pred_proj.output != d {
            p.push(format!("pred_proj must map {d} -> {d}, got {} -> {}", self.pred_proj.input, self.pred_proj.output));
        }
        if self.action_encoder.emb_dim != d {
            p.push(format!("action_encoder emb_dim {} != latent dim {}", self.action_encoder.emb_dim, d));
        }
        if self.frameskip == 0 || self.action_dim * self.frameskip != self.action_encoder.input_dim {
            p.push(format!(
                "action_encoder input_dim {} != frameskip {} x action_dim {}",
                self.action_encoder.input_dim, self.frameskip, self.action_dim
            ));
        }
        if let Some(s) = &self.action_stats {
            if s.mean.len() != self.action_dim || s.std.len() != self.action_dim {
                p.push(format!("action_stats must have {} means and stds", self.action_dim));
            }
            if s.std.iter().any(|v| *v <= 0.0 || !v.is_finite()) || s.mean.iter().any(|v| !v.is_finite()) {
                p.push("action_stats std must be finite and > 0, mean finite".into());
            }
        }
        for (name, c) in std::iter::once(("predictor", pr)).chain(self.high.as_ref().map(|h| ("high_predictor", &h.predictor))) {
            if c.num_frames == 0 || c.depth == 0 || c.heads == 0 || c.dim_head == 0 {
                p.push(format!("{name}: num_frames, depth, heads and dim_head must be > 0"));
            }
        }
    }

    /// The high level's widths: its predictor, macro encoder (and codebook) fit the LeWM.
    fn high_problems(&self, p: &mut Vec<String>) {
        let d = self.latent_dim();
        if let Some(h) = &self.high {
            if h.predictor.dim != d {
                p.push(format!("high_predictor width {} != latent dim {d}", h.predictor.dim));
            }
            let m = &h.macro_encoder;
            if m.input_dim != self.block_dim() {
                p.push(format!("latent_action_encoder input_dim {} != action block width {}", m.input_dim, self.block_dim()));
            }
            if m.num_heads == 0 || m.model_dim % m.num_heads != 0 {
                p.push(format!("latent_action_encoder model_dim {} not divisible by {} heads", m.model_dim, m.num_heads));
            }
            if h.pred_proj.input != d || h.pred_proj.output != d {
                p.push("high_pred_proj must map D -> D".into());
            }
            if let Some(q) = &m.vq {
                if q.codebook_size == 0 {
                    p.push("latent_action_encoder.vq.codebook_size must be >= 1".into());
                }
                if q.code_dim != m.latent_dim {
                    p.push(format!(
                        "latent_action_encoder.vq.code_dim {} != latent_dim {} (the nearest code replaces the latent)",
                        q.code_dim, m.latent_dim
                    ));
                }
            }
        }
    }
}
