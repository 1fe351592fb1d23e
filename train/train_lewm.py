#!/usr/bin/env python3
"""Train LeWM end to end from pixels on a `hilewm collect` dataset (docs/training.md section 1).

4-frame clips at frameskip 5, teacher-forced next-latent MSE + 0.09 SIGReg, AdamW (lr 5e-5,
wd 1e-3), grad clip 1.0, 1 % linear warmup then cosine, predictor dropout 0.1, BatchNorm in
train mode. The low-level predictor keeps the published size; the encoder is set by flags.

    python train/train_lewm.py --data /work/runs/data64 --run /work/runs/lewm --steps 600
    python train/train_lewm.py --run /work/runs/lewm --resume          # continue
Outputs in --run: ckpt.pt (atomic, every --ckpt-every steps), log.jsonl (train losses, held-out
prediction error, pose-probe R^2), lewm.safetensors (export, every --export-every steps and at
the end), args.json.
"""
from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hilewm_train.config import (ActionStats, EmbedderConfig, ModelConfig, PredictorConfig,  # noqa: E402
                                 ProjConfig, VitConfig)
from hilewm_train.data import ClipSampler, PushTData, action_stats  # noqa: E402
from hilewm_train.export import save_model  # noqa: E402
from hilewm_train.losses import lewm_loss, sigreg  # noqa: E402
from hilewm_train.models import LeWM  # noqa: E402
from hilewm_train.modules import preprocess_pixels  # noqa: E402
from hilewm_train.probe import PoseProbe  # noqa: E402
from hilewm_train.training import (JsonlLog, add_run_args, resume_args, atomic_export, atomic_torch_save, finish_run,  # noqa: E402
                                   recalibrate_lewm, restore_schedule, select_device, warmup_cosine)

FRAMES = 4


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", help="dataset file or shard folder (hilewm collect --image-size)")
    p.add_argument("--run", required=True, help="run folder (checkpoints, logs, exports)")
    p.add_argument("--resume", action="store_true", help="continue from RUN/ckpt.pt with its saved arguments")
    p.add_argument("--init-from", help="start this new run from the model weights of another run's ckpt.pt "
                                       "(fresh optimizer and schedule: to go on with a changed recipe)")
    p.add_argument("--heldout-episodes", type=int, default=200, help="the last N episode ids are held out")
    p.add_argument("--steps", type=int, default=1000, help="optimizer steps (the cosine schedule ends here)")
    p.add_argument("--batch", type=int, default=128)
    p.add_argument("--lr", type=float, default=5e-5)
    p.add_argument("--wd", type=float, default=1e-3)
    p.add_argument("--warmup", type=float, default=0.01, help="warmup fraction of the steps")
    p.add_argument("--clip", type=float, default=1.0)
    p.add_argument("--sigreg-lambda", type=float, default=0.09)
    p.add_argument("--patch", type=int, default=8)
    p.add_argument("--enc-layers", type=int, default=4)
    p.add_argument("--enc-width", type=int, default=192)
    p.add_argument("--enc-heads", type=int, default=3)
    p.add_argument("--enc-mlp", type=int, default=768)
    p.add_argument("--pred-depth", type=int, default=6)
    p.add_argument("--pred-heads", type=int, default=16)
    p.add_argument("--pred-dim-head", type=int, default=64)
    p.add_argument("--pred-mlp", type=int, default=2048)
    p.add_argument("--proj-hidden", type=int, default=2048)
    p.add_argument("--dropout", type=float, default=0.1)
    add_run_args(p)
    p.add_argument("--probe-fit", type=int, default=2000)
    p.add_argument("--probe-test", type=int, default=1000)
    p.add_argument("--bn-recal-batches", type=int, default=16,
                   help="evaluate and export a copy whose BatchNorm statistics are recomputed from the current "
                        "weights over this many training batches (0: the running averages as trained)")
    p.add_argument("--bn-recal-batch", type=int, default=64)
    return p


def make_config(a, image_size: int, stats) -> ModelConfig:
    w = a.enc_width
    return ModelConfig(
        layout="lewm",
        encoder=VitConfig(image_size, a.patch, w, a.enc_layers, a.enc_heads, a.enc_mlp),
        projector=ProjConfig(w, a.proj_hidden, 192),
        action_encoder=EmbedderConfig(10, 10, 192, 4),
        predictor=PredictorConfig(3, 192, a.pred_depth, a.pred_heads, a.pred_dim_head, a.pred_mlp, dropout=a.dropout),
        pred_proj=ProjConfig(192, a.proj_hidden, 192),
        history=3, frameskip=5, action_dim=2,
        action_stats=ActionStats(list(stats[0]), list(stats[1])),
    )


