#!/usr/bin/env python3
"""Stage 1 of the shipped PushT recipe: a state-grounded encoder.

The encoder + projector of a LeWM config and a linear head regress the state seen in one frame
(block x, y, cos, sin of its angle; agent x, y) from the latent. This departs from the paper's
pixels-only recipe on purpose: on these CPUs the JEPA objective alone never put the block's angle
into the latent (weights/pusht/README.md), and planning to a goal pose needs it. The predictor is
trained afterwards on the frozen latents (train_predictor.py).

    python train/train_encoder.py --data DATA --run RUN --steps 4000
    python train/train_encoder.py --run RUN --resume          # continue
    python train/train_encoder.py --data DATA --run RUN --init-from LEWM.safetensors --lr 2e-4
                                        # refine a trained encoder (its config, its weights)
Outputs in RUN: ckpt.pt (atomic, every --ckpt-every steps), log.jsonl (loss, held-out probe R^2),
encoder.pt (at the end: the model with BatchNorm statistics recalibrated, what stage 2 loads).
"""
from __future__ import annotations

import argparse
import contextlib
import copy
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hilewm_train.config import (ActionStats, CnnConfig, EmbedderConfig, ModelConfig,  # noqa: E402
                                 PredictorConfig, ProjConfig, VitConfig)
from hilewm_train.data import PushTData, action_stats, block_pose  # noqa: E402
from hilewm_train.export import load_lewm  # noqa: E402
from hilewm_train.models import LeWM  # noqa: E402
from hilewm_train.probe import PoseProbe, encode, ridge_fit  # noqa: E402
from hilewm_train.training import (JsonlLog, add_run_args, atomic_torch_save, recalibrate_bn,  # noqa: E402
                                   resume_args, restore_schedule, select_device, warmup_cosine)

STATE_NAMES = ("block_x", "block_y", "cos", "sin", "agent_x", "agent_y")


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", help="dataset file or shard folder (hilewm collect --image-size)")
    p.add_argument("--run", required=True, help="run folder (checkpoints, logs, encoder.pt)")
    p.add_argument("--resume", action="store_true", help="continue from RUN/ckpt.pt with its saved arguments")
    p.add_argument("--heldout-episodes", type=int, default=200, help="the last N episode ids are held out")
    p.add_argument("--steps", type=int, default=4000)
    p.add_argument("--batch", type=int, default=128, help="frames per step")
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--wd", type=float, default=1e-3)
    p.add_argument("--warmup", type=float, default=0.02)
    p.add_argument("--clip", type=float, default=1.0)
    p.add_argument("--bf16", action="store_true", help="bf16 autocast (CPU AMX / CUDA); master weights stay f32")
    p.add_argument("--encoder", choices=["cnn", "vit"], default="cnn")
    p.add_argument("--channels", default="32,64,128,128", help="cnn: output channels per stride-2 conv")
    p.add_argument("--kernels", default="5,3,3,3", help="cnn: kernel size per conv")
    p.add_argument("--patch", type=int, default=8, help="vit: patch size")
    p.add_argument("--enc-layers", type=int, default=4, help="vit: layers")
    p.add_argument("--enc-width", type=int, default=192, help="encoder output width (cnn fc / vit hidden)")
    p.add_argument("--proj-hidden", type=int, default=2048)
    p.add_argument("--pred-depth", type=int, default=6, help="the predictor stage 2 trains (published: 6)")
    p.add_argument("--pred-mlp", type=int, default=2048)
    p.add_argument("--init-from", help="a LeWM .safetensors whose encoder and projector (and config: the model "
                                       "flags above are then ignored) are refined; the state head starts at "
                                       "the least-squares fit of their latents")
    p.add_argument("--pos-unit", type=float, default=100.0,
                   help="px per unit of the position targets (the success test's 20 weighs positions as planning needs)")
    p.add_argument("--angle-unit", type=float, default=1.0,
                   help="unit of the angle's cos / sin targets (the success test's 0.349 = pi / 9)")
    add_run_args(p)
    p.add_argument("--probe-fit", type=int, default=2000)
    p.add_argument("--probe-test", type=int, default=1000)
    p.add_argument("--bn-recal-batches", type=int, default=16)
    return p


def ints(s: str) -> list:
    try:
        v = [int(x) for x in s.split(",")]
    except ValueError:
        raise SystemExit(f"'{s}' is not a comma-separated list of integers") from None
    return v


