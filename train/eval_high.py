#!/usr/bin/env python3
"""Held-out next-waypoint error of any Hi-LeWM file on a train_high.py run's own evaluation.

The same held-out clips, waypoints and measure as the run's `eval` log lines (next-waypoint MSE
beside predicting "no change", `val_loss_over_copy`), so a model trained elsewhere (the shipped
high level) and the run's checkpoints compare on the same data. The run's cached latents are
reused; the model's encoder must be the run's (checked), since the clips are its latents.

    python train/eval_high.py --run /work/runs/high-x --weights weights/pusht/hilewm.safetensors
    python train/eval_high.py --run /work/runs/high-x --weights W --bn-recal-batches 16   # as the run deploys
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
from hilewm_train.training import select_device  # noqa: E402
from train_high import clip_sets, eval_indices, freeze_low, heldout_error, make_tau_for, recalibrated  # noqa: E402


def same_encoder(model, lewm) -> list[str]:
    """Names of the encoder and projector tensors where the two models differ."""
    bad = []
    for name in ("encoder", "projector"):
        a, b = getattr(model, name).state_dict(), getattr(lewm, name).state_dict()
        bad += [f"{name}.{k}" for k in a if k not in b or not torch.equal(a[k].float(), b[k].float())]
    return bad


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", required=True, help="a train_high.py run folder (args.json, latents.pt)")
    p.add_argument("--weights", required=True, help="a Hi-LeWM file (a split high level loads its low level)")
    p.add_argument("--bn-recal-batches", type=int, default=0,
                   help="recompute high_pred_proj's BatchNorm statistics over this many of the run's training batches first "
                        "(the run's own evaluations do, with its --bn-recal-batches); 0: as the file has them")
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args(argv)
    run = Path(a.run)
    args = argparse.Namespace(**json.loads((run / "args.json").read_text()))
    device = select_device("cpu", a.threads)
    model = load_model(a.weights, torch.float32).to(device)
    if model.config.high is None:
        raise SystemExit(f"{a.weights}: not a Hi-LeWM file (no high level)")
    if model.config.action_stats is None:
        raise SystemExit(f"{a.weights}: no action_stats in its config")
    differ = same_encoder(model, load_model(args.lewm, torch.float32))
    if differ:
        raise SystemExit(f"{a.weights}: its encoder is not the run's ({args.lewm}), so the run's latents are not its own: {differ[:3]}")
    freeze_low(model)
    data = PushTData(args.data)
    train_eps, held_eps = data.split(args.heldout_episodes)
    lat = torch.load(run / "latents.pt", weights_only=False)
    train_s, held_s = clip_sets(lat, data, train_eps + held_eps, model.config.action_stats, args.phases, model.config.frameskip)
    tau_for = make_tau_for(args.waypoints)
    m = recalibrated(model, train_s, tau_for, args.batch, args.seed, a.bn_recal_batches, device)
    out = heldout_error(m, held_s, eval_indices(held_s, args.seed, args.eval_clips), tau_for, args.batch, device)
    print(json.dumps({"weights": str(a.weights), "run": str(run), "bn_recal_batches": a.bn_recal_batches, **out}))


if __name__ == "__main__":
    main()