def step_seed(seed: int, step: int) -> int:
    return (seed * 1_000_003 + step * 7919 + 17) % (2**63)


def to_inputs(batch, device):
    b, f = batch["frames"].shape[:2]
    # uint8 crosses to the device (a quarter of the float32 bytes) and is normalized there
    px = torch.from_numpy(batch["frames"].reshape(b * f, *batch["frames"].shape[2:])).to(device)
    frames = preprocess_pixels(px).view(b, f, 3, px.shape[1], px.shape[2])
    return frames, torch.from_numpy(batch["actions"]).to(device)


@torch.no_grad()
def heldout_error(model, sampler, idx, device, lam, batch=128) -> dict:
    """Eval-mode (BatchNorm running stats, no dropout) prediction error on fixed held-out clips,
    beside the error of predicting 'no change' (z_{t+1} = z_t)."""
    model.eval()
    tot = {"pred": 0.0, "sigreg": 0.0, "copy": 0.0}
    g = torch.Generator(device=device).manual_seed(1234)
    for i in range(0, len(idx), batch):
        frames, actions = to_inputs(sampler.batch(idx[i:i + batch]), device)
        b, t = frames.shape[:2]
        emb = model.encode_normalized(frames.flatten(0, 1)).view(b, t, -1)
        pred = model.predict(emb[:, :-1], model.action_encoder(actions)[:, :-1])
        n = len(idx[i:i + batch]) / len(idx)
        tot["pred"] += torch.mean((pred - emb[:, 1:]) ** 2).item() * n
        tot["sigreg"] += sigreg(emb.transpose(0, 1), g).item() * n
        tot["copy"] += torch.mean((emb[:, :-1] - emb[:, 1:]) ** 2).item() * n
    model.train()
    return {"val_pred": tot["pred"], "val_sigreg": tot["sigreg"], "val_copy": tot["copy"],
            "val_pred_over_copy": tot["pred"] / max(tot["copy"], 1e-12)}


def init_model(model, path) -> None:
    """Load another run's model weights (its ckpt.pt, or a run folder holding one)."""
    path = Path(path)
    if path.is_dir():
        path = path / "ckpt.pt"
    if not path.is_file():
        raise SystemExit(f"--init-from: {path} does not exist")
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001 - any unreadable file is the same user error
        raise SystemExit(f"--init-from: {path} is not a readable checkpoint: {e}") from None
    if not isinstance(state, dict) or "model" not in state:
        raise SystemExit(f"--init-from: {path} is not a train_lewm.py checkpoint (no 'model' entry)")
    try:
        model.load_state_dict(state["model"])
    except RuntimeError as e:
        raise SystemExit(f"--init-from: {path} does not fit this run's model configuration: {e}") from None


