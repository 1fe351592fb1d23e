#!/usr/bin/env python3
"""Train the Hi-LeWM high level on a frozen LeWM (docs/training.md section 2).

18-frame clips at frameskip 5 (history 3 + span 15), actions as 18 tokens of 10. Waypoints
`random_sorted` (N = 5, first at index 2, span 4..15) or `fixed_stride` (N = 4, every 5 tokens).
The action tokens between consecutive waypoints go through g (latent_action_encoder) to macro
latents l_i; high_pred_proj(high_predictor(z[tau_1..], c(l))) is regressed onto z[tau_2..]
(teacher forced, causal). Latents come from the frozen encoder + projector, computed once per
frame (eval mode) and cached in the run folder. g, high_predictor, macro_to_condition and
high_pred_proj (initialised from the trained pred_proj) train with AdamW lr 5e-5, wd 1e-3,
grad clip 1.0, 1 % warmup then cosine.

    python train/train_high.py --lewm RUN/lewm.safetensors --data DATA --run /work/runs/high --steps 500
    python train/train_high.py --run /work/runs/high --resume
Writes RUN/ckpt.pt, RUN/log.jsonl, RUN/latents.pt and RUN/hilewm.safetensors (the whole HiJEPA).

The paper's representation variants (its appendix): the reference (`random_sorted`, d_l 32),
fixed stride (`--waypoints fixed_stride`: N = 4, every 5 tokens), the same with
`--macro-dim 8`, and VQ macro-actions (`--codebook-size 16` or `128`: g's latent is replaced by
its nearest code, straight through, and the loss adds an action-chunk reconstruction term
through a training-only decoder, a codebook term and `--vq-beta` times a commitment term;
held-out evaluations then report codebook perplexity and dead codes).
"""
from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hilewm_train.config import HighConfig, MacroEncoderConfig, VqConfig  # noqa: E402
from hilewm_train.data import PushTData, normalize_actions  # noqa: E402
from hilewm_train.export import load_model, save_model  # noqa: E402
from hilewm_train.losses import chunks_between, fixed_stride_waypoints, high_loss, sample_waypoints_random_sorted  # noqa: E402
from hilewm_train.models import HiJEPA  # noqa: E402
from hilewm_train.probe import encode  # noqa: E402
from hilewm_train.vq import ChunkDecoder, code_usage, init_codebook_from_data, vq_high_loss  # noqa: E402
from hilewm_train.training import (JsonlLog, add_run_args, resume_args, atomic_export, atomic_torch_save, finish_run,  # noqa: E402
                                   recalibrate_bn, restore_schedule, select_device, warmup_cosine)

CLIP_FRAMES = 18  # history 3 + max span 15

# The paper's representation sweep (its appendix table): waypoint sampling, d_l, codebook size.
VARIANTS = {
    "reference": {"waypoints": "random_sorted", "macro_dim": 32, "codebook_size": 0},
    "stride": {"waypoints": "fixed_stride", "macro_dim": 32, "codebook_size": 0},
    "stride-d8": {"waypoints": "fixed_stride", "macro_dim": 8, "codebook_size": 0},
    "vq16": {"waypoints": "random_sorted", "macro_dim": 32, "codebook_size": 16},
    "vq128": {"waypoints": "random_sorted", "macro_dim": 32, "codebook_size": 128},
}


