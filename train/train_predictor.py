#!/usr/bin/env python3
"""Stage 2 of the shipped PushT recipe: the LeWM predictor on frozen, cached latents.

The encoder and projector of a train_encoder.py run are frozen; every frame of the dataset is
encoded once (eval mode, what planning sees) and cached in RUN/latents.npy. The action encoder,
predictor and pred_proj then train with LeWM's teacher-forced objective on 4-frame clips at
frameskip 5: MSE(pred(z_0..2, a_0..2), z_1..3). No SIGReg: the latent is fixed. Each step costs
the predictor alone (no image passes), as DINO-WM trains on frozen features.

`--rollout H` trains on what planning asks instead: from one true latent z_0, the planner's own
autoregressive rollout over H action blocks (the window of the last num_frames latents, positions
restarting at 0, exactly `low_rollout`), MSE of every predicted z_1^..z_H^ against the true ones,
in eval mode (no dropout, BatchNorm on the running statistics of the --init-from model).
Teacher forcing never shows the predictor its own errors, and flat planning scores the H-th
predicted latent of a one-frame context; this objective costs ~4x a teacher-forced step at H = 5.

    python train/train_predictor.py --encoder RUN1/encoder.pt --data DATA --run RUN2 --steps 6000
    python train/train_predictor.py --run RUN2 --resume          # continue
`--extra-data D2 [D3 ...]` mixes a second dataset into every batch (`--extra-fraction` of its clips), e.g.
the planner's own executed episodes from `hilewm eval --record-episodes`, so the model learns
where planning looks; its held-out episodes are evaluated apart (val_extra_* in the log).

Outputs in RUN2: latents.npy (+ latents.json: which encoder made it), ckpt.pt (atomic),
log.jsonl (train loss, held-out prediction MSE against "no change"), lewm.safetensors (export).
"""
from __future__ import annotations

import argparse
import contextlib
import copy
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hilewm_train.config import ModelConfig  # noqa: E402
from hilewm_train.data import ClipSampler, PushTData  # noqa: E402
from hilewm_train.export import load_lewm, save_model  # noqa: E402
from hilewm_train.models import LeWM  # noqa: E402
from hilewm_train.training import (JsonlLog, add_run_args, atomic_export, atomic_torch_save,  # noqa: E402
                                   finish_run, recalibrate_bn, restore_schedule, resume_args, select_device,
                                   warmup_cosine)

FRAMES = 4


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--encoder", help="the frozen encoder: encoder.pt of a train_encoder.py run, or a LeWM "
                                     ".safetensors whose encoder and projector are taken")
    p.add_argument("--init-from", help="a LeWM .safetensors (e.g. the committed checkpoint) whose action encoder, "
                                       "predictor and pred_proj start this run (fresh optimizer and schedule); "
                                       "its encoder must be the frozen one unless --adapt-to-encoder")
    p.add_argument("--adapt-to-encoder", action="store_true",
                   help="--init-from may have another encoder than --encoder (same model config): its low "
                        "level then starts this run on the new encoder's latents, e.g. after a refined encoder")
    p.add_argument("--data", help="dataset file or shard folder with frames")
    p.add_argument("--run", required=True)
    p.add_argument("--resume", action="store_true")
    p.add_argument("--heldout-episodes", type=int, default=200)
    p.add_argument("--steps", type=int, default=6000)
    p.add_argument("--batch", type=int, default=128)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--wd", type=float, default=1e-3)
    p.add_argument("--warmup", type=float, default=0.02)
    p.add_argument("--clip", type=float, default=1.0)
    p.add_argument("--rollout", type=int, default=0, metavar="H",
                   help="train on the planner's H-block autoregressive rollout from one latent (0: teacher forcing)")
    p.add_argument("--extra-data", nargs="+",
                   help="a second dataset with frames mixed into every batch, e.g. the planner's own episodes "
                        "(`hilewm eval --record-episodes`; several files: the rounds of DAgger, read as one "
                        "dataset); the last --extra-heldout-episodes (of the last file) are held out and "
                        "evaluated apart (val_extra_*)")
    p.add_argument("--extra-fraction", type=float, default=0.5,
                   help="share of each batch drawn from --extra-data (rounded to whole clips)")
    p.add_argument("--extra-heldout-episodes", type=int, default=20)
    p.add_argument("--state-weight", type=float, default=0.0,
                   help="weight of the squared error of the agent and block positions (100 px units) read from "
                        "the predicted latents by a ridge readout fitted on the training latents (0: latent MSE only)")
    p.add_argument("--bf16", action="store_true", help="bf16 autocast for the predictor (CPU AMX / CUDA)")
    p.add_argument("--ema", type=float, default=0.0, metavar="DECAY",
                   help="evaluate and export an exponential moving average of the trained weights "
                        "(each step: ema += (1 - DECAY) (w - ema)); 0: the weights themselves")
    p.add_argument("--encode-batch", type=int, default=512)
    add_run_args(p)
    return p


