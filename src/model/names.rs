//! The expected state_dict of a config: every tensor name (upstream names, transformers 4.x
//! ViT keys), its shape and whether it is a trainable parameter. One list drives weight
//! validation, parameter counts, random init and the PyTorch twin's tests.
use super::config::*;

#[derive(Clone, Debug, PartialEq)]
pub struct ParamSpec {
    pub name: String,
    pub shape: Vec<usize>,
    /// False for BatchNorm running statistics (buffers).
    pub trainable: bool,
    /// Top-level module (first key component).
    pub module: String,
}

#[derive(Default)]
struct Specs(Vec<ParamSpec>);

impl Specs {
    fn add(&mut self, name: String, shape: &[usize]) {
        self.push(name, shape, true)
    }
    fn push(&mut self, name: String, shape: &[usize], trainable: bool) {
        let module = name.split('.').next().unwrap_or("").to_string();
        self.0.push(ParamSpec { name, shape: shape.to_vec(), trainable, module });
    }
    fn linear(&mut self, p: &str, out: usize, inp: usize, bias: bool) {
        self.add(format!("{p}.weight"), &[out, inp]);
        if bias {
            self.add(format!("{p}.bias"), &[out]);
        }
    }
    fn norm(&mut self, p: &str, d: usize) {
        self.add(format!("{p}.weight"), &[d]);
        self.add(format!("{p}.bias"), &[d]);
    }
    fn proj(&mut self, p: &str, c: &ProjConfig) {
        self.linear(&format!("{p}.net.0"), c.hidden, c.input, true);
        self.norm(&format!("{p}.net.1"), c.hidden);
        self.push(format!("{p}.net.1.running_mean"), &[c.hidden], false);
        self.push(format!("{p}.net.1.running_var"), &[c.hidden], false);
        self.linear(&format!("{p}.net.3"), c.output, c.hidden, true);
    }
    fn predictor(&mut self, p: &str, c: &PredictorConfig) {
        self.add(format!("{p}.pos_embedding"), &[1, c.num_frames, c.dim]);
        for j in 0..c.depth {
            let b = format!("{p}.transformer.layers.{j}");
            self.linear(&format!("{b}.adaLN_modulation.1"), 6 * c.dim, c.dim, true);
            self.norm(&format!("{b}.attn.norm"), c.dim);
            self.linear(&format!("{b}.attn.to_qkv"), 3 * c.inner(), c.dim, false);
            self.linear(&format!("{b}.attn.to_out.0"), c.dim, c.inner(), true);
            self.norm(&format!("{b}.mlp.net.0"), c.dim);
            self.linear(&format!("{b}.mlp.net.1"), c.mlp_dim, c.dim, true);
            self.linear(&format!("{b}.mlp.net.4"), c.dim, c.mlp_dim, true);
        }
        self.norm(&format!("{p}.transformer.norm"), c.dim);
    }
}

/// Every tensor a weight file of this config must hold (the optional
/// `num_batches_tracked` counters are accepted and ignored by the loader, not listed).
pub fn expected_tensors(c: &ModelConfig) -> Vec<ParamSpec> {
    let mut s = Specs::default();
    match &c.encoder {
        EncoderConfig::Vit(e) => s.vit(e),
        EncoderConfig::Cnn(e) => s.cnn(e),
    }
    s.proj("projector", &c.projector);
    let a = &c.action_encoder;
    s.linear_conv("action_encoder.patch_embed", a.smoothed_dim, &[a.input_dim, 1]);
    s.linear("action_encoder.embed.0", a.mlp_scale * a.emb_dim, a.smoothed_dim, true);
    s.linear("action_encoder.embed.2", a.emb_dim, a.mlp_scale * a.emb_dim, true);
    s.predictor(c.low_predictor_prefix(), &c.predictor);
    s.proj(c.low_pred_proj_prefix(), &c.pred_proj);
    if let Some(h) = &c.high {
        s.predictor("high_predictor", &h.predictor);
        s.proj("high_pred_proj", &h.pred_proj);
        let g = &h.macro_encoder;
        s.linear("latent_action_encoder.input_proj", g.model_dim, g.input_dim, true);
        s.add("latent_action_encoder.cls_token".into(), &[1, 1, g.model_dim]);
        s.add("latent_action_encoder.pos_embedding".into(), &[1, g.max_seq_len + 1, g.model_dim]);
        for i in 0..g.num_layers {
            let l = format!("latent_action_encoder.encoder.layers.{i}");
            s.add(format!("{l}.self_attn.in_proj_weight"), &[3 * g.model_dim, g.model_dim]);
            s.add(format!("{l}.self_attn.in_proj_bias"), &[3 * g.model_dim]);
            s.linear(&format!("{l}.self_attn.out_proj"), g.model_dim, g.model_dim, true);
            s.linear(&format!("{l}.linear1"), g.mlp_dim, g.model_dim, true);
            s.linear(&format!("{l}.linear2"), g.model_dim, g.mlp_dim, true);
            s.norm(&format!("{l}.norm1"), g.model_dim);
            s.norm(&format!("{l}.norm2"), g.model_dim);
        }
        s.linear("latent_action_encoder.output_proj", g.latent_dim, g.model_dim, true);
        if let Some(q) = &g.vq {
            s.add("latent_action_encoder.codebook.weight".into(), &[q.codebook_size, q.code_dim]);
        }
        s.linear("macro_to_condition", h.predictor.dim, g.latent_dim, true);
    }
    s.0
}