def apply_variant(a, argv=None):
    """Sets the fields a `--variant` names; one also given explicitly with another value is
    a conflict, not silently overridden."""
    if not getattr(a, "variant", None):
        return a
    fields = VARIANTS[a.variant]
    q = parser()
    q.set_defaults(**{k: None for k in fields})  # to tell explicit flags from defaults
    given = vars(q.parse_args(sys.argv[1:] if argv is None else argv))
    for k, v in fields.items():
        if given[k] is not None and given[k] != v:
            raise SystemExit(f"--variant {a.variant} sets --{k.replace('_', '-')} {v}, but {given[k]} was given")
        setattr(a, k, v)
    return a
    for k, v in VARIANTS[a.variant].items():
        now, default = getattr(a, k), p.get_default(k)
        if now != default and now != v:
            raise SystemExit(f"--variant {a.variant} sets --{k.replace('_', '-')} {v}, but {now} was given")
        setattr(a, k, v)
    return a


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--lewm", help="trained LeWM safetensors (train_lewm.py export)")
    p.add_argument("--data", help="the dataset LeWM was trained on (frames are re-encoded)")
    p.add_argument("--run", required=True)
    p.add_argument("--resume", action="store_true")
    p.add_argument("--heldout-episodes", type=int, default=200)
    p.add_argument("--waypoints", default="random_sorted", choices=["random_sorted", "fixed_stride"])
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--batch", type=int, default=128)
    p.add_argument("--lr", type=float, default=5e-5)
    p.add_argument("--wd", type=float, default=1e-3)
    p.add_argument("--warmup", type=float, default=0.01)
    p.add_argument("--clip", type=float, default=1.0)
    p.add_argument("--high-depth", type=int, default=6)
    p.add_argument("--high-heads", type=int, default=16)
    p.add_argument("--high-dim-head", type=int, default=64)
    p.add_argument("--high-mlp", type=int, default=2048)
    p.add_argument("--macro-dim", type=int, default=32)
    p.add_argument("--codebook-size", type=int, default=0,
                   help="VQ macro-actions: a codebook of this many codes after g (0: continuous latents)")
    p.add_argument("--vq-beta", type=float, default=0.25, help="weight of the VQ commitment term")
    p.add_argument("--vq-rec-weight", type=float, default=1.0,
                   help="weight of the action-chunk reconstruction term (a decoder used only in training)")
    p.add_argument("--vq-code-weight", type=float, default=1.0, help="weight of the VQ codebook term")
    p.add_argument("--vq-init", choices=["data", "uniform"], default="data",
                   help="codebook start: latents of one training batch's chunks (data) or uniform(+-1/K)")
    p.add_argument("--variant", choices=sorted(VARIANTS),
                   help="one of the paper's representation variants: sets --waypoints, --macro-dim and "
                        "--codebook-size (an explicit different value is an error)")
    p.add_argument("--dropout", type=float, default=0.1)
    p.add_argument("--phases", type=int, nargs="+", default=[0, 1, 2, 3, 4],
                   help="clip starts (row mod 5) to use; fewer phases = fewer frames to encode")
    add_run_args(p)
    p.add_argument("--bn-recal-batches", type=int, default=16,
                   help="evaluate and export a copy whose high_pred_proj BatchNorm statistics are recomputed "
                        "from the current weights over this many training batches (0: as trained)")
    return p


def hilewm_config(lewm_cfg, a):
    c = lewm_cfg.copy()
    c.layout = "hilewm"
    c.high = HighConfig(
        predictor=replace(c.predictor, num_frames=4, depth=a.high_depth, heads=a.high_heads,
                          dim_head=a.high_dim_head, mlp_dim=a.high_mlp, dropout=a.dropout),
        pred_proj=replace(c.pred_proj),
        macro_encoder=MacroEncoderConfig(c.block_dim, a.macro_dim, c.latent_dim, 2, 4, 768, 15, dropout=a.dropout,
                                         vq=VqConfig(a.codebook_size, a.macro_dim) if getattr(a, "codebook_size", 0) else None),
        history=4,
    )
    c.validate()
    return c


def build_from_lewm(lewm, a) -> HiJEPA:
    """HiJEPA with LeWM's parts copied in (renamed low_*) and high_pred_proj = pred_proj."""
    torch.manual_seed(a.seed)
    model = HiJEPA(hilewm_config(lewm.config, a))
    for name in ("encoder", "projector", "action_encoder"):
        getattr(model, name).load_state_dict(getattr(lewm, name).state_dict())
    model.low_predictor.load_state_dict(lewm.predictor.state_dict())
    model.low_pred_proj.load_state_dict(lewm.pred_proj.state_dict())
    model.high_pred_proj.load_state_dict(lewm.pred_proj.state_dict())
    return model


def freeze_low(model: HiJEPA) -> None:
    for name in ("encoder", "projector", "action_encoder", "low_predictor", "low_pred_proj"):
        m = getattr(model, name)
        m.eval()
        for p in m.parameters():
            p.requires_grad_(False)


