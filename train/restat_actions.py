#!/usr/bin/env python3
"""Give a model the action statistics of another dataset without changing what it computes.

The planner samples actions in the model's z-scored action space (its `action_stats`), so a
model that continues training on data of another action scale (a slower expert, exploration
segments) should carry that data's statistics. The first layer that sees z-scored actions is
affine (the action encoder's 1x1 convolution; for a Hi-LeWM also the macro encoder's input
projection), so the change is exact: x_old = x_new * s_new / s_old + (m_new - m_old) / s_old
folds into its weights and bias, and the model gives the same outputs for the same raw actions.

    python train/restat_actions.py --src weights/pusht/lewm.safetensors --data DATA --out new.safetensors
    python train/restat_actions.py --src high/hilewm.safetensors --low-level NEW_LEWM --out hilewm.safetensors

With --data the statistics come from its training split (every episode but the last
--heldout-episodes, as the training scripts split it). With --low-level (a Hi-LeWM source) they
are that LeWM's, and its low level (action encoder, predictor, pred_proj) replaces the source's:
the high level never reads the low predictor, so a high level trained beside one LeWM serves
another with the same encoder. The output is f32 (a starting point for training or for
ship_weights.py).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hilewm_train.config import ActionStats  # noqa: E402
from hilewm_train.data import PushTData, action_stats  # noqa: E402
from hilewm_train.export import load_model, save_model  # noqa: E402
from hilewm_train.models import HiJEPA, LeWM, encoder_difference  # noqa: E402
from hilewm_train.training import atomic_export  # noqa: E402


def _fold(weight, bias, dims, old, mean, std) -> None:
    """weight [out, in] (a view), bias [out]: inputs z-scored by (mean, std) instead of `old`."""
    s_old = torch.tensor(old.std, dtype=torch.float64)[dims]
    m_old = torch.tensor(old.mean, dtype=torch.float64)[dims]
    s_new = torch.tensor(std, dtype=torch.float64)[dims]
    m_new = torch.tensor(mean, dtype=torch.float64)[dims]
    w = weight.double()
    bias.copy_((bias.double() + w @ ((m_new - m_old) / s_old)).to(bias.dtype))
    weight.copy_((w * (s_new / s_old)).to(weight.dtype))


@torch.no_grad()
def restat(model, mean, std) -> None:
    """Re-express every layer that reads z-scored actions for actions z-scored by (mean, std)."""
    old = model.config.action_stats
    if old is None:
        raise SystemExit("the model has no action statistics to replace")
    a = len(old.mean)
    if len(mean) != a or len(std) != a or min(std) <= 0:
        raise SystemExit(f"new statistics must have {a} entries with std > 0, got mean {mean} std {std}")
    conv = model.action_encoder.patch_embed
    layers = [(conv.weight[:, :, 0], conv.bias)]
    if isinstance(model, HiJEPA):
        proj = model.latent_action_encoder.input_proj
        layers.append((proj.weight, proj.bias))
    for weight, bias in layers:
        channels = weight.shape[1]
        if channels % a:
            raise SystemExit(f"an action input of {channels} channels is not a multiple of the action dim {a}")
        # Channel j of an action block is action dimension j % a (blocks are step-major).
        _fold(weight, bias, torch.arange(channels) % a, old, mean, std)
    model.config.action_stats = ActionStats(mean=list(mean), std=list(std))


@torch.no_grad()
def graft_low_level(model: HiJEPA, lewm: LeWM) -> None:
    """The LeWM's low level in place of the Hi-LeWM's (same encoder and statistics required)."""
    if model.config.lewm_only().to_json() != lewm.config.to_json():
        raise SystemExit("--low-level: its config (encoder, predictor, action statistics) differs from the source's low level")
    differs = encoder_difference(lewm, model)
    if differs:
        raise SystemExit(f"--low-level: another encoder than the source's ({differs} differs)")
    for mine, theirs in (("action_encoder", "action_encoder"), ("low_predictor", "predictor"), ("low_pred_proj", "pred_proj")):
        getattr(model, mine).load_state_dict(getattr(lewm, theirs).state_dict())


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--src", required=True, help="a LeWM or Hi-LeWM .safetensors")
    p.add_argument("--data", help="dataset file or shard folder whose statistics to take")
    p.add_argument("--heldout-episodes", type=int, default=200)
    p.add_argument("--low-level", help="a LeWM whose statistics and low level a Hi-LeWM source takes")
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    if (a.data is None) == (a.low_level is None):
        raise SystemExit("give one of --data and --low-level")
    model = load_model(a.src, torch.float32)
    if not isinstance(model, (LeWM, HiJEPA)):
        raise SystemExit(f"{a.src} is not a LeWM or Hi-LeWM file")
    before = model.config.action_stats
    if a.low_level:
        lewm = load_model(a.low_level, torch.float32)
        if not isinstance(model, HiJEPA) or not isinstance(lewm, LeWM):
            raise SystemExit("--low-level needs a Hi-LeWM --src and a LeWM --low-level")
        mean, std = lewm.config.action_stats.mean, lewm.config.action_stats.std
        restat(model, mean, std)
        graft_low_level(model, lewm)
    else:
        data = PushTData(a.data, pixels=False)
        train_eps, _ = data.split(a.heldout_episodes)
        mean, std = action_stats(data, train_eps)
        restat(model, mean, std)
    atomic_export(lambda path: save_model(model, path, "f32"), Path(a.out))
    print(f"action stats mean {before.mean} std {before.std} -> mean {mean} std {std}: {a.out}")


if __name__ == "__main__":
    main()
