#!/usr/bin/env python3
"""Linear probe of the block pose (x, y, cos, sin of the angle) from a weight file's latents:
fitted on frames of the training episodes, R^2 on frames of the held-out episodes.

    python train/probe.py --weights weights/pusht/hilewm.safetensors --data /work/runs/data64
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hilewm_train.data import PushTData  # noqa: E402
from hilewm_train.export import load_model  # noqa: E402
from hilewm_train.probe import PoseProbe  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--weights", required=True)
    p.add_argument("--data", required=True, help="dataset with frames at the model's image size")
    p.add_argument("--heldout-episodes", type=int, default=200)
    p.add_argument("--fit", type=int, default=4000)
    p.add_argument("--test", type=int, default=2000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    model = load_model(a.weights, torch.float32)
    data = PushTData(a.data)
    if data.image_size != model.config.encoder.image_size:
        raise SystemExit(f"dataset frames are {data.image_size} px, the model wants {model.config.encoder.image_size}")
    train, held = data.split(a.heldout_episodes)
    r = PoseProbe(data, train, held, a.fit, a.test, a.seed)(model)
    print(json.dumps({"weights": a.weights, "fit_frames": a.fit, "test_frames": a.test, **r}))
    return r


if __name__ == "__main__":
    main()
