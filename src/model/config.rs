//! Model configs. The on-disk form is the upstream hydra model tree as JSON (docs/models.md
//! section 3), stored in a safetensors file's `__metadata__["config"]` or in a `config.json`
//! beside it. hilewm adds optional top-level keys: `frameskip`, `action_dim`, `action_stats`
//! ({"mean": [..], "std": [..]}), and explicit ViT sizes (`hidden_size`, `num_hidden_layers`,
//! `num_attention_heads`, `intermediate_size`) that override the `size` preset.
use crate::{Error, Result};
use serde_json::{json, Value};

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

    /// Checks the sizes fit together; every problem is reported at once.
    pub fn validate(&self) -> Result<()> {
        let mut p = Vec::new();
        let d = self.latent_dim();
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
        }
        if p.is_empty() {
            Ok(())
        } else {
            Err(Error::config(p.join("; ")))
        }
    }

    // ----- presets -----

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

    // ----- JSON (the upstream hydra tree) -----

    pub fn to_json(&self) -> Value {
        let pred = |c: &PredictorConfig| {
            json!({"num_frames": c.num_frames, "input_dim": c.dim, "hidden_dim": c.dim, "output_dim": c.dim,
                   "depth": c.depth, "heads": c.heads, "mlp_dim": c.mlp_dim, "dim_head": c.dim_head,
                   "dropout": 0.1, "emb_dropout": 0.0})
        };
        let proj = |c: &ProjConfig| {
            json!({"input_dim": c.input, "hidden_dim": c.hidden, "output_dim": c.output,
                   "norm_fn": {"_target_": "torch.nn.BatchNorm1d"}})
        };
        let mut v = json!({
            "encoder": encoder_json(&self.encoder),
            "projector": proj(&self.projector),
            "action_encoder": {"input_dim": self.action_encoder.input_dim,
                               "smoothed_dim": self.action_encoder.smoothed_dim,
                               "emb_dim": self.action_encoder.emb_dim,
                               "mlp_scale": self.action_encoder.mlp_scale},
            "history_size": self.history,
            "frameskip": self.frameskip,
            "action_dim": self.action_dim,
        });
        let m = v.as_object_mut().expect("object");
        match &self.high {
            None => {
                m.insert("_target_".into(), json!("stable_worldmodel.wm.lewm.LeWM"));
                m.insert("predictor".into(), pred(&self.predictor));
                m.insert("pred_proj".into(), proj(&self.pred_proj));
            }
            Some(h) => {
                m.insert("_target_".into(), json!("hi_jepa.HiJEPA"));
                m.insert("low_predictor".into(), pred(&self.predictor));
                m.insert("low_pred_proj".into(), proj(&self.pred_proj));
                m.insert("high_predictor".into(), pred(&h.predictor));
                m.insert("high_pred_proj".into(), proj(&h.pred_proj));
                let g = &h.macro_encoder;
                m.insert(
                    "latent_action_encoder".into(),
                    json!({"input_dim": g.input_dim, "latent_dim": g.latent_dim, "model_dim": g.model_dim,
                           "num_layers": g.num_layers, "num_heads": g.num_heads, "mlp_dim": g.mlp_dim,
                           "dropout": 0.1, "max_seq_len": g.max_seq_len}),
                );
                m.insert("macro_to_condition".into(), json!({"in_features": g.latent_dim, "out_features": h.predictor.dim}));
                m.insert("high_history_size".into(), json!(h.history));
            }
        }
        if let Some(s) = &self.action_stats {
            m.insert("action_stats".into(), json!({"mean": s.mean, "std": s.std}));
        }
        v
    }

    pub fn from_json(v: &Value) -> Result<Self> {
        let root = Obj { v, path: String::new() };
        let encoder = encoder_from(&root.child("encoder")?)?;
        let hi = root.has("high_predictor");
        let layout = if hi { Layout::HiLewm } else { Layout::Lewm };
        let (pn, ppn) = if hi { ("low_predictor", "low_pred_proj") } else { ("predictor", "pred_proj") };
        let ae = root.child("action_encoder")?;
        let input_dim = ae.usize("input_dim")?;
        let action_encoder = EmbedderConfig {
            input_dim,
            smoothed_dim: ae.usize_or("smoothed_dim", input_dim)?,
            emb_dim: ae.usize("emb_dim")?,
            mlp_scale: ae.usize_or("mlp_scale", 4)?,
        };
        let frameskip = root.usize_or("frameskip", 5)?;
        let action_dim = match root.opt_usize("action_dim")? {
            Some(a) => a,
            None if frameskip > 0 && input_dim % frameskip == 0 => input_dim / frameskip,
            None => return Err(Error::config(format!("action_encoder.input_dim {input_dim} is not a multiple of frameskip {frameskip}"))),
        };
        let action_stats = match root.v.get("action_stats") {
            None | Some(Value::Null) => None,
            Some(_) => {
                let s = root.child("action_stats")?;
                Some(ActionStats { mean: s.f32_list("mean")?, std: s.f32_list("std")? })
            }
        };
        let high = if hi {
            let g = root.child("latent_action_encoder")?;
            let macro_encoder = MacroEncoderConfig {
                input_dim: g.usize("input_dim")?,
                latent_dim: g.usize("latent_dim")?,
                model_dim: g.usize("model_dim")?,
                num_layers: g.usize("num_layers")?,
                num_heads: g.usize("num_heads")?,
                mlp_dim: g.usize("mlp_dim")?,
                max_seq_len: g.usize_or("max_seq_len", 15)?,
            };
            if let Ok(m2c) = root.child("macro_to_condition") {
                let inf = m2c.usize_or("in_features", macro_encoder.latent_dim)?;
                if inf != macro_encoder.latent_dim {
                    return Err(Error::config(format!("macro_to_condition.in_features {inf} != latent_action_encoder.latent_dim {}", macro_encoder.latent_dim)));
                }
            }
            Some(HighConfig {
                predictor: predictor_from(&root.child("high_predictor")?)?,
                pred_proj: proj_from(&root.child("high_pred_proj")?)?,
                macro_encoder,
                history: root.usize_or("high_history_size", 4)?,
            })
        } else {
            None
        };
        let c = ModelConfig {
            layout,
            encoder,
            projector: proj_from(&root.child("projector")?)?,
            action_encoder,
            predictor: predictor_from(&root.child(pn)?)?,
            pred_proj: proj_from(&root.child(ppn)?)?,
            history: root.usize_or("history_size", 3)?,
            frameskip,
            action_dim,
            action_stats,
            high,
        };
        c.validate()?;
        Ok(c)
    }
}

