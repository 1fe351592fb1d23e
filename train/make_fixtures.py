"""Writes the parity fixtures committed in tests/fixtures/<name>/ (read by `cargo test`).

Each fixture: `model.safetensors` (seeded random weights, config in the metadata),
`inputs.safetensors` and `expected.safetensors` (the `hilewm forward` tensor names, see
hilewm_train/reference.py). Expected outputs are computed in float64 from exactly the stored
(rounded) weights and inputs, then stored as f32; `expected.safetensors` metadata records the
error of a float32 PyTorch run against them (`f32_torch_rel_err`, max|a-b|/max|b| per output).

    /work/venv/bin/python train/make_fixtures.py [--out tests/fixtures] [--only NAME]

`tiny-decoder` is the latent decoder probe: `inputs.safetensors` `latents`, `expected` `images`.
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import torch
from safetensors.torch import save_file

sys.path.insert(0, str(Path(__file__).resolve().parent))
from hilewm_train import config as cfg  # noqa: E402
from hilewm_train.decoder import DecoderConfig, LatentDecoder, load_decoder, randomize_decoder_, save_decoder  # noqa: E402
from hilewm_train.export import load_model, randomize_, save_model  # noqa: E402
from hilewm_train.models import build  # noqa: E402
from hilewm_train.reference import forward_all, random_inputs, rel_err  # noqa: E402


def tiny_lewm_config() -> cfg.ModelConfig:
    """A LeWM-only config off the tiny preset's grid: 2 ViT layers of 3 heads over 30x30 images
    in 6x6 patches, a 2-block predictor whose attention is wider (3 x 12 = 36) than its width."""
    c = cfg.tiny().lewm_only()
    c.encoder = cfg.VitConfig(image_size=30, patch_size=6, hidden=24, layers=2, heads=3, mlp=40)
    c.projector = cfg.ProjConfig(24, 48, 32)
    c.predictor = replace(c.predictor, depth=2, heads=3, dim_head=12, mlp_dim=56)
    c.pred_proj = cfg.ProjConfig(32, 48, 32)
    c.action_stats = cfg.ActionStats([0.1, -0.2], [0.5, 2.0])
    c.validate()
    return c


def tiny_cnn_config() -> cfg.ModelConfig:
    """The tiny Hi-LeWM with the conv encoder: 3 stride-2 convs (5x5 x4, 3x3 x6, 3x3 x8) over
    24x24 images (-> 3x3 x 8 = 72 features) and a Linear 72 -> 20 (hidden != latent 32)."""
    c = cfg.tiny()
    c.encoder = cfg.CnnConfig(image_size=24, channels=[4, 6, 8], kernels=[5, 3, 3], hidden=20)
    c.projector = cfg.ProjConfig(20, 48, 32)
    c.validate()
    return c


def tiny_vq_config() -> cfg.ModelConfig:
    """The tiny Hi-LeWM with a VQ macro encoder: 16 codes of d_l = 8 after output_proj."""
    c = cfg.tiny()
    c.high.macro_encoder.vq = cfg.VqConfig(codebook_size=16, code_dim=8)
    c.validate()
    return c


def code_margins(model, inputs) -> list:
    """Per chunk, the gap between the second-nearest and the nearest code's squared distance
    over the nearest one's, in float64: a fixture whose gaps are large against f32 rounding
    (~1e-6) picks the same codes on every backend."""
    with torch.no_grad():
        from hilewm_train.modules import lengths_to_mask
        mask = lengths_to_mask(inputs["chunk_lens"], inputs["chunks"].shape[1])
        z = model.latent_action_encoder(inputs["chunks"].double(), mask)
        d = ((z[:, None, :] - model.latent_action_encoder.codebook.weight[None]) ** 2).sum(-1)
        two = d.sort(-1).values[:, :2]
    return ((two[:, 1] - two[:, 0]) / two[:, 0]).tolist()


# name -> (config, seed, storage dtype, ViT key names, input shapes)
FIXTURES = {
    "tiny": (cfg.tiny, 1, "f32", 4, dict(pixels_b=3, e=2, n=3, h_low=5, h_high=3, chunk_lens=(1, 11, 4, 9, 6))),
    "tiny-lewm": (tiny_lewm_config, 2, "f32", 4, dict(pixels_b=2, e=3, n=2, h_low=7)),
    "tiny-v5-f16": (cfg.tiny, 3, "f16", 5, dict(pixels_b=2, e=1, n=4, h_low=6, h_high=5,
                                                chunk_lens=(15, 1, 7), chunk_len=15)),
    "tiny-cnn": (tiny_cnn_config, 5, "f32", 4, dict(pixels_b=3, e=2, n=2, h_low=4, h_high=2,
                                                   chunk_lens=(3, 5), chunk_len=5)),
    "tiny-bf16": (cfg.tiny, 4, "bf16", 4, dict(pixels_b=1, e=2, n=2, h_low=4, h_high=2,
                                               chunk_lens=(3, 1, 5, 2), chunk_len=5)),
    "tiny-vq": (tiny_vq_config, 7, "f32", 4, dict(pixels_b=1, e=2, n=2, h_low=3, h_high=2,
                                                 chunk_lens=(5, 1, 3, 5, 2, 4, 5, 1, 3), chunk_len=5)),
}

# A VQ fixture's chosen codes must not sit on a near-tie (see code_margins).
MIN_CODE_MARGIN = 1e-3


# The latent decoder probe (hilewm_train/decoder.py): name -> (config, seed, latents). Its
# `inputs.safetensors` holds `latents` [B, D], `expected.safetensors` `images` [B, S, S, 3]
# (ImageNet-normalized). Off the defaults' grid: 28 px in patches of 7 (4 x 4 queries), the
# tiny model's latent 32, width 24, 2 blocks of 3 heads (8 wide), MLP ratio 2.
DECODER_FIXTURES = {
    "tiny-decoder": (DecoderConfig(latent_dim=32, image_size=28, patch_size=7, width=24, depth=2, heads=3, mlp_ratio=2), 6, 3),
}


def make_decoder(name: str, out_root: Path) -> dict:
    config, seed, n = DECODER_FIXTURES[name]
    out = out_root / name
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(seed)
    model = LatentDecoder(config)
    randomize_decoder_(model, seed)
    save_decoder(model, out / "model.safetensors")
    z = torch.randn(n, config.latent_dim, generator=torch.Generator().manual_seed(seed + 100))
    save_file({"latents": z.contiguous()}, str(out / "inputs.safetensors"))
    with torch.no_grad():
        ref = load_decoder(out / "model.safetensors", torch.float64)(z.double())
        f32 = load_decoder(out / "model.safetensors")(z)
    errs = {"images": rel_err(f32, ref)}
    meta = {"f32_torch_rel_err": json.dumps(errs), "computed_in": "float64", "made_by": "train/make_fixtures.py"}
    save_file({"images": ref.float().contiguous()}, str(out / "expected.safetensors"), metadata=meta)
    return {"dir": str(out), "latents": list(z.shape), "images": list(ref.shape), "f32_rel_err": errs}


def make(name: str, out_root: Path) -> dict:
    make_config, seed, dtype, vit_names, shapes = FIXTURES[name]
    config = make_config()
    out = out_root / name
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(seed)
    model = build(config)
    randomize_(model, seed)
    save_model(model, out / "model.safetensors", dtype=dtype, vit_names=vit_names)
    inputs = random_inputs(config, seed + 100, **shapes)
    save_file({k: v.contiguous() for k, v in inputs.items()}, str(out / "inputs.safetensors"))
    # The truth: float64 over the weights exactly as stored.
    ref = forward_all(load_model(out / "model.safetensors", dtype=torch.float64), inputs)
    f32 = forward_all(load_model(out / "model.safetensors", dtype=torch.float32), inputs)
    errs = {k: rel_err(f32[k], ref[k]) for k in ref}
    meta = {"f32_torch_rel_err": json.dumps(errs), "computed_in": "float64",
            "made_by": "train/make_fixtures.py"}
    if "macro_codes" in ref:
        if not torch.equal(f32["macro_codes"], ref["macro_codes"]):
            raise SystemExit(f"{name}: float32 PyTorch picks other codes than float64; change the seed")
        margins = code_margins(load_model(out / "model.safetensors", dtype=torch.float64), inputs)
        if min(margins) < MIN_CODE_MARGIN:
            raise SystemExit(f"{name}: a chunk's two nearest codes are {min(margins):.1e} apart; change the seed")
        meta["min_code_margin"] = f"{min(margins):.3e}"
        meta["codes_used"] = str(len(set(ref["macro_codes"].tolist())))
    save_file(ref, str(out / "expected.safetensors"), metadata=meta)
    return {"dir": str(out), "inputs": {k: (str(v.dtype), list(v.shape)) for k, v in inputs.items()},
            "expected": {k: list(v.shape) for k, v in ref.items()}, "f32_rel_err": errs}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent.parent / "tests" / "fixtures"))
    ap.add_argument("--only", choices=sorted(FIXTURES) + sorted(DECODER_FIXTURES), action="append")
    args = ap.parse_args()
    torch.use_deterministic_algorithms(True)
    for name in args.only or [*FIXTURES, *DECODER_FIXTURES]:
        info = (make_decoder if name in DECODER_FIXTURES else make)(name, Path(args.out))
        print(json.dumps({name: info}))


if __name__ == "__main__":
    main()
