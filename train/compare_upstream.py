"""Checks the hilewm_train module tree against the public upstream implementation.

Upstream = `stable_worldmodel.wm.lewm` (LeWM, Predictor, Embedder, MLP; PyPI
stable-worldmodel) with a Hugging Face `transformers.ViTModel` encoder (no pooler), built at the
given preset's sizes. The same seeded random state_dict is loaded into both (strict: the key sets
must be equal, after the transformers-5 renames when transformers >= 5 is the one installed),
then encoder embeddings, teacher-forced predictor outputs, the planning rollout and its costs are
compared in float32, and both against hilewm_train in float64.

Stable-worldmodel has no Hi-LeWM; its high level is checked by driving the upstream `Predictor`
and `MLP` classes through upstream `LeWM.rollout` (history 4) with `macro_to_condition` as the
action encoder; the macro encoder g is PyTorch's own `nn.TransformerEncoder` on both sides.

    /work/venv/bin/python train/compare_upstream.py [--preset hilewm-pusht] [--seed 0]
    PYTHONPATH=/work/tf4 /work/venv/bin/python train/compare_upstream.py   # transformers 4.x
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parent))
import hilewm_train as hl  # noqa: E402
from hilewm_train.export import randomize_, v5_key  # noqa: E402
from hilewm_train.modules import preprocess_pixels  # noqa: E402
from hilewm_train.reference import rel_err  # noqa: E402


def _load_upstream():
    """stable_worldmodel.wm.lewm's two files, loaded without the package __init__ (which imports
    every environment and their optional dependencies, e.g. cv2); they need only torch/einops."""
    import importlib.util
    spec = importlib.util.find_spec("stable_worldmodel")
    if spec is None or not spec.submodule_search_locations:
        raise SystemExit("stable-worldmodel is not installed: /work/venv/bin/pip install stable-worldmodel")
    root = Path(list(spec.submodule_search_locations)[0]) / "wm" / "lewm"
    mods = {}
    for name in ("module", "lewm"):
        s = importlib.util.spec_from_file_location(f"_swm_lewm_{name}", root / f"{name}.py")
        m = importlib.util.module_from_spec(s)
        s.loader.exec_module(m)
        mods[name] = m
    return mods["lewm"].LeWM, mods["module"]


def upstream_lewm(c, predictor_cfg, pred_proj_cfg, action_encoder=None):
    import transformers
    LeWM, module = _load_upstream()
    MLP, Embedder, Predictor = module.MLP, module.Embedder, module.Predictor

    e = c.encoder
    vit = transformers.ViTModel(
        transformers.ViTConfig(hidden_size=e.hidden, num_hidden_layers=e.layers, num_attention_heads=e.heads,
                               intermediate_size=e.mlp, image_size=e.image_size, patch_size=e.patch_size),
        add_pooling_layer=False,
    )
    p = predictor_cfg
    predictor = Predictor(num_frames=p.num_frames, depth=p.depth, heads=p.heads, mlp_dim=p.mlp_dim,
                          input_dim=p.dim, hidden_dim=p.dim, output_dim=p.dim, dim_head=p.dim_head,
                          dropout=p.dropout, emb_dropout=p.emb_dropout)
    a = c.action_encoder
    act = action_encoder or Embedder(input_dim=a.input_dim, smoothed_dim=a.smoothed_dim, emb_dim=a.emb_dim,
                                     mlp_scale=a.mlp_scale)
    pr = c.projector
    projector = MLP(pr.input, pr.hidden, pr.output, norm_fn=nn.BatchNorm1d)
    pp = pred_proj_cfg
    pred_proj = MLP(pp.input, pp.hidden, pp.output, norm_fn=nn.BatchNorm1d)
    return LeWM(encoder=vit, predictor=predictor, action_encoder=act, projector=projector, pred_proj=pred_proj)


def to_upstream_names(state: dict, upstream_keys) -> dict:
    """Our keys are transformers-4 names; rename the ViT layers when upstream uses 5.x names."""
    if any(k.startswith("encoder.encoder.layer.") for k in upstream_keys):
        return dict(state)
    return {v5_key(k): v for k, v in state.items()}


def upstream_cost(up, context, goal, actions, history):
    """Upstream LeWM.rollout + criterion with the context latent cached (history 1)."""
    e, n, h, a = actions.shape
    info = {
        "pixels": torch.zeros(e, n, 1, 1),  # only its size(2) = history length is read
        "emb": context[:, None, None, :].expand(e, n, 1, -1),
        "goal_emb": goal[:, None, None, :].expand(e, n, 1, -1),
    }
    info = up.rollout(info, actions, history_size=history)
    return info["predicted_emb"], up.criterion(info)


@torch.no_grad()
def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", default="hilewm-pusht", choices=["lewm-pusht", "hilewm-pusht", "tiny"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    import importlib.metadata
    import transformers

    c = hl.preset(args.preset)
    ours = hl.build(c)
    randomize_(ours, args.seed)
    ours.eval()
    ours64 = hl.build(c)
    ours64.load_state_dict(ours.state_dict())
    ours64 = ours64.double().eval()

    # ----- low level: upstream LeWM -----
    up = upstream_lewm(c, c.predictor, c.pred_proj).eval()
    low = {k: v for k, v in ours.state_dict().items() if k.split(".")[0] in
           ("encoder", "projector", "action_encoder", c.low_predictor_prefix, c.low_pred_proj_prefix)}
    low = {("predictor" + k[len(c.low_predictor_prefix):] if k.startswith(c.low_predictor_prefix + ".") else
            "pred_proj" + k[len(c.low_pred_proj_prefix):] if k.startswith(c.low_pred_proj_prefix + ".") else k): v
           for k, v in low.items()}
    up_keys = set(up.state_dict())
    mapped = to_upstream_names(low, up_keys)
    report = {"versions": {"stable_worldmodel": importlib.metadata.version("stable-worldmodel"),
                           "transformers": transformers.__version__, "torch": torch.__version__},
              "preset": args.preset, "seed": args.seed,
              "key_sets_equal": set(mapped) == up_keys,
              "only_upstream": sorted(up_keys - set(mapped))[:10], "only_ours": sorted(set(mapped) - up_keys)[:10]}
    up.load_state_dict(mapped, strict=True)

    g = torch.Generator().manual_seed(args.seed + 1)
    s, d = c.encoder.image_size, c.latent_dim
    pixels = torch.randint(0, 256, (4, s, s, 3), generator=g, dtype=torch.uint8)
    e, n, h = 2, 8, 5
    context = torch.randn(e, d, generator=g)
    goal = torch.randn(e, d, generator=g)
    actions = torch.randn(e, n, h, c.block_dim, generator=g)
    emb_seq = torch.randn(3, c.predictor.num_frames, d, generator=g)
    act_seq = torch.randn(3, c.predictor.num_frames, c.block_dim, generator=g)

    errs = {}
    img = preprocess_pixels(pixels)
    up_emb = up.encode({"pixels": img[:, None]})["emb"][:, 0]
    our_emb = ours.encode_pixels(pixels)
    ref_emb = ours64.encode_pixels(pixels)
    errs["emb"] = (rel_err(our_emb, up_emb), rel_err(up_emb, ref_emb), rel_err(our_emb, ref_emb))
    up_pred = up.predict(emb_seq, up.action_encoder(act_seq))
    our_pred = ours.predict(emb_seq, ours.action_encoder(act_seq))
    ref_pred = ours64.predict(emb_seq.double(), ours64.action_encoder(act_seq.double()))
    errs["predict"] = (rel_err(our_pred, up_pred), rel_err(up_pred, ref_pred), rel_err(our_pred, ref_pred))
    up_roll, up_c = upstream_cost(up, context, goal, actions, c.predictor.num_frames)
    our_final = ours.low_rollout(context, actions)
    ref_final = ours64.low_rollout(context.double(), actions.double())
    errs["low_final"] = (rel_err(our_final, up_roll[:, :, -1]), rel_err(up_roll[:, :, -1], ref_final),
                         rel_err(our_final, ref_final))
    our_c = hl.terminal_cost(our_final, goal)
    ref_c = hl.terminal_cost(ref_final, goal.double())
    errs["low_cost"] = (rel_err(our_c, up_c), rel_err(up_c, ref_c), rel_err(our_c, ref_c))

    # ----- high level through upstream classes -----
    if c.high is not None:
        hc = c.high
        uph = upstream_lewm(c, hc.predictor, hc.pred_proj,
                            action_encoder=nn.Linear(hc.macro_encoder.latent_dim, hc.predictor.dim)).eval()
        st = ours.state_dict()
        hs = {}
        for k, v in st.items():
            for ours_p, up_p in (("high_predictor.", "predictor."), ("high_pred_proj.", "pred_proj."),
                                 ("macro_to_condition.", "action_encoder."),
                                 ("encoder.", "encoder."), ("projector.", "projector.")):
                if k.startswith(ours_p):
                    hs[up_p + k[len(ours_p):]] = v
        uph.load_state_dict(to_upstream_names(hs, set(uph.state_dict())), strict=True)
        macros = torch.randn(e, n, 3, hc.macro_encoder.latent_dim, generator=g)
        up_hroll, up_hc = upstream_cost(uph, context, goal, macros, hc.predictor.num_frames)
        our_sub = ours.high_rollout(context, macros)
        ref_sub = ours64.high_rollout(context.double(), macros.double())
        errs["high_subgoals"] = (rel_err(our_sub, up_hroll[:, :, 1:]), rel_err(up_hroll[:, :, 1:], ref_sub),
                                 rel_err(our_sub, ref_sub))
        our_hc = ours.high_cost(context, goal, macros)
        ref_hc = hl.terminal_cost(ref_sub[:, :, -1], goal.double())
        errs["high_cost"] = (rel_err(our_hc, up_hc), rel_err(up_hc, ref_hc), rel_err(our_hc, ref_hc))
        chunks = torch.randn(5, hc.macro_encoder.max_seq_len, c.block_dim, generator=g)
        lens = torch.tensor([1, hc.macro_encoder.max_seq_len, 4, 9, 6])
        our_l = ours.encode_macros(chunks, lens)
        ref_l = ours64.encode_macros(chunks.double(), lens)
        errs["macro_latents"] = (float("nan"), float("nan"), rel_err(our_l, ref_l))

    report["rel_err (ours_f32 vs upstream_f32, upstream_f32 vs ours_f64, ours_f32 vs ours_f64)"] = errs
    worst = max(v[0] for k, v in errs.items() if k != "macro_latents")
    report["max_rel_err_ours_vs_upstream"] = worst
    print(json.dumps(report, indent=1))
    if not report["key_sets_equal"] or worst > 1e-5:
        sys.exit(1)


if __name__ == "__main__":
    main()