def make_config(a, image_size: int, stats) -> ModelConfig:
    w = a.enc_width
    if a.encoder == "cnn":
        enc = CnnConfig(image_size, ints(a.channels), ints(a.kernels), w)
    else:
        enc = VitConfig(image_size, a.patch, w, a.enc_layers, 3, 4 * w)
    c = ModelConfig(
        layout="lewm",
        encoder=enc,
        projector=ProjConfig(w, a.proj_hidden, 192),
        action_encoder=EmbedderConfig(10, 10, 192, 4),
        predictor=PredictorConfig(3, 192, a.pred_depth, 16, 64, a.pred_mlp, dropout=0.1),
        pred_proj=ProjConfig(192, a.proj_hidden, 192),
        history=3, frameskip=5, action_dim=2,
        action_stats=ActionStats(list(stats[0]), list(stats[1])),
    )
    try:
        c.validate()
    except ValueError as e:
        raise SystemExit(f"encoder flags do not make a valid model: {e}") from None
    return c


def state_targets(states: np.ndarray, pos_unit: float = 100.0, angle_unit: float = 1.0) -> np.ndarray:
    """state rows [..., 7] -> the regression targets [..., 6]: positions as (p - 256) / pos_unit,
    the angle's cos and sin over angle_unit. The default units make every target O(1); the
    success test's (20 px, pi / 9 ~ 0.349) weigh each target by what planning must resolve."""
    t = np.concatenate([block_pose(states), states[..., :2]], axis=-1).astype(np.float32)
    t[..., [0, 1, 4, 5]] = (t[..., [0, 1, 4, 5]] - 256.0) / pos_unit
    t[..., [2, 3]] /= angle_unit
    return t


class FrameSampler:
    """Uniform single frames of the given episodes (every row is a frame)."""

    def __init__(self, data: PushTData, episodes):
        self.data = data
        self.file = np.concatenate([np.full(e.length, e.file) for e in episodes])
        self.row = np.concatenate([e.offset + np.arange(e.length) for e in episodes])

    def __len__(self):
        return len(self.row)

    def batch(self, idx):
        idx = np.asarray(idx)
        c0 = self.data.cols[0]
        frames = np.empty((len(idx), *c0["pixels"].shape[1:]), np.uint8)
        states = np.empty((len(idx), c0["state"].shape[1]), c0["state"].dtype)
        for f in np.unique(self.file[idx]):
            sel = self.file[idx] == f
            rows = np.sort(self.row[idx][sel])  # memory-mapped reads in file order
            order = np.argsort(np.argsort(self.row[idx][sel]))
            frames[sel] = self.data.cols[f]["pixels"][rows][order]
            states[sel] = self.data.cols[f]["state"][rows][order]
        return frames, states


def load_init(path: str, image_size: int) -> LeWM:
    """The LeWM of --init-from, checked against the data's frames."""
    model = load_lewm(path, "--init-from")
    if model.config.encoder.image_size != image_size:
        raise SystemExit(f"--init-from: {path} encodes {model.config.encoder.image_size} px frames, the data has {image_size} px")
    return model


@torch.no_grad()
def fit_head(head, model, sampler: FrameSampler, seed: int, pos_unit: float, angle_unit: float, n: int = 4096) -> None:
    """Sets the linear state head to the ridge fit (as the probe's) of the model's latents (eval
    mode) on n training frames, so refining starts from the encoder's own reading of the state."""
    frames, states = sampler.batch(np.random.default_rng(seed + 777).integers(0, len(sampler), n))
    w, b = ridge_fit(encode(model, frames), state_targets(states, pos_unit, angle_unit).astype(np.float64))
    head.weight.copy_(torch.from_numpy(w.T).float())
    head.bias.copy_(torch.from_numpy(b).float())


def step_seed(seed: int, step: int) -> int:
    return (seed * 1_000_003 + step * 7919 + 17) % (2**63)


