#!/usr/bin/env python3
"""The latent-to-pixel decoder probe (diagnostics only; docs/models.md section 5).

A query-based transformer (hilewm_train/decoder.py) learns to draw the frame a latent stands for,
with the world model frozen: pixel MSE on ImageNet-normalized images, first on encoded latents
(the frozen encoder's latent of a frame -> that frame), then from `--pred-from` on also, with
weight `--pred-weight` (0.5), on predicted latents: the Hi-LeWM high level's next waypoint,
predicted from a true context latent and the macro latent g gives the true action chunk up to
the waypoint (waypoints as train_high.py samples them), -> the true waypoint frame. That second
phase teaches it the latents the planner aims at, which lie off the encoder's image.

The frozen encoder's latents are cached per dataset row in RUN/latents.npy + latents.json, the
format of train_predictor.py: linking a predictor run's two files (same --encoder file, same
--data) into RUN skips the encoding. Episodes split 90/10 (`--heldout-frac`, the last ones held
out); every --eval-every steps the held-out PSNR / SSIM of [0, 1] frames decoded from true
latents (`val_psnr`, `val_ssim`) and from predicted ones (`val_pred_psnr`, `val_pred_ssim`,
beside `val_pred_true_psnr`: the true latent of the same target frame decoded).

    python train/train_decoder.py --encoder weights/pusht/lewm.safetensors \
        --high weights/pusht/hilewm.safetensors --data DATA --run RUN --steps 4000
    python train/train_decoder.py --run RUN --resume
Writes RUN/ckpt.pt (atomic), RUN/log.jsonl, RUN/decoder.safetensors (f32 or --export-dtype f16).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hilewm_train.data import ClipSampler, PushTData  # noqa: E402
from hilewm_train.decoder import (DecoderConfig, LatentDecoder, normalize_frames, psnr, save_decoder,  # noqa: E402
                                  ssim, to_unit)
from hilewm_train.export import load_kind  # noqa: E402
from hilewm_train.losses import chunks_between, sample_waypoints_random_sorted  # noqa: E402
from hilewm_train.models import HiJEPA, encoder_difference  # noqa: E402
from hilewm_train.training import (JsonlLog, add_run_args, atomic_export, atomic_torch_save, resume_args,  # noqa: E402
                                   restore_schedule, select_device, warmup_cosine)
from train_high import CLIP_FRAMES  # noqa: E402
from train_predictor import cache_latents, clip_latents, file_digest, load_encoder_run  # noqa: E402


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--encoder", help="the frozen encoder: a LeWM .safetensors or a train_encoder.py encoder.pt")
    p.add_argument("--high", help="a Hi-LeWM .safetensors on the same encoder, for the predicted-latent phase")
    p.add_argument("--data", help="dataset file or shard folder with frames")
    p.add_argument("--run", required=True)
    p.add_argument("--resume", action="store_true")
    p.add_argument("--heldout-frac", type=float, default=0.1, help="share of episodes held out (the last ones)")
    p.add_argument("--steps", type=int, default=4000)
    p.add_argument("--batch", type=int, default=128)
    p.add_argument("--pred-from", type=int, default=None,
                   help="step from which predicted latents join the loss (default: half of --steps)")
    p.add_argument("--pred-weight", type=float, default=0.5, help="weight of the predicted-latent loss (0: never)")
    p.add_argument("--pred-batch", type=int, default=None, help="predicted latents per step (default: --batch)")
    p.add_argument("--lr", type=float, default=2e-4)
    p.add_argument("--wd", type=float, default=1e-4)
    p.add_argument("--warmup", type=float, default=0.01)
    p.add_argument("--clip", type=float, default=1.0)
    p.add_argument("--patch", type=int, default=8)
    p.add_argument("--width", type=int, default=256)
    p.add_argument("--depth", type=int, default=4)
    p.add_argument("--heads", type=int, default=4)
    p.add_argument("--mlp-ratio", type=int, default=4)
    p.add_argument("--encode-batch", type=int, default=512)
    p.add_argument("--bf16", action="store_true",
                   help="bf16 autocast for the training steps' forward passes (CPUs with AVX512-BF16 or AMX, CUDA); "
                        "held-out quality is measured in f32")
    add_run_args(p)
    return p


def step_seed(seed: int, step: int) -> int:
    return (seed * 1_000_003 + step * 7919 + 31) % (2**63)


def frames_at(data: PushTData, rows) -> np.ndarray:
    """uint8 frames [N, S, S, 3] of dataset rows (the whole dataset's row order), read from each
    memory-mapped file in row order."""
    rows = np.asarray(rows, np.int64).ravel()
    file = np.searchsorted(data.file_base, rows, side="right") - 1
    out = np.empty((len(rows), *data.cols[0]["pixels"].shape[1:]), np.uint8)
    for f in np.unique(file):
        sel = np.flatnonzero(file == f)
        local = rows[sel] - data.file_base[f]
        order = np.argsort(local)
        out[sel[order]] = data.cols[f]["pixels"][local[order]]
    return out


def load_high(path: str, encoder, device) -> HiJEPA:
    """The Hi-LeWM of --high; its encoder and projector must be the frozen encoder's (the cached
    latents are theirs, and they are what its high level was trained on)."""
    high = load_kind(path, "--high", HiJEPA, "is a LeWM file; the predicted-latent phase needs a Hi-LeWM file")
    differs = encoder_difference(high, encoder)
    if differs:
        raise SystemExit(f"--high: {path} has another encoder than --encoder ({differs} differs)")
    high.requires_grad_(False)
    return high.to(device).eval()


@torch.no_grad()
def predicted_latents(high: HiJEPA, z, sampler: ClipSampler, idx, gen: torch.Generator, device):
    """For clips `idx`: waypoints as train_high.py samples them; the high level's one-step
    prediction of waypoint 2 from the true latent of waypoint 1 and the macro latent of the true
    action tokens between them (what the planner's first subgoal is: docs/models.md 2.2 with a
    one-latent context). -> (predicted latents [B, D], the dataset rows of waypoint 2 [B])."""
    b = sampler.batch(idx, pixels=False)
    zc = clip_latents(z, b, device)
    act = torch.from_numpy(b["actions"]).to(device)
    tau = sample_waypoints_random_sorted(len(idx), gen)[:, :2].to(device)
    chunks, lens = chunks_between(act, tau, high.latent_action_encoder.config.max_seq_len)
    macro = high.encode_macros(chunks[:, 0], lens[:, 0])
    ar = torch.arange(len(idx), device=device)
    pred = high.high_predict(zc[ar, tau[:, 0]][:, None], macro[:, None])[:, 0]
    return pred, b["rows"][np.arange(len(idx)), tau[:, 1].cpu().numpy()]


def batch_loss(decoder, data, z, rows, device, high=None, sampler=None, clips=None, gen=None, weight=0.0) -> dict:
    """Pixel MSE (normalized images) of decoding the true latents of `rows` into their frames;
    with a high level and clips, plus `weight` times that of the predicted waypoint latents."""
    x = normalize_frames(torch.from_numpy(frames_at(data, rows)).to(device))
    zt = torch.from_numpy(np.asarray(z[np.asarray(rows)])).to(device)
    out = {"true": F.mse_loss(decoder(zt), x)}
    out["loss"] = out["true"]
    if high is not None and weight > 0:
        zp, trows = predicted_latents(high, z, sampler, clips, gen, device)
        xp = normalize_frames(torch.from_numpy(frames_at(data, trows)).to(device))
        out["pred"] = F.mse_loss(decoder(zp), xp)
        out["loss"] = out["true"] + weight * out["pred"]
    return out


@torch.no_grad()
def quality(decoder, zs, frames_u8, batch: int = 256) -> dict:
    """Mean PSNR / SSIM of [0, 1] frames decoded from latents zs against frames_u8."""
    p, s = [], []
    for i in range(0, len(zs), batch):
        got = to_unit(decoder(zs[i:i + batch]))
        want = frames_u8[i:i + batch].float() / 255.0
        p.append(psnr(got, want))
        s.append(ssim(got, want))
    return {"psnr": torch.cat(p).mean().item(), "ssim": torch.cat(s).mean().item()}


def main(argv=None):
    a = parser().parse_args(argv)
    run = Path(a.run)
    ckpt_path = run / "ckpt.pt"
    a, state = resume_args(a, parser, run, ckpt_path)
    if not (a.data and a.encoder):
        raise SystemExit("--data and --encoder are required")
    if a.hilewm:
        raise SystemExit("--hilewm: `hilewm forward` runs world models, not decoders; the Rust decoder is held to "
                         "PyTorch by cargo test (tests/fixtures/tiny-decoder)")
    pred_from = a.steps // 2 if a.pred_from is None else a.pred_from
    pred_batch = a.batch if a.pred_batch is None else a.pred_batch
    if a.pred_weight < 0:
        raise SystemExit(f"--pred-weight must be >= 0, got {a.pred_weight}")
    if not 0.0 < a.heldout_frac < 1.0:
        raise SystemExit(f"--heldout-frac must lie in (0, 1), got {a.heldout_frac}")
    if a.batch < 1 or pred_batch < 1:
        raise SystemExit(f"--batch and --pred-batch must be >= 1, got {a.batch} and {pred_batch}")
    predicting = a.pred_weight > 0 and pred_from < a.steps
    if predicting and not a.high:
        raise SystemExit(f"the predicted-latent phase (from step {pred_from} of {a.steps}) needs --high (a Hi-LeWM file); "
                         "--pred-weight 0 trains on encoded latents only")
    device = select_device(a.device, a.threads)
    run.mkdir(parents=True, exist_ok=True)
    (run / "args.json").write_text(json.dumps(vars(a), indent=1))
    log = JsonlLog(run / "log.jsonl")

    try:
        data = PushTData(a.data)
        held_n = max(1, int(round(a.heldout_frac * len(data.episodes))))
        train_eps, held_eps = data.split(held_n)
    except ValueError as e:
        raise SystemExit(f"--data: {e}") from None
    enc_path = Path(a.encoder)
    enc = load_encoder_run(enc_path, device)
    cfg = enc.config
    if data.image_size != cfg.encoder.image_size:
        raise SystemExit(f"--data frames are {data.image_size} px, the encoder wants {cfg.encoder.image_size}")
    try:
        dcfg = DecoderConfig(cfg.latent_dim, cfg.encoder.image_size, a.patch, a.width, a.depth, a.heads, a.mlp_ratio).validate()
    except ValueError as e:
        raise SystemExit(str(e)) from None
    z = cache_latents(enc, data, run, file_digest(enc_path), a.encode_batch, device, log)
    high = load_high(a.high, enc, device) if predicting else None
    del enc

    train_rows = np.concatenate([data.rows(e) for e in train_eps])
    held_rows = np.concatenate([data.rows(e) for e in held_eps])
    erng = np.random.default_rng(a.seed + 99)
    eval_rows = np.sort(erng.choice(held_rows, min(a.eval_clips, len(held_rows)), replace=False))
    eval_z = torch.from_numpy(np.asarray(z[eval_rows])).to(device)
    eval_x = torch.from_numpy(frames_at(data, eval_rows)).to(device)
    if high is not None:
        stats = (high.config.action_stats.mean, high.config.action_stats.std)
        try:
            train_s = ClipSampler(data, train_eps, CLIP_FRAMES, cfg.frameskip, *stats)
            held_s = ClipSampler(data, held_eps, CLIP_FRAMES, cfg.frameskip, *stats)
        except ValueError as e:
            raise SystemExit(f"--data: the predicted-latent phase: {e}") from None
        eval_clips = np.sort(erng.choice(len(held_s), min(a.eval_clips, len(held_s)), replace=False))
        eval_pz, eval_prows = predicted_latents(high, z, held_s, eval_clips, torch.Generator().manual_seed(a.seed + 98), device)
        eval_px = torch.from_numpy(frames_at(data, eval_prows)).to(device)
        eval_ptz = torch.from_numpy(np.asarray(z[eval_prows])).to(device)

    torch.manual_seed(a.seed)
    decoder = LatentDecoder(dcfg).to(device)
    opt = torch.optim.AdamW(decoder.parameters(), lr=a.lr, weight_decay=a.wd)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, warmup_cosine(a.steps, a.warmup))
    step, wall = 0, 0.0
    if state is not None:
        decoder.load_state_dict(state["decoder"])
        step, wall = restore_schedule(state, opt, sched, run, log)
    else:
        log.write(step=0, event="start", encoder=str(enc_path), high=a.high, config=dcfg.to_json(),
                  params=sum(p.numel() for p in decoder.parameters()), train_frames=len(train_rows),
                  heldout_frames=len(held_rows), pred_from=pred_from if predicting else None)

    def evaluate() -> dict:
        decoder.eval()
        out = {f"val_{k}": v for k, v in quality(decoder, eval_z, eval_x).items()}
        if high is not None:
            out.update({f"val_pred_{k}": v for k, v in quality(decoder, eval_pz, eval_px).items()})
            out["val_pred_true_psnr"] = quality(decoder, eval_ptz, eval_px)["psnr"]
        decoder.train()
        return out

    def export():
        atomic_export(lambda p: save_decoder(decoder, p, a.export_dtype, extra_metadata={
            "hilewm_train": json.dumps({"script": "train_decoder.py", "step": step, "steps": a.steps,
                                        "wall_s": round(wall, 1), "encoder": str(enc_path), "high": a.high})}),
                      run / "decoder.safetensors")

    autocast = ((lambda: torch.autocast(device.type, dtype=torch.bfloat16)) if a.bf16 else contextlib.nullcontext)
    decoder.train()
    stop = a.steps if a.max_steps_now is None else min(a.steps, a.max_steps_now)
    acc, n_acc, t_last = {}, 0, time.time()
    while step < stop:
        t0 = time.time()
        seed = step_seed(a.seed, step)
        rng = np.random.default_rng(seed)
        rows = train_rows[rng.integers(0, len(train_rows), a.batch)]
        phase2 = high is not None and step >= pred_from
        clips = rng.integers(0, len(train_s), pred_batch) if phase2 else None
        with autocast():
            losses = batch_loss(decoder, data, z, rows, device, high if phase2 else None, train_s if phase2 else None,
                                clips, torch.Generator().manual_seed(seed + 1), a.pred_weight)
        opt.zero_grad(set_to_none=True)
        losses["loss"].backward()
        gnorm = torch.nn.utils.clip_grad_norm_(decoder.parameters(), a.clip)
        opt.step()
        sched.step()
        step += 1
        wall += time.time() - t0
        for k, v in losses.items():
            acc[k] = acc.get(k, 0.0) + v.item()
        n_acc += 1
        if step % a.log_every == 0 or step == stop:
            log.write(step=step, **{("loss" if k == "loss" else f"loss_{k}"): v / n_acc for k, v in acc.items()},
                      grad_norm=float(gnorm), lr=sched.get_last_lr()[0], wall_s=round(wall, 1),
                      s_per_step=round((time.time() - t_last) / n_acc, 3))
            acc, n_acc, t_last = {}, 0, time.time()
        if step % a.eval_every == 0 or step == stop:
            log.write(step=step, event="eval", wall_s=round(wall, 1), **evaluate())
            t_last = time.time()
        if step % a.export_every == 0 or step == stop:
            export()
        if step % a.ckpt_every == 0 or step == stop:
            atomic_torch_save({"decoder": decoder.state_dict(), "opt": opt.state_dict(), "sched": sched.state_dict(),
                               "step": step, "args": vars(a), "wall_s": wall, "config": dcfg.to_json()}, ckpt_path)
    if step >= a.steps:
        log.write(step=step, event="done", wall_s=round(wall, 1))


if __name__ == "__main__":
    main()