def main(argv=None):
    a = parser().parse_args(argv)
    run = Path(a.run)
    ckpt_path = run / "ckpt.pt"
    a, state = resume_args(a, parser, run, ckpt_path)
    if not a.data:
        raise SystemExit("--data is required")
    device = select_device(a.device, a.threads)
    run.mkdir(parents=True, exist_ok=True)
    (run / "args.json").write_text(json.dumps(vars(a), indent=1))

    data = PushTData(a.data)
    train_eps, held_eps = data.split(a.heldout_episodes)
    stats = action_stats(data, train_eps)
    cfg = make_config(a, data.image_size, stats)
    train_s = ClipSampler(data, train_eps, FRAMES, cfg.frameskip, *stats)
    held_s = ClipSampler(data, held_eps, FRAMES, cfg.frameskip, *stats)
    eval_idx = np.sort(np.random.default_rng(a.seed + 99).choice(len(held_s), min(a.eval_clips, len(held_s)), replace=False))
    probe = PoseProbe(data, train_eps, held_eps, a.probe_fit, a.probe_test, seed=a.seed)

    torch.manual_seed(a.seed)
    model = LeWM(cfg).to(device)
    model.train()
    opt = torch.optim.AdamW(model.parameters(), lr=a.lr, weight_decay=a.wd)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, warmup_cosine(a.steps, a.warmup))
    step = 0
    log = JsonlLog(run / "log.jsonl")
    if state is not None:
        model.load_state_dict(state["model"])
        step, _ = restore_schedule(state, opt, sched, run, log, steps=a.steps, rescheduled=a.reschedule_steps is not None)
    else:
        if a.init_from:
            init_model(model, a.init_from)
        n_params = sum(p.numel() for p in model.parameters())
        log.write(step=0, event="start", params=n_params, init_from=a.init_from, train_episodes=len(train_eps),
                  heldout_episodes=len(held_eps), train_clips=len(train_s), heldout_clips=len(held_s),
                  action_mean=stats[0], action_std=stats[1], config=cfg.to_json())
    wall = state["wall_s"] if state is not None else 0.0

    def save_ckpt():
        atomic_torch_save({"model": model.state_dict(), "opt": opt.state_dict(), "sched": sched.state_dict(),
                           "step": step, "args": vars(a), "wall_s": wall, "config": cfg.to_json()}, ckpt_path)

    recal_rng_seed = a.seed + 555
    n_recal = getattr(a, "bn_recal_batches", 0)

    def deployed():
        """The model as exported: a copy with recalibrated BatchNorm statistics (or the model)."""
        if not n_recal:
            return model
        m = copy.deepcopy(model)
        rng = np.random.default_rng(recal_rng_seed)
        batches = [to_inputs(train_s.batch(rng.integers(0, len(train_s), a.bn_recal_batch)), device)
                   for _ in range(n_recal)]
        recalibrate_lewm(m, batches)
        return m

    def export(path, m):
        atomic_export(lambda p: save_model(m, p, a.export_dtype, extra_metadata={
            "hilewm_train": json.dumps({"step": step, "steps": a.steps, "wall_s": round(wall, 1),
                                        "bn_recalibrated_batches": n_recal * a.bn_recal_batch if n_recal else 0})}), path)

    stop = a.steps if a.max_steps_now is None else min(a.steps, a.max_steps_now)
    t_last = time.time()
    acc = {"loss": 0.0, "pred": 0.0, "sigreg": 0.0, "n": 0}
    while step < stop:
        t0 = time.time()
        rng = np.random.default_rng(step_seed(a.seed, step))
        batch = train_s.batch(rng.integers(0, len(train_s), a.batch))
        torch.manual_seed(step_seed(a.seed, step))
        g = torch.Generator(device=device).manual_seed(step_seed(a.seed, step) + 1)
        frames, actions = to_inputs(batch, device)
        out = lewm_loss(model, frames, actions, a.sigreg_lambda, g)
        opt.zero_grad(set_to_none=True)
        out["loss"].backward()
        gnorm = torch.nn.utils.clip_grad_norm_(model.parameters(), a.clip)
        opt.step()
        sched.step()
        step += 1
        wall += time.time() - t0
        for k in ("loss", "pred", "sigreg"):
            acc[k] += out[k].item()
        acc["n"] += 1
        if step % a.log_every == 0 or step == stop:
            n = acc["n"]
            log.write(step=step, loss=acc["loss"] / n, pred=acc["pred"] / n, sigreg=acc["sigreg"] / n,
                      grad_norm=float(gnorm), lr=sched.get_last_lr()[0], wall_s=round(wall, 1),
                      s_per_step=round((time.time() - t_last) / n, 3))
            acc = {"loss": 0.0, "pred": 0.0, "sigreg": 0.0, "n": 0}
            t_last = time.time()
        do_eval = step % a.eval_every == 0 or step == stop
        do_export = step % a.export_every == 0 or step == stop
        if do_eval or do_export:
            m = deployed()
            if do_eval:
                rec = heldout_error(m, held_s, eval_idx, device, a.sigreg_lambda)
                rec.update(probe(m, device))
                log.write(step=step, event="eval", wall_s=round(wall, 1), **rec)
            if do_export:
                export(run / "lewm.safetensors", m)
            del m
            t_last = time.time()
        if step % a.ckpt_every == 0 or step == stop:
            save_ckpt()
    if step >= a.steps:
        finish_run(log, step, wall, run / "lewm.safetensors", a.hilewm)


if __name__ == "__main__":
    main()