def main(argv=None):
    a = parser().parse_args(argv)
    run = Path(a.run)
    ckpt_path = run / "ckpt.pt"
    a, state = resume_args(a, parser, run, ckpt_path)
    if not a.data:
        raise SystemExit("--data is required")
    if min(a.steps, a.batch) < 1:
        raise SystemExit("--steps and --batch must be >= 1")
    if not (a.pos_unit > 0 and a.angle_unit > 0):
        raise SystemExit(f"--pos-unit and --angle-unit must be > 0, got {a.pos_unit} and {a.angle_unit}")
    device = select_device(a.device, a.threads)
    run.mkdir(parents=True, exist_ok=True)
    (run / "args.json").write_text(json.dumps(vars(a), indent=1))

    data = PushTData(a.data)
    train_eps, held_eps = data.split(a.heldout_episodes)
    sampler = FrameSampler(data, train_eps)
    probe = PoseProbe(data, train_eps, held_eps, a.probe_fit, a.probe_test, seed=a.seed)

    torch.manual_seed(a.seed)
    if a.init_from:
        model = load_init(a.init_from, data.image_size)
        cfg = model.config
    else:
        cfg = make_config(a, data.image_size, action_stats(data, train_eps))
        model = LeWM(cfg)
    model = model.to(device)
    head = torch.nn.Linear(cfg.latent_dim, len(STATE_NAMES)).to(device)
    if a.init_from and state is None:
        fit_head(head, model, sampler, a.seed, a.pos_unit, a.angle_unit)
    params = [*model.encoder.parameters(), *model.projector.parameters(), *head.parameters()]
    opt = torch.optim.AdamW(params, lr=a.lr, weight_decay=a.wd)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, warmup_cosine(a.steps, a.warmup))
    step, wall = 0, 0.0
    log = JsonlLog(run / "log.jsonl")
    if state is not None:
        model.load_state_dict(state["model"])
        head.load_state_dict(state["head"])
        step, wall = restore_schedule(state, opt, sched, run, log)
    else:
        log.write(step=0, event="start", train_episodes=len(train_eps), heldout_episodes=len(held_eps),
                  train_frames=len(sampler), config=cfg.to_json(), init_from=a.init_from)
        if a.init_from:
            log.write(step=0, event="eval", wall_s=0.0, **probe(model, device))
    model.train()

    def deployed():
        """The model as stage 2 sees it: BatchNorm statistics recomputed from the current weights."""
        m = copy.deepcopy(model)
        rng = np.random.default_rng(a.seed + 555)
        px = [torch.from_numpy(sampler.batch(rng.integers(0, len(sampler), 64))[0]).to(device)
              for _ in range(a.bn_recal_batches)]
        recalibrate_bn(m, [(m.projector, lambda: [m.encode_pixels(x) for x in px])])
        return m

    autocast = ((lambda: torch.autocast(device.type, dtype=torch.bfloat16)) if a.bf16 else contextlib.nullcontext)
    stop = a.steps if a.max_steps_now is None else min(a.steps, a.max_steps_now)
    acc, n_acc, t_last = 0.0, 0, time.time()
    while step < stop:
        t0 = time.time()
        rng = np.random.default_rng(step_seed(a.seed, step))
        frames, states = sampler.batch(rng.integers(0, len(sampler), a.batch))
        target = torch.from_numpy(state_targets(states, a.pos_unit, a.angle_unit)).to(device)
        with autocast():
            out = head(model.encode_pixels(torch.from_numpy(frames).to(device)))
        loss = ((out.float() - target) ** 2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, a.clip)
        opt.step()
        sched.step()
        step += 1
        wall += time.time() - t0
        acc, n_acc = acc + loss.item(), n_acc + 1
        if step % a.log_every == 0 or step == stop:
            log.write(step=step, loss=acc / n_acc, lr=sched.get_last_lr()[0], wall_s=round(wall, 1),
                      s_per_step=round((time.time() - t_last) / n_acc, 3))
            acc, n_acc, t_last = 0.0, 0, time.time()
        if step % a.eval_every == 0 or step == stop:
            log.write(step=step, event="eval", wall_s=round(wall, 1), **probe(deployed(), device))
            t_last = time.time()
        if step % a.ckpt_every == 0 or step == stop:
            atomic_torch_save({"model": model.state_dict(), "head": head.state_dict(), "opt": opt.state_dict(),
                               "sched": sched.state_dict(), "step": step, "args": vars(a), "wall_s": wall,
                               "config": cfg.to_json()}, ckpt_path)
    if step >= a.steps:
        atomic_torch_save({"model": deployed().state_dict(), "config": cfg.to_json(), "step": step,
                           "wall_s": wall, "stage": "train_encoder"}, run / "encoder.pt")
        log.write(step=step, event="done", wall_s=round(wall, 1))


if __name__ == "__main__":
    main()
