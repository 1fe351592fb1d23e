//! The on-disk form: the upstream hydra model tree as JSON, plus hilewm's optional keys.
use super::{ActionStats, CnnConfig, EmbedderConfig, EncoderConfig, HighConfig, Layout, MacroEncoderConfig, ModelConfig, PredictorConfig, ProjConfig, VitConfig, VqConfig};
use crate::{Error, Result};
use serde_json::{json, Value};

impl ModelConfig {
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
                let mut enc = json!({"input_dim": g.input_dim, "latent_dim": g.latent_dim, "model_dim": g.model_dim,
                           "num_layers": g.num_layers, "num_heads": g.num_heads, "mlp_dim": g.mlp_dim,
                           "dropout": 0.1, "max_seq_len": g.max_seq_len});
                if let Some(q) = &g.vq {
                    enc["vq"] = json!({"codebook_size": q.codebook_size, "code_dim": q.code_dim});
                }
                m.insert("latent_action_encoder".into(), enc);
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
                vq: if g.has("vq") {
                    let q = g.child("vq")?;
                    Some(VqConfig { codebook_size: q.usize("codebook_size")?, code_dim: q.usize("code_dim")? })
                } else {
                    None
                },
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
