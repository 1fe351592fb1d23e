#!/usr/bin/env python3
"""How fast can an encoder architecture learn the block pose when told to? A diagnostic for
choosing the LeWM encoder: a fresh encoder + projector of a weight file's config (the weights
are not used) and a linear head regress the block's (x, y, cos, sin) from single frames; R^2 on
held-out frames every --every steps (BatchNorm in batch mode throughout, so no running
statistics are involved). JEPA is not told to look at the pose, so it learns it no faster.

    python train/supervised_pose.py --config-from /work/runs/lewm-p8/run/lewm.safetensors \
        --data /work/runs/data64 --steps 400 --lr 5e-4

`--save FILE` writes the model (the pose head aside) as a checkpoint that `train_lewm.py
--init-from FILE` starts from: does the JEPA objective keep a pose the encoder already has?
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hilewm_train.data import PushTData, block_pose  # noqa: E402
from hilewm_train.export import load_model  # noqa: E402
from hilewm_train.models import build  # noqa: E402
from hilewm_train.probe import sample_rows  # noqa: E402
from hilewm_train.training import atomic_torch_save  # noqa: E402


def downsample(frames: np.ndarray, k: int) -> np.ndarray:
    """Average k x k pixel blocks of uint8 [N,H,W,3] frames (a stand-in for frames rendered k
    times smaller, to try a lower resolution before collecting a dataset at it)."""
    if k == 1:
        return frames
    n, h, w, c = frames.shape
    blocks = frames.reshape(n, h // k, k, w // k, k, c).astype(np.float32).mean((2, 4))
    return np.rint(blocks).astype(np.uint8)


TARGETS = ("x", "y", "cos", "sin")
AGENT_TARGETS = ("agent_x", "agent_y")


def frames_and_targets(data, episodes, n, seed, k=1, agent=False):
    """Frames and the block's (x, y, cos, sin), then the agent's (x, y) with `agent`."""
    rows = sample_rows(data, episodes, n, seed)
    frames = downsample(np.stack([data.frames(ep, [r])[0] for ep, r in rows]), k)
    states = np.stack([data.states(ep)[r] for ep, r in rows])
    pose = block_pose(states)
    if agent:
        pose = np.hstack([pose, states[:, :2]])
    pos = [0, 1, 4, 5] if agent else [0, 1]
    pose[:, pos] = (pose[:, pos] - 256.0) / 100.0  # pixels of the 512 px world -> O(1)
    return torch.from_numpy(frames), torch.from_numpy(pose.astype(np.float32))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config-from", required=True, help="weight file whose model config is used")
    p.add_argument("--data", required=True)
    p.add_argument("--image-size", type=int, help="override the config's encoder image size")
    p.add_argument("--patch", type=int, help="override the config's encoder patch size")
    p.add_argument("--downsample", type=int, default=1,
                   help="average k x k pixel blocks of the dataset's frames (try a k times lower resolution)")
    p.add_argument("--heldout-episodes", type=int, default=200)
    p.add_argument("--fit", type=int, default=20000, help="training frames drawn")
    p.add_argument("--test", type=int, default=1000)
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--lr", type=float, default=5e-4)
    p.add_argument("--every", type=int, default=100)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--agent", action="store_true",
                   help="regress the agent's (x, y) too: a JEPA start needs every factor of the dynamics")
    p.add_argument("--save", help="write the trained model here (a checkpoint for train_lewm.py --init-from)")
    a = p.parse_args(argv)
    if min(a.steps, a.batch, a.every, a.fit, a.test, a.downsample) < 1:
        p.error("steps, batch, every, fit, test and downsample must be >= 1")
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    cfg = load_model(a.config_from, torch.float32).config
    enc = dataclasses.replace(cfg.encoder, image_size=a.image_size or cfg.encoder.image_size,
                              patch_size=a.patch or cfg.encoder.patch_size)
    if enc.image_size % enc.patch_size:
        p.error(f"image size {enc.image_size} is not a multiple of patch {enc.patch_size}")
    model = build(dataclasses.replace(cfg, encoder=enc))
    data = PushTData(a.data)
    if data.image_size % a.downsample:
        raise SystemExit(f"--downsample {a.downsample} does not divide the dataset's {data.image_size} px frames")
    if data.image_size // a.downsample != model.config.encoder.image_size:
        raise SystemExit(f"dataset frames are {data.image_size} px (/{a.downsample}), "
                         f"the config wants {model.config.encoder.image_size}")
    train, held = data.split(a.heldout_episodes)
    xf, yf = frames_and_targets(data, train, a.fit, a.seed, a.downsample, a.agent)
    xt, yt = frames_and_targets(data, held, a.test, a.seed + 1, a.downsample, a.agent)
    names = TARGETS + (AGENT_TARGETS if a.agent else ())
    head = torch.nn.Linear(model.config.latent_dim, len(names))
    params = [*model.encoder.parameters(), *model.projector.parameters(), *head.parameters()]
    opt = torch.optim.AdamW(params, lr=a.lr, weight_decay=1e-3)
    gen = torch.Generator().manual_seed(a.seed)
    t0 = time.time()
    for step in range(1, a.steps + 1):
        idx = torch.randint(0, len(xf), (a.batch,), generator=gen)
        loss = ((head(model.encode_pixels(xf[idx])) - yf[idx]) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % a.every == 0:
            with torch.no_grad():
                pred = head(model.encode_pixels(xt))
            r2 = 1 - ((pred - yt) ** 2).sum(0) / ((yt - yt.mean(0)) ** 2).sum(0)
            print(f"step {step} ({time.time() - t0:.0f} s): loss {loss.item():.3f}, held-out R^2 "
                  + ", ".join(f"{k} {v:.3f}" for k, v in zip(names, r2.tolist())), flush=True)
    if a.save:
        atomic_torch_save({"model": model.state_dict(), "supervised_pose": vars(a)}, Path(a.save))


if __name__ == "__main__":
    main()