def step_seed(seed: int, step: int) -> int:
    return (seed * 1_000_003 + step * 7919 + 23) % (2**63)


def file_digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@torch.no_grad()
def cache_latents(model, data: PushTData, run: Path, encoder_digest: str, batch: int, device, log,
                  name: str = "latents") -> np.ndarray:
    """Latents of every row of the dataset, in row order (files in order), in RUN/NAME.npy;
    reused when the same encoder made them for the same dataset."""
    out, meta = run / f"{name}.npy", run / f"{name}.json"
    rows = sum(len(c["state"]) for c in data.cols)
    want = {"encoder_sha256": encoder_digest, "rows": rows, "files": [str(f) for f in data.files]}
    if out.exists() and meta.exists() and json.loads(meta.read_text()) == want:
        return np.load(out, mmap_mode="r")
    model.eval()
    z = np.empty((rows, model.config.latent_dim), np.float32)
    t0, r = time.time(), 0
    for c in data.cols:
        px = c["pixels"]
        for i in range(0, len(px), batch):
            x = torch.from_numpy(np.array(px[i:i + batch])).to(device)
            z[r + i:r + i + len(x)] = model.encode_pixels(x).float().cpu().numpy()
        r += len(px)
    tmp = out.with_name(f".{name}.tmp.npy")
    np.save(tmp, z)
    tmp.replace(out)
    meta.write_text(json.dumps(want))
    log.write(step=0, event=name, rows=rows, encode_s=round(time.time() - t0, 1))
    return z


def clip_latents(z, batch, device):
    return torch.from_numpy(np.asarray(z[batch["rows"].ravel()]).reshape(*batch["rows"].shape, -1)).to(device)


def predict_loss(model, z, actions, autocast, rollout: int = 0, readout=None, state_weight: float = 0.0):
    """Teacher-forced next-latent MSE on the first FRAMES frames, or (rollout H > 0) the mean
    MSE of the planner's H-block rollout from z_0 against z_1..z_H. With `state_weight` > 0, plus
    that weight times the squared error of the agent and block positions read from the predicted
    latents through `readout` (units of 100 px): the coordinates of PushT's success test."""
    with autocast():
        if rollout == 0:
            pred = model.predict(z[:, :FRAMES - 1], model.action_encoder(actions[:, :FRAMES])[:, :FRAMES - 1])
            true = z[:, 1:FRAMES]
        else:
            pred, true = rollout_latents(model, z[:, 0], actions[:, :rollout]), z[:, 1:rollout + 1]
    loss = F.mse_loss(pred.float(), true)
    if state_weight > 0:
        loss = loss + state_weight * ((pred.float() - true) @ readout).pow(2).sum(-1).mean()
    return loss


