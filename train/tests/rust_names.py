"""The tensor list of src/model/names.rs (`expected_tensors`), transcribed so the Python module
tree is checked against what the Rust loader will demand. Keep in step with names.rs."""


def expected_tensors(c):
    """[(name, shape, trainable)] in names.rs order."""
    out = []

    def add(name, shape, trainable=True):
        out.append((name, tuple(shape), trainable))

    def linear(p, o, i, bias=True):
        add(f"{p}.weight", (o, i))
        if bias:
            add(f"{p}.bias", (o,))

    def norm(p, d):
        add(f"{p}.weight", (d,))
        add(f"{p}.bias", (d,))

    def conv(p, o, kernel):
        add(f"{p}.weight", (o, *kernel))
        add(f"{p}.bias", (o,))

    def proj(p, pc):
        linear(f"{p}.net.0", pc.hidden, pc.input)
        norm(f"{p}.net.1", pc.hidden)
        add(f"{p}.net.1.running_mean", (pc.hidden,), False)
        add(f"{p}.net.1.running_var", (pc.hidden,), False)
        linear(f"{p}.net.3", pc.output, pc.hidden)

    def predictor(p, pc):
        add(f"{p}.pos_embedding", (1, pc.num_frames, pc.dim))
        for j in range(pc.depth):
            b = f"{p}.transformer.layers.{j}"
            linear(f"{b}.adaLN_modulation.1", 6 * pc.dim, pc.dim)
            norm(f"{b}.attn.norm", pc.dim)
            linear(f"{b}.attn.to_qkv", 3 * pc.heads * pc.dim_head, pc.dim, bias=False)
            linear(f"{b}.attn.to_out.0", pc.dim, pc.heads * pc.dim_head)
            norm(f"{b}.mlp.net.0", pc.dim)
            linear(f"{b}.mlp.net.1", pc.mlp_dim, pc.dim)
            linear(f"{b}.mlp.net.4", pc.dim, pc.mlp_dim)
        norm(f"{p}.transformer.norm", pc.dim)

    e = c.encoder
    if hasattr(e, "channels"):  # the conv encoder
        ins = [3, *e.channels[:-1]]
        for i, (ci, co, k) in enumerate(zip(ins, e.channels, e.kernels)):
            conv(f"encoder.convs.{i}", co, (ci, k, k))
        linear("encoder.fc", e.hidden, e.channels[-1] * e.final_size ** 2)
    else:
        conv("encoder.embeddings.patch_embeddings.projection", e.hidden, (3, e.patch_size, e.patch_size))
        add("encoder.embeddings.cls_token", (1, 1, e.hidden))
        add("encoder.embeddings.position_embeddings", (1, e.tokens, e.hidden))
        for i in range(e.layers):
            l = f"encoder.encoder.layer.{i}"
            norm(f"{l}.layernorm_before", e.hidden)
            for q in ("query", "key", "value"):
                linear(f"{l}.attention.attention.{q}", e.hidden, e.hidden)
            linear(f"{l}.attention.output.dense", e.hidden, e.hidden)
            norm(f"{l}.layernorm_after", e.hidden)
            linear(f"{l}.intermediate.dense", e.mlp, e.hidden)
            linear(f"{l}.output.dense", e.hidden, e.mlp)
        norm("encoder.layernorm", e.hidden)
    proj("projector", c.projector)
    a = c.action_encoder
    conv("action_encoder.patch_embed", a.smoothed_dim, (a.input_dim, 1))
    linear("action_encoder.embed.0", a.mlp_scale * a.emb_dim, a.smoothed_dim)
    linear("action_encoder.embed.2", a.emb_dim, a.mlp_scale * a.emb_dim)
    predictor(c.low_predictor_prefix, c.predictor)
    proj(c.low_pred_proj_prefix, c.pred_proj)
    if c.high is not None:
        h = c.high
        predictor("high_predictor", h.predictor)
        proj("high_pred_proj", h.pred_proj)
        g = h.macro_encoder
        linear("latent_action_encoder.input_proj", g.model_dim, g.input_dim)
        add("latent_action_encoder.cls_token", (1, 1, g.model_dim))
        add("latent_action_encoder.pos_embedding", (1, g.max_seq_len + 1, g.model_dim))
        for i in range(g.num_layers):
            l = f"latent_action_encoder.encoder.layers.{i}"
            add(f"{l}.self_attn.in_proj_weight", (3 * g.model_dim, g.model_dim))
            add(f"{l}.self_attn.in_proj_bias", (3 * g.model_dim,))
            linear(f"{l}.self_attn.out_proj", g.model_dim, g.model_dim)
            linear(f"{l}.linear1", g.mlp_dim, g.model_dim)
            linear(f"{l}.linear2", g.model_dim, g.mlp_dim)
            norm(f"{l}.norm1", g.model_dim)
            norm(f"{l}.norm2", g.model_dim)
        linear("latent_action_encoder.output_proj", g.latent_dim, g.model_dim)
        if g.vq is not None:
            add("latent_action_encoder.codebook.weight", (g.vq.codebook_size, g.vq.code_dim))
        linear("macro_to_condition", h.predictor.dim, g.latent_dim)
    return out