def set_train(model: HiJEPA, on: bool) -> None:
    for name in HiJEPA.HIGH_MODULES:
        getattr(model, name).train(on)


class LatentClips:
    """Clips of CLIP_FRAMES frames over precomputed latents; starts restricted to `phases`."""

    def __init__(self, lat: dict, acts: dict, phases, skip: int = 5):
        self.lat, self.acts, self.skip = lat, acts, skip
        self.window = CLIP_FRAMES * skip
        self.index = [(e, s) for e in sorted(lat) for s in range(0, len(acts[e]) - self.window + 1) if s % skip in phases]
        if not self.index:
            raise ValueError(f"no episode has the {self.window} rows an 18-frame clip needs")

    def __len__(self):
        return len(self.index)

    def batch(self, idx):
        z, a = [], []
        for i in idx:
            e, s = self.index[int(i)]
            rows = s + self.skip * np.arange(CLIP_FRAMES)
            z.append(self.lat[e][rows])
            a.append(self.acts[e][s:s + self.window].reshape(CLIP_FRAMES, -1))
        return torch.from_numpy(np.stack(z)), torch.from_numpy(np.stack(a))


def clip_sets(lat: dict, data, episodes, stats, phases, skip: int):
    """Training and held-out clips over a run's cached latents, actions z-scored by `stats`."""
    acts = {e.id: normalize_actions(data.actions(e), stats.mean, stats.std) for e in episodes}
    return LatentClips(lat["train"], acts, phases, skip), LatentClips(lat["heldout"], acts, phases, skip)


def make_tau_for(waypoints: str):
    """The waypoint sampler of a run: (batch size, torch generator) -> waypoint indices."""
    def tau_for(b, g):
        if waypoints == "random_sorted":
            return sample_waypoints_random_sorted(b, g)
        return fixed_stride_waypoints(b)
    return tau_for


def eval_indices(held_s: LatentClips, seed: int, clips: int) -> np.ndarray:
    """The held-out clips a run evaluates on (fixed by its seed, so runs and models compare)."""
    return np.sort(np.random.default_rng(seed + 99).choice(len(held_s), min(clips, len(held_s)), replace=False))


def recalibrated(model, train_s: LatentClips, tau_for, batch: int, seed: int, n_batches: int, device):
    """A copy of `model` whose high_pred_proj BatchNorm statistics are recomputed over
    `n_batches` training batches (the model itself when 0)."""
    if not n_batches:
        return model
    m = copy.deepcopy(model)
    rng = np.random.default_rng(seed + 555)
    g = torch.Generator().manual_seed(seed + 556)
    batches = []
    for _ in range(n_batches):
        z, act = train_s.batch(rng.integers(0, len(train_s), batch))
        batches.append((z.to(device), act.to(device), tau_for(batch, g).to(device)))

    def fwd():
        for z, act, tau in batches:
            high_loss(m, z, act, tau)

    recalibrate_bn(m, [(m.high_pred_proj, fwd)])
    return m


@torch.no_grad()
def heldout_error(model, held_s: LatentClips, eval_idx, tau_for, batch: int, device) -> dict:
    """Next-waypoint MSE on the held-out clips (eval mode), beside predicting "no change"."""
    set_train(model, False)
    g = torch.Generator().manual_seed(4321)
    tot = {"val_loss": 0.0, "val_copy": 0.0}
    codes = []
    for i in range(0, len(eval_idx), batch):
        idx = eval_idx[i:i + batch]
        z, act = held_s.batch(idx)
        z, act = z.to(device), act.to(device)
        tau = tau_for(len(idx), g).to(device)
        w = len(idx) / len(eval_idx)
        tot["val_loss"] += high_loss(model, z, act, tau).item() * w
        zw = torch.gather(z, 1, tau[..., None].expand(-1, -1, z.shape[-1]))
        tot["val_copy"] += torch.mean((zw[:, :-1] - zw[:, 1:]) ** 2).item() * w
        if model.is_vq:
            codes.append(chosen_codes(model, act, tau))
    set_train(model, True)
    if codes:
        tot.update(code_usage(torch.cat(codes), model.config.high.macro_encoder.vq.codebook_size))
    tot["val_loss_over_copy"] = tot["val_loss"] / max(tot["val_copy"], 1e-12)
    return tot