def fit_readout(z, data: PushTData, episodes, seed: int, rows: int = 20000) -> np.ndarray:
    """A ridge map [D, 4] from latents to (agent x, agent y, block x, block y) / 100 px, fitted on
    `rows` seeded training rows (with an intercept, dropped: only differences are read)."""
    all_rows = np.concatenate([data.rows(e) for e in episodes])
    pick = np.sort(np.random.default_rng(seed + 77).choice(all_rows, min(rows, len(all_rows)), replace=False))
    states = np.concatenate([c["state"] for c in data.cols])[pick, :4].astype(np.float64) / 100.0
    x = np.c_[np.asarray(z[pick], np.float64), np.ones(len(pick))]
    w = np.linalg.solve(x.T @ x + 1e-3 * np.eye(x.shape[1]), x.T @ states)
    return w[:-1].astype(np.float32)


def rollout_latents(model, z0, actions):
    """z0 [B,D], actions [B,H,A] -> every predicted latent z_1^..z_H^ [B,H,D], as low_rollout
    computes its last one."""
    act = model.action_encoder(actions)
    w = model.low_predictor_module.config.num_frames
    zs = [z0]
    for t in range(actions.shape[1]):
        s = max(0, t + 1 - w)
        out = model.low_predictor_module(torch.stack(zs[s:t + 1], 1), act[:, s:t + 1])[:, -1]
        zs.append(model.low_pred_proj_module(out))
    return torch.stack(zs[1:], 1)


@torch.no_grad()
def heldout_error(model, z, sampler, idx, device, rollout: int = 0, readout=None, batch=256) -> dict:
    """Held-out teacher-forced MSE against "no change" (z_t for z_t+1), and with a rollout the
    H-th rolled-out latent's MSE against "no change" (z_0 for z_H): the error planning sees; with
    a `readout`, also the mean px distance between the agent and block positions read from the
    H-th rolled-out latent and from the true one (`val_roll_agent_px`, `val_roll_block_px`)."""
    was = model.training
    model.eval()
    acc = {"val_pred": 0.0, "val_copy": 0.0, "val_roll": 0.0, "val_roll_copy": 0.0,
           "val_roll_agent_px": 0.0, "val_roll_block_px": 0.0}
    for i in range(0, len(idx), batch):
        b = sampler.batch(idx[i:i + batch], pixels=False)
        zc = clip_latents(z, b, device)
        act = torch.from_numpy(b["actions"]).to(device)
        w = len(idx[i:i + batch]) / len(idx)
        acc["val_pred"] += predict_loss(model, zc, act, contextlib.nullcontext).item() * w
        acc["val_copy"] += F.mse_loss(zc[:, :FRAMES - 1], zc[:, 1:FRAMES]).item() * w
        if rollout:
            last = rollout_latents(model, zc[:, 0], act[:, :rollout])[:, -1]
            acc["val_roll"] += F.mse_loss(last, zc[:, rollout]).item() * w
            acc["val_roll_copy"] += F.mse_loss(zc[:, 0], zc[:, rollout]).item() * w
            if readout is not None:
                d = 100.0 * ((last - zc[:, rollout]) @ readout)
                acc["val_roll_agent_px"] += d[:, :2].norm(dim=-1).mean().item() * w
                acc["val_roll_block_px"] += d[:, 2:].norm(dim=-1).mean().item() * w
    model.train(was)
    out = {"val_pred": acc["val_pred"], "val_copy": acc["val_copy"],
           "val_pred_over_copy": acc["val_pred"] / max(acc["val_copy"], 1e-12)}
    if rollout:
        out.update(val_roll=acc["val_roll"], val_roll_copy=acc["val_roll_copy"],
                   val_roll_over_copy=acc["val_roll"] / max(acc["val_roll_copy"], 1e-12))
        if readout is not None:
            out.update(val_roll_agent_px=acc["val_roll_agent_px"], val_roll_block_px=acc["val_roll_block_px"])
    return out


