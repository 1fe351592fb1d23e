"""The `hilewm forward` contract in PyTorch: named input tensors -> named output tensors.

Inputs (f32 unless said): `pixels` u8 [B,H,W,3] -> `emb` [B,D];
`context` [E,D] + `actions` [E,N,h,A] -> `low_final` [E,N,D], with `goal` [E,D] also `low_cost` [E,N];
`context` + `macros` [E,N,h,d_l] -> `high_subgoals` [E,N,h,D], with `goal` also `high_cost` [E,N];
`chunks` [B,L,A] + `chunk_lens` i64 [B] -> `macro_latents` [B,d_l] (+ for a VQ encoder
`macro_codes` i64 [B], the chosen codes, whose rows `macro_latents` then are).
"""
from __future__ import annotations

import torch

from .models import HiJEPA, terminal_cost


@torch.no_grad()
def forward_all(model, inputs: dict, dtype=None) -> dict:
    """Computes every output the inputs allow, in the model's dtype (or `dtype`); returns f32."""
    model.eval()
    dtype = dtype or next(model.parameters()).dtype
    model = model.to(dtype)

    def f(name):
        return inputs[name].to(dtype)

    out = {}
    if "pixels" in inputs:
        out["emb"] = model.encode_pixels(inputs["pixels"])
    if "context" in inputs and "actions" in inputs:
        final = model.low_rollout(f("context"), f("actions"))
        out["low_final"] = final
        if "goal" in inputs:
            out["low_cost"] = terminal_cost(final, f("goal"))
    if isinstance(model, HiJEPA):
        if "context" in inputs and "macros" in inputs:
            sub = model.high_rollout(f("context"), f("macros"))
            out["high_subgoals"] = sub
            if "goal" in inputs:
                out["high_cost"] = terminal_cost(sub[:, :, -1], f("goal"))
        if "chunks" in inputs and "chunk_lens" in inputs:
            enc = model.encode_macros_vq(f("chunks"), inputs["chunk_lens"])
            out["macro_latents"] = enc["macros"]
            if "codes" in enc:
                out["macro_codes"] = enc["codes"]
    return {k: (v if k == "macro_codes" else v.to(torch.float32)).contiguous() for k, v in out.items()}


def rel_err(a: torch.Tensor, ref: torch.Tensor) -> float:
    """max |a - ref| / max |ref| (the norm-relative error the tests state tolerances in)."""
    a, ref = a.double(), ref.double()
    scale = ref.abs().max().item()
    return (a - ref).abs().max().item() / (scale if scale > 0 else 1.0)


def random_inputs(config, seed: int, pixels_b=3, e=2, n=3, h_low=5, h_high=3,
                  chunk_lens=(1, 11, 4, 9, 6), chunk_len=None) -> dict:
    """Seeded inputs for every output of a config (high-level ones only for Hi-LeWM)."""
    g = torch.Generator().manual_seed(seed)
    d = config.latent_dim
    a = config.block_dim
    s = config.encoder.image_size
    inp = {
        "pixels": torch.randint(0, 256, (pixels_b, s, s, 3), generator=g, dtype=torch.uint8),
        "context": torch.randn(e, d, generator=g),
        "goal": torch.randn(e, d, generator=g),
        "actions": torch.randn(e, n, h_low, a, generator=g),
    }
    if config.high is not None:
        dl = config.high.macro_encoder.latent_dim
        length = chunk_len or max(chunk_lens)
        inp["macros"] = torch.randn(e, n, h_high, dl, generator=g)
        # Padded positions hold noise, not zeros: the key padding mask must hide them.
        inp["chunks"] = torch.randn(len(chunk_lens), length, a, generator=g)
        inp["chunk_lens"] = torch.tensor(chunk_lens, dtype=torch.int64)
    return inp
