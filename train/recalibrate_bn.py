#!/usr/bin/env python3
"""Recompute a LeWM file's BatchNorm running statistics from its final weights on training
clips (see hilewm_train.training.recalibrate_bn), and write the file again.

    python train/recalibrate_bn.py --src RUN/lewm.safetensors --data DATA --out RUN/lewm-bn.safetensors
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hilewm_train.data import ClipSampler, PushTData  # noqa: E402
from hilewm_train.export import load_model, save_model  # noqa: E402
from hilewm_train.training import atomic_export, recalibrate_lewm  # noqa: E402


def recal_batches(data, episodes, cfg, n_batches: int, batch: int, seed: int):
    from train_lewm import to_inputs
    st = cfg.action_stats
    s = ClipSampler(data, episodes, 4, cfg.frameskip, st.mean, st.std)
    rng = np.random.default_rng(seed)
    return [to_inputs(s.batch(rng.integers(0, len(s), batch)), "cpu") for _ in range(n_batches)]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--src", required=True)
    p.add_argument("--data", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--heldout-episodes", type=int, default=200)
    p.add_argument("--batches", type=int, default=32)
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--threads", type=int, default=2)
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    model = load_model(a.src, torch.float32)
    if model.config.layout != "lewm":
        raise SystemExit(f"{a.src}: expected a LeWM file")
    data = PushTData(a.data)
    train, _ = data.split(a.heldout_episodes)
    recalibrate_lewm(model, recal_batches(data, train, model.config, a.batches, a.batch, a.seed))
    from safetensors import safe_open
    with safe_open(a.src, framework="pt") as f:
        meta = {k: v for k, v in (f.metadata() or {}).items() if k != "config"}
    meta["bn_recalibrated"] = json.dumps({"batches": a.batches, "batch": a.batch, "seed": a.seed})
    atomic_export(lambda t: save_model(model, t, "f32", extra_metadata=meta), Path(a.out))
    print(f"{a.out}: BatchNorm statistics recomputed over {a.batches * a.batch} training clips")


if __name__ == "__main__":
    main()