fn encoder_json(e: &EncoderConfig) -> Value {
    match e {
        EncoderConfig::Vit(e) => json!({"_target_": "stable_worldmodel.wm.utils.vit_hf", "size": "custom",
                        "patch_size": e.patch_size, "image_size": e.image_size, "pretrained": false,
                        "hidden_size": e.hidden, "num_hidden_layers": e.layers,
                        "num_attention_heads": e.heads, "intermediate_size": e.mlp}),
        EncoderConfig::Cnn(e) => json!({"_target_": "hilewm.cnn", "kind": "cnn", "image_size": e.image_size,
                        "channels": e.channels, "kernel_sizes": e.kernels, "hidden_size": e.hidden}),
    }
}

/// `encoder.kind` picks the encoder; without it the block is an upstream ViT.
fn encoder_from(enc: &Obj) -> Result<EncoderConfig> {
    match enc.opt_str("kind")?.as_deref() {
        Some("vit") | None => {}
        Some("cnn") => {
            return Ok(EncoderConfig::Cnn(CnnConfig {
                image_size: enc.usize("image_size")?,
                channels: enc.usize_list("channels")?,
                kernels: enc.usize_list("kernel_sizes")?,
                hidden: enc.usize("hidden_size")?,
            }))
        }
        Some(o) => return Err(Error::config(format!("{} '{o}' is not one of vit, cnn", enc.key("kind")))),
    }
    let (mut hidden, mut layers, mut heads, mut mlp) = match enc.opt_str("size")?.as_deref() {
        Some("tiny") => (192, 12, 3, 768),
        Some("small") => (384, 12, 6, 1536),
        Some("base") => (768, 12, 12, 3072),
        Some("custom") | None => (0, 0, 0, 0),
        Some(o) => return Err(Error::config(format!("{} '{o}' is not one of tiny, small, base, custom", enc.key("size")))),
    };
    hidden = enc.opt_usize("hidden_size")?.unwrap_or(hidden);
    layers = enc.opt_usize("num_hidden_layers")?.unwrap_or(layers);
    heads = enc.opt_usize("num_attention_heads")?.unwrap_or(heads);
    mlp = enc.opt_usize("intermediate_size")?.unwrap_or(mlp);
    if hidden == 0 || layers == 0 || heads == 0 || mlp == 0 {
        return Err(Error::config("encoder: give a size preset (tiny/small/base) or hidden_size, num_hidden_layers, num_attention_heads and intermediate_size"));
    }
    Ok(EncoderConfig::Vit(VitConfig {
        image_size: enc.usize_or("image_size", 224)?,
        patch_size: enc.usize_or("patch_size", 14)?,
        hidden,
        layers,
        heads,
        mlp,
    }))
}