def chosen_codes(model, act, tau) -> torch.Tensor:
    """The code each chunk between consecutive waypoints picks (a VQ encoder), flattened."""
    chunks, lens = chunks_between(act, tau, model.latent_action_encoder.config.max_seq_len)
    return model.encode_macros_vq(chunks.flatten(0, 1), lens.flatten())["codes"]


def make_loss(model, a, device):
    """The training objective and the modules it trains beyond the high level: for a VQ
    encoder the chunk decoder of the reconstruction term (kept in the checkpoint only)."""
    if not model.is_vq:
        return (lambda z, act, tau: high_loss(model, z, act, tau)), {}
    g = model.latent_action_encoder.config
    decoder = ChunkDecoder(g.latent_dim, g.max_seq_len, g.input_dim).to(device)

    def loss(z, act, tau):
        return vq_high_loss(model, decoder, z, act, tau, beta=a.vq_beta, rec_weight=a.vq_rec_weight,
                            code_weight=a.vq_code_weight)["loss"]
    return loss, {"decoder": decoder}


def precompute(model, data, episodes, phases, skip, device, log):
    """Latents of every row a clip with a start in `phases` can touch, per episode (NaN elsewhere)."""
    out = {}
    t0 = time.time()
    n = 0
    for k, ep in enumerate(episodes):
        if ep.length < CLIP_FRAMES * skip:
            continue
        rows = np.array([r for r in range(ep.length) if r % skip in phases])
        z = np.full((ep.length, model.config.latent_dim), np.nan, dtype=np.float32)
        z[rows] = encode(model, data.frames(ep, rows), device).astype(np.float32)
        out[ep.id] = z
        n += len(rows)
        if k % 200 == 0:
            log.write(step=0, event="latents", episodes_done=k, frames=n, s=round(time.time() - t0, 1))
    return out, n