impl Specs {
    /// The Hugging Face ViT (transformers 4.x keys).
    fn vit(&mut self, e: &VitConfig) {
        self.linear_conv("encoder.embeddings.patch_embeddings.projection", e.hidden, &[3, e.patch_size, e.patch_size]);
        self.add("encoder.embeddings.cls_token".into(), &[1, 1, e.hidden]);
        self.add("encoder.embeddings.position_embeddings".into(), &[1, e.tokens(), e.hidden]);
        for i in 0..e.layers {
            let l = format!("encoder.encoder.layer.{i}");
            self.norm(&format!("{l}.layernorm_before"), e.hidden);
            for q in ["query", "key", "value"] {
                self.linear(&format!("{l}.attention.attention.{q}"), e.hidden, e.hidden, true);
            }
            self.linear(&format!("{l}.attention.output.dense"), e.hidden, e.hidden, true);
            self.norm(&format!("{l}.layernorm_after"), e.hidden);
            self.linear(&format!("{l}.intermediate.dense"), e.mlp, e.hidden, true);
            self.linear(&format!("{l}.output.dense"), e.hidden, e.mlp, true);
        }
        self.norm("encoder.layernorm", e.hidden);
    }

    /// hilewm's conv encoder: `encoder.convs.{i}` Conv2d layers, then `encoder.fc`.
    fn cnn(&mut self, e: &CnnConfig) {
        for (i, (&co, &k)) in e.channels.iter().zip(&e.kernels).enumerate() {
            self.linear_conv(&format!("encoder.convs.{i}"), co, &[e.in_channels(i), k, k]);
        }
        self.linear("encoder.fc", e.hidden, e.flat(), true);
    }

    /// A convolution: weight [out, ...kernel], bias [out].
    fn linear_conv(&mut self, p: &str, out: usize, kernel: &[usize]) {
        let mut shape = vec![out];
        shape.extend_from_slice(kernel);
        self.add(format!("{p}.weight"), &shape);
        self.add(format!("{p}.bias"), &[out]);
    }
}

/// Maps a transformers >= 5 ViT key to the 4.x name used here; other keys pass unchanged.
pub fn canonical_key(k: &str) -> String {
    // Both `encoder.layers.N.` and `encoder.encoder.layers.N.` occur in the wild.
    let Some(rest) = k.strip_prefix("encoder.encoder.layers.").or_else(|| k.strip_prefix("encoder.layers.")) else {
        return k.to_string();
    };
    let Some((idx, tail)) = rest.split_once('.') else { return k.to_string() };
    let tail = match tail {
        t if t.starts_with("attention.q_proj.") => t.replacen("attention.q_proj.", "attention.attention.query.", 1),
        t if t.starts_with("attention.k_proj.") => t.replacen("attention.k_proj.", "attention.attention.key.", 1),
        t if t.starts_with("attention.v_proj.") => t.replacen("attention.v_proj.", "attention.attention.value.", 1),
        t if t.starts_with("attention.o_proj.") => t.replacen("attention.o_proj.", "attention.output.dense.", 1),
        t if t.starts_with("mlp.fc1.") => t.replacen("mlp.fc1.", "intermediate.dense.", 1),
        t if t.starts_with("mlp.fc2.") => t.replacen("mlp.fc2.", "output.dense.", 1),
        t => t.to_string(),
    };
    format!("encoder.encoder.layer.{idx}.{tail}")
}

/// Trainable parameter count per top-level module, in state_dict order of first appearance.
pub fn param_counts(specs: &[ParamSpec]) -> Vec<(String, usize)> {
    let mut out: Vec<(String, usize)> = Vec::new();
    for s in specs.iter().filter(|s| s.trainable) {
        let n: usize = s.shape.iter().product();
        match out.iter_mut().find(|(m, _)| *m == s.module) {
            Some((_, c)) => *c += n,
            None => out.push((s.module.clone(), n)),
        }
    }
    out
}