fn predictor_from(o: &Obj) -> Result<PredictorConfig> {
    let hidden = o.usize("hidden_dim")?;
    for k in ["input_dim", "output_dim"] {
        if let Some(w) = o.opt_usize(k)? {
            if w != hidden {
                return Err(Error::config(format!(
                    "{}.{k} = {w} differs from hidden_dim {hidden}: predictors with input/output projections are not supported",
                    o.path
                )));
            }
        }
    }
    Ok(PredictorConfig {
        num_frames: o.usize("num_frames")?,
        dim: hidden,
        depth: o.usize("depth")?,
        heads: o.usize("heads")?,
        dim_head: o.usize_or("dim_head", 64)?,
        mlp_dim: o.usize("mlp_dim")?,
    })
}

fn proj_from(o: &Obj) -> Result<ProjConfig> {
    let input = o.usize("input_dim")?;
    Ok(ProjConfig { input, hidden: o.usize_or("hidden_dim", 2048)?, output: o.usize_or("output_dim", input)? })
}

/// A JSON object with its dotted path, for error messages that name the key.
struct Obj<'a> {
    v: &'a Value,
    path: String,
}

impl<'a> Obj<'a> {
    fn key(&self, k: &str) -> String {
        if self.path.is_empty() { k.to_string() } else { format!("{}.{k}", self.path) }
    }
    fn has(&self, k: &str) -> bool {
        self.v.get(k).is_some_and(|x| !x.is_null())
    }
    fn child(&self, k: &str) -> Result<Obj<'a>> {
        match self.v.get(k) {
            Some(x) if x.is_object() => Ok(Obj { v: x, path: self.key(k) }),
            Some(_) => Err(Error::config(format!("'{}' must be an object", self.key(k)))),
            None => Err(Error::config(format!("missing '{}'", self.key(k)))),
        }
    }
    fn opt_usize(&self, k: &str) -> Result<Option<usize>> {
        match self.v.get(k) {
            None | Some(Value::Null) => Ok(None),
            Some(x) => x
                .as_u64()
                .map(|u| Some(u as usize))
                .ok_or_else(|| Error::config(format!("'{}' must be a non-negative integer, got {x}", self.key(k)))),
        }
    }
    fn usize(&self, k: &str) -> Result<usize> {
        self.opt_usize(k)?.ok_or_else(|| Error::config(format!("missing '{}'", self.key(k))))
    }
    fn usize_or(&self, k: &str, d: usize) -> Result<usize> {
        Ok(self.opt_usize(k)?.unwrap_or(d))
    }
    fn opt_str(&self, k: &str) -> Result<Option<String>> {
        match self.v.get(k) {
            None | Some(Value::Null) => Ok(None),
            Some(Value::String(s)) => Ok(Some(s.clone())),
            Some(x) => Err(Error::config(format!("'{}' must be a string, got {x}", self.key(k)))),
        }
    }
    fn usize_list(&self, k: &str) -> Result<Vec<usize>> {
        let bad = || Error::config(format!("'{}' must be a list of non-negative integers", self.key(k)));
        let arr = self.v.get(k).and_then(|x| x.as_array()).ok_or_else(bad)?;
        arr.iter().map(|x| x.as_u64().map(|u| u as usize).ok_or_else(bad)).collect()
    }
    fn f32_list(&self, k: &str) -> Result<Vec<f32>> {
        let arr = self.v.get(k).and_then(|x| x.as_array()).ok_or_else(|| Error::config(format!("'{}' must be a list of numbers", self.key(k))))?;
        arr.iter()
            .map(|x| x.as_f64().map(|f| f as f32).ok_or_else(|| Error::config(format!("'{}' holds a non-number {x}", self.key(k)))))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