def load_encoder_run(path: Path, device):
    if not path.is_file():
        raise SystemExit(f"--encoder: {path} does not exist")
    if path.suffix == ".safetensors":
        return load_lewm(path, "--encoder").to(device)
    try:
        st = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # noqa: BLE001 - any unreadable file is the same user error
        raise SystemExit(f"--encoder: {path} is not a readable checkpoint: {e}") from None
    if not isinstance(st, dict) or st.get("stage") != "train_encoder":
        raise SystemExit(f"--encoder: {path} is not a train_encoder.py encoder.pt")
    cfg = ModelConfig.from_json(st["config"])
    model = LeWM(cfg)
    model.load_state_dict(st["model"])
    return model.to(device)


def init_from(model, path: Path, adapt: bool) -> None:
    """The trained low level of a LeWM file; its encoder and projector must be the frozen ones
    (the cached latents are theirs) unless `adapt`."""
    other = load_encoder_run(path, "cpu")
    if other.config.to_json() != model.config.to_json():
        raise SystemExit(f"--init-from: {path} has another model config than the --encoder")
    if not adapt:
        mine = model.state_dict()
        for k, v in other.state_dict().items():
            if k.startswith(("encoder.", "projector.")) and not k.endswith("num_batches_tracked") \
                    and not torch.equal(v.to(mine[k].dtype), mine[k].cpu()):
                raise SystemExit(f"--init-from: {path} has another encoder than --encoder ({k} differs; "
                                 "--adapt-to-encoder allows it)")
    for name in ("action_encoder", "predictor", "pred_proj"):
        getattr(model, name).load_state_dict(getattr(other, name).state_dict())


class ExtraMix:
    """The --extra-data mixed into every batch: its clip samplers (training / held-out
    episodes), its cached latents and the held-out clips evaluated."""

    def __init__(self, train, held, z, eval_idx, fraction):
        self.train, self.held, self.z, self.eval_idx, self.fraction = train, held, z, eval_idx, fraction

    def clips(self, batch: int) -> int:
        return int(round(self.fraction * batch))


def extra_mix(a, model, frames, stats, run, digest, device, log, fresh: bool):
    """None without --extra-data; otherwise its samplers and latents (same encoder, same action
    statistics as the main data: the model's)."""
    if not a.extra_data:
        return None
    if not 0.0 < a.extra_fraction < 1.0:
        raise SystemExit(f"--extra-fraction must lie in (0, 1), got {a.extra_fraction}")
    if int(round(a.extra_fraction * a.batch)) in (0, a.batch):
        raise SystemExit(f"--extra-fraction {a.extra_fraction} of --batch {a.batch} leaves one of the two datasets no clip")
    data = PushTData(a.extra_data)
    if data.image_size != model.config.encoder.image_size:
        raise SystemExit(f"--extra-data frames are {data.image_size} px, the encoder wants {model.config.encoder.image_size}")
    train_eps, held_eps = data.split(a.extra_heldout_episodes)
    skip = model.config.frameskip
    # The last frame is only a target, so a recording's clips need not carry the block after it:
    # a probe plan (`hilewm eval --record-probes`) is exactly one rollout long.
    train, held = (ClipSampler(data, eps, frames, skip, *stats, last_block=False) for eps in (train_eps, held_eps))
    eval_idx = np.sort(np.random.default_rng(a.seed + 98).choice(len(held), min(a.eval_clips, len(held)), replace=False))
    z = cache_latents(model, data, run, digest, a.encode_batch, device, log, name="latents-extra")
    if fresh:
        log.write(step=0, event="extra_data", data=[str(d) for d in a.extra_data], train_clips=len(train), heldout_clips=len(held),
                  fraction=a.extra_fraction)
    return ExtraMix(train, held, z, eval_idx, a.extra_fraction)