def main(argv=None):
    a = apply_variant(parser().parse_args(argv), argv)
    run = Path(a.run)
    ckpt_path = run / "ckpt.pt"
    a, state = resume_args(a, parser, run, ckpt_path)
    if not a.lewm or not a.data:
        raise SystemExit("--lewm and --data are required")
    device = select_device(a.device, a.threads)
    run.mkdir(parents=True, exist_ok=True)
    (run / "args.json").write_text(json.dumps(vars(a), indent=1))
    log = JsonlLog(run / "log.jsonl")

    lewm = load_model(a.lewm, torch.float32)
    cfg = lewm.config
    if cfg.action_stats is None:
        raise SystemExit(f"{a.lewm}: no action_stats in its config")
    model = build_from_lewm(lewm, a).to(device)
    freeze_low(model)
    skip = cfg.frameskip

    data = PushTData(a.data)
    train_eps, held_eps = data.split(a.heldout_episodes)
    lat_path = run / "latents.pt"
    if lat_path.exists():
        lat = torch.load(lat_path, weights_only=False)
        if lat["lewm"] != str(a.lewm) or lat["phases"] != list(a.phases):
            raise SystemExit(f"{lat_path} was made for another LeWM or phases; remove it")
    else:
        t0 = time.time()
        tr, n1 = precompute(model, data, train_eps, a.phases, skip, device, log)
        he, n2 = precompute(model, data, held_eps, a.phases, skip, device, log)
        lat = {"lewm": str(a.lewm), "phases": list(a.phases), "train": tr, "heldout": he}
        atomic_torch_save(lat, lat_path)
        log.write(step=0, event="latents_done", frames=n1 + n2, s=round(time.time() - t0, 1))
    freeze_low(model)  # encode() above leaves the modules in train mode
    train_s, held_s = clip_sets(lat, data, train_eps + held_eps, cfg.action_stats, a.phases, skip)
    eval_idx = eval_indices(held_s, a.seed, a.eval_clips)

    loss_fn, extra = make_loss(model, a, device)
    params = list(model.high_parameters()) + [p for m in extra.values() for p in m.parameters()]
    opt = torch.optim.AdamW(params, lr=a.lr, weight_decay=a.wd)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, warmup_cosine(a.steps, a.warmup))
    step, wall = 0, 0.0
    if state is not None:
        for name in HiJEPA.HIGH_MODULES:
            getattr(model, name).load_state_dict(state["high"][name])
        for name, m in extra.items():
            m.load_state_dict(state["extra"][name])
        step, wall = restore_schedule(state, opt, sched, run, log, steps=a.steps, rescheduled=a.reschedule_steps is not None)
    else:
        log.write(step=0, event="start", trainable=sum(p.numel() for p in params), train_clips=len(train_s),
                  heldout_clips=len(held_s), config=model.config.to_json())

    tau_for = make_tau_for(a.waypoints)
    if state is None and model.is_vq and getattr(a, "vq_init", "uniform") == "data":
        seed = a.seed * 1_000_003 + 17
        z, act = train_s.batch(np.random.default_rng(seed).integers(0, len(train_s), a.batch))
        tau = tau_for(a.batch, torch.Generator().manual_seed(seed + 1))
        n = init_codebook_from_data(model, act.to(device), tau.to(device), torch.Generator().manual_seed(seed + 2))
        log.write(step=0, event="codebook_init", chunks=n)
    n_recal = getattr(a, "bn_recal_batches", 0)

    def deployed():
        return recalibrated(model, train_s, tau_for, a.batch, a.seed, n_recal, device)

    def evaluate(model):
        return heldout_error(model, held_s, eval_idx, tau_for, a.batch, device)

    def save_ckpt():
        atomic_torch_save({"high": {n: getattr(model, n).state_dict() for n in HiJEPA.HIGH_MODULES},
                           "extra": {n: m.state_dict() for n, m in extra.items()},
                           "opt": opt.state_dict(), "sched": sched.state_dict(), "step": step,
                           "args": vars(a), "wall_s": wall}, ckpt_path)

    def export(path, model):
        atomic_export(lambda p: save_model(model, p, a.export_dtype, extra_metadata={
            "hilewm_train": json.dumps({"high_step": step, "high_steps": a.steps, "high_wall_s": round(wall, 1),
                                        "waypoints": a.waypoints})}), path)

    set_train(model, True)
    if step == 0:
        log.write(step=0, event="eval", **evaluate(model))
    stop = a.steps if a.max_steps_now is None else min(a.steps, a.max_steps_now)
    acc, n_acc, t_last = 0.0, 0, time.time()
    while step < stop:
        t0 = time.time()
        seed = (a.seed * 1_000_003 + step * 7919 + 29) % (2**63)
        rng = np.random.default_rng(seed)
        z, act = train_s.batch(rng.integers(0, len(train_s), a.batch))
        torch.manual_seed(seed)
        tau = tau_for(a.batch, torch.Generator().manual_seed(seed + 1))
        loss = loss_fn(z.to(device), act.to(device), tau.to(device))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        gnorm = torch.nn.utils.clip_grad_norm_(params, a.clip)
        opt.step()
        sched.step()
        step += 1
        wall += time.time() - t0
        acc += loss.item()
        n_acc += 1
        if step % a.log_every == 0 or step == stop:
            log.write(step=step, loss=acc / n_acc, grad_norm=float(gnorm), lr=sched.get_last_lr()[0],
                      wall_s=round(wall, 1), s_per_step=round((time.time() - t_last) / n_acc, 3))
            acc, n_acc, t_last = 0.0, 0, time.time()
        do_eval = step % a.eval_every == 0 or step == stop
        do_export = step % a.export_every == 0 or step == stop
        if do_eval or do_export:
            m = deployed()
            if do_eval:
                log.write(step=step, event="eval", wall_s=round(wall, 1), **evaluate(m))
            if do_export:
                export(run / "hilewm.safetensors", m)
            del m
            t_last = time.time()
        if step % a.ckpt_every == 0 or step == stop:
            save_ckpt()
    if step >= a.steps:
        finish_run(log, step, wall, run / "hilewm.safetensors", a.hilewm)


if __name__ == "__main__":
    main()