def main(argv=None):
    a = parser().parse_args(argv)
    run = Path(a.run)
    ckpt_path = run / "ckpt.pt"
    a, state = resume_args(a, parser, run, ckpt_path)
    if not (a.data and a.encoder):
        raise SystemExit("--data and --encoder are required")
    device = select_device(a.device, a.threads)
    run.mkdir(parents=True, exist_ok=True)
    (run / "args.json").write_text(json.dumps(vars(a), indent=1))
    log = JsonlLog(run / "log.jsonl")

    data = PushTData(a.data)
    train_eps, held_eps = data.split(a.heldout_episodes)
    enc_path = Path(a.encoder)
    model = load_encoder_run(enc_path, device)
    cfg = model.config
    if data.image_size != cfg.encoder.image_size:
        raise SystemExit(f"dataset frames are {data.image_size} px, the encoder wants {cfg.encoder.image_size}")
    if a.rollout < 0:
        raise SystemExit(f"--rollout must be >= 0, got {a.rollout}")
    if a.state_weight < 0:
        raise SystemExit(f"--state-weight must be >= 0, got {a.state_weight}")
    if not 0.0 <= a.ema < 1.0:
        raise SystemExit(f"--ema must lie in [0, 1), got {a.ema}")
    stats = (cfg.action_stats.mean, cfg.action_stats.std)
    frames = max(FRAMES, a.rollout + 1)
    train_s = ClipSampler(data, train_eps, frames, cfg.frameskip, *stats)
    held_s = ClipSampler(data, held_eps, frames, cfg.frameskip, *stats)
    eval_idx = np.sort(np.random.default_rng(a.seed + 99).choice(len(held_s), min(a.eval_clips, len(held_s)), replace=False))
    if state is None:
        log.write(step=0, event="start", encoder=str(enc_path), init_from=a.init_from, train_clips=len(train_s), heldout_clips=len(held_s),
                  config=cfg.to_json())
    enc_digest = file_digest(enc_path)
    z = cache_latents(model, data, run, enc_digest, a.encode_batch, device, log)
    mix = extra_mix(a, model, frames, stats, run, enc_digest, device, log, fresh=state is None)
    readout = torch.from_numpy(fit_readout(z, data, train_eps, a.seed)).to(device)

    for m in (model.encoder, model.projector):
        m.requires_grad_(False)
        m.eval()
    trained = [model.action_encoder, model.predictor, model.pred_proj]
    params = [p for m in trained for p in m.parameters()]
    opt = torch.optim.AdamW(params, lr=a.lr, weight_decay=a.wd)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, warmup_cosine(a.steps, a.warmup))
    step, wall = 0, 0.0
    if state is None and a.init_from:
        init_from(model, Path(a.init_from), a.adapt_to_encoder)
    if state is not None:
        model.load_state_dict(state["model"])
        step, wall = restore_schedule(state, opt, sched, run, log)
    # The average starts at the weights the run starts from (the init, or the checkpoint's own).
    ema = None
    if a.ema:
        ema = copy.deepcopy(model)
        if state is not None and "ema" in state:
            ema.load_state_dict(state["ema"])
        ema_params = [p for m in (ema.action_encoder, ema.predictor, ema.pred_proj) for p in m.parameters()]
    # A rollout run trains the deployed computation itself: eval mode (no dropout, pred_proj's
    # BatchNorm on its running statistics). In train mode each rollout step's BatchNorm would
    # normalize one window position's tokens by their own batch statistics, which raised the
    # 5-block loss of a trained predictor from 0.014 to 0.27.
    for m in trained:
        m.train(not a.rollout)
    autocast = ((lambda: torch.autocast(device.type, dtype=torch.bfloat16)) if a.bf16 else contextlib.nullcontext)

    def deployed():
        """A copy of the weights evaluated and exported (the average with --ema), with
        pred_proj's BatchNorm statistics recomputed from them (a rollout run keeps the statistics
        it trains with)."""
        m = copy.deepcopy(model if ema is None else ema)
        if a.rollout:
            return m
        rng = np.random.default_rng(a.seed + 555)
        batches = [train_s.batch(rng.integers(0, len(train_s), 64), pixels=False) for _ in range(16)]

        def pred():
            for b in batches:
                predict_loss(m, clip_latents(z, b, device), torch.from_numpy(b["actions"]).to(device),
                             contextlib.nullcontext, a.rollout)

        recalibrate_bn(m, [(m.pred_proj, pred)])
        return m

    def export(m):
        atomic_export(lambda p: save_model(m, p, a.export_dtype, extra_metadata={
            "hilewm_train": json.dumps({"recipe": "train_encoder.py + train_predictor.py", "step": step,
                                        "steps": a.steps, "wall_s": round(wall, 1)})}), run / "lewm.safetensors")

    stop = a.steps if a.max_steps_now is None else min(a.steps, a.max_steps_now)
    acc, n_acc, t_last = 0.0, 0, time.time()
    while step < stop:
        t0 = time.time()
        rng = np.random.default_rng(step_seed(a.seed, step))
        n_extra = 0 if mix is None else mix.clips(a.batch)
        b = train_s.batch(rng.integers(0, len(train_s), a.batch - n_extra), pixels=False)
        zb, ab = clip_latents(z, b, device), torch.from_numpy(b["actions"]).to(device)
        if n_extra:
            bx = mix.train.batch(rng.integers(0, len(mix.train), n_extra), pixels=False)
            zb = torch.cat([zb, clip_latents(mix.z, bx, device)])
            ab = torch.cat([ab, torch.from_numpy(bx["actions"]).to(device)])
        torch.manual_seed(step_seed(a.seed, step))
        loss = predict_loss(model, zb, ab, autocast, a.rollout, readout, a.state_weight)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        gnorm = torch.nn.utils.clip_grad_norm_(params, a.clip)
        opt.step()
        sched.step()
        if ema is not None:
            with torch.no_grad():
                torch._foreach_lerp_(ema_params, params, 1.0 - a.ema)
        step += 1
        wall += time.time() - t0
        acc, n_acc = acc + loss.item(), n_acc + 1
        if step % a.log_every == 0 or step == stop:
            log.write(step=step, pred=acc / n_acc, grad_norm=float(gnorm), lr=sched.get_last_lr()[0],
                      wall_s=round(wall, 1), s_per_step=round((time.time() - t_last) / n_acc, 3))
            acc, n_acc, t_last = 0.0, 0, time.time()
        do_eval = step % a.eval_every == 0 or step == stop
        do_export = step % a.export_every == 0 or step == stop
        if do_eval or do_export:
            m = deployed()
            if do_eval:
                errs = heldout_error(m, z, held_s, eval_idx, device, a.rollout, readout)
                if mix is not None:
                    errs.update({f"val_extra_{k[4:]}": v for k, v in heldout_error(m, mix.z, mix.held, mix.eval_idx, device, a.rollout, readout).items()})
                if ema is not None and a.rollout:
                    # the weights themselves beside their average (a rollout run's BatchNorm is fixed)
                    errs.update({f"raw_{k}": v for k, v in heldout_error(model, z, held_s, eval_idx, device, a.rollout, readout).items()})
                log.write(step=step, event="eval", wall_s=round(wall, 1), **errs)
            if do_export:
                export(m)
            t_last = time.time()
        if step % a.ckpt_every == 0 or step == stop:
            atomic_torch_save({"model": model.state_dict(), "opt": opt.state_dict(), "sched": sched.state_dict(),
                               "step": step, "args": vars(a), "wall_s": wall, "config": cfg.to_json(),
                               **({} if ema is None else {"ema": ema.state_dict()})}, ckpt_path)
    if step >= a.steps:
        finish_run(log, step, wall, run / "lewm.safetensors", a.hilewm)


if __name__ == "__main__":
    main()
