"""Pieces shared by train_lewm.py and train_high.py: schedule, checkpoints, logs, the
`hilewm forward` check of an exported file."""
from __future__ import annotations

import json
import math
import os
import subprocess
import tempfile
import time
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from .export import load_model
from .reference import forward_all, random_inputs, rel_err


def warmup_cosine(total_steps: int, warmup_frac: float = 0.01):
    """LambdaLR factor: linear warmup over `warmup_frac` of the steps, then cosine to 0."""
    warm = max(1, int(round(warmup_frac * total_steps)))

    def f(step: int) -> float:
        if step < warm:
            return (step + 1) / warm
        t = (step - warm) / max(1, total_steps - warm)
        return 0.5 * (1.0 + math.cos(math.pi * min(1.0, t)))

    return f


def select_device(name: str, threads: int) -> torch.device:
    """The training device: a clear error when CUDA is asked for and absent; on CUDA, float32
    matmuls and convolutions run as TF32 (several times faster on tensor cores; the 10-bit
    mantissa is far below the noise of SGD, and exports and checks stay float32)."""
    torch.set_num_threads(threads)
    try:
        device = torch.device(name)
    except RuntimeError as e:
        raise SystemExit(f"--device {name}: {e}") from None
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise SystemExit(f"--device {name}: this torch sees no CUDA device")
        torch.backends.cuda.matmul.allow_tf32 = True
        torch.backends.cudnn.allow_tf32 = True
    return device


def atomic_torch_save(obj, path: Path) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    torch.save(obj, tmp)
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)


def atomic_export(save_fn, path: Path) -> None:
    """save_fn(tmp_path) writes the file; the rename makes it appear whole."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    save_fn(tmp)
    os.replace(tmp, path)


class JsonlLog:
    def __init__(self, path: Path, echo: bool = True):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.echo = echo

    def write(self, **rec) -> None:
        rec.setdefault("time", time.time())
        line = json.dumps(rec)
        with open(self.path, "a") as f:
            f.write(line + "\n")
        if self.echo:
            print(line, flush=True)


def truncate_log(path: Path, step: int) -> None:
    """On resume, drop log records of steps after the checkpoint (they will be redone)."""
    path = Path(path)
    if not path.exists():
        return
    keep = [l for l in path.read_text().splitlines() if l.strip() and json.loads(l).get("step", 0) <= step]
    path.write_text("".join(l + "\n" for l in keep))


def restore_schedule(state, opt, sched, run, log, **fields) -> tuple:
    """On resume, after the script has loaded its modules from `state`: the optimizer and LR
    schedule from the checkpoint, the log cut back to the checkpoint's step, a "resume" record
    (with `fields`). Returns (step, wall seconds so far)."""
    opt.load_state_dict(state["opt"])
    sched.load_state_dict(state["sched"])
    step, wall = state["step"], state["wall_s"]
    truncate_log(Path(run) / "log.jsonl", step)
    log.write(step=step, event="resume", wall_s=wall, **fields)
    return step, wall


def check_with_hilewm(path, hilewm: str, seed: int = 0, tol: float = 1e-4) -> dict:
    """Runs `hilewm forward` on the exported file and compares every output with the PyTorch
    twin loaded from the same file (f32 compute on the stored weights). Returns rel errors."""
    model = load_model(path, torch.float32)
    inputs = random_inputs(model.config, seed)
    ref = forward_all(model, inputs, torch.float32)
    with tempfile.TemporaryDirectory() as d:
        ip, op = Path(d) / "inputs.safetensors", Path(d) / "out.safetensors"
        save_file({k: v.contiguous() for k, v in inputs.items()}, str(ip))
        cmd = [hilewm, "forward", "--weights", str(path), "--inputs", str(ip), "--out", str(op), "--threads", "1"]
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed: {r.stderr.strip()}")
        got = load_file(str(op))
    errs = {}
    for k, v in ref.items():
        if k not in got:
            raise RuntimeError(f"hilewm forward wrote no '{k}'")
        errs[k] = rel_err(got[k], v)
    errs["ok"] = all(e <= tol for e in errs.values())
    return errs


def finish_run(log, step: int, wall: float, export, hilewm) -> None:
    """The end of a finished schedule: the `hilewm forward` check of the final export (when a
    binary is given; a disagreement stops with an error), then the `done` record."""
    if hilewm:
        errs = check_with_hilewm(export, hilewm)
        log.write(step=step, event="hilewm_forward_check", **errs)
        if not errs["ok"]:
            raise SystemExit(f"hilewm forward disagrees with PyTorch: {errs}")
    log.write(step=step, event="done", wall_s=round(wall, 1))


def _bn_layers(module):
    return [m for m in module.modules() if isinstance(m, torch.nn.BatchNorm1d)]


@torch.no_grad()
def recalibrate_bn(model, stages) -> None:
    """Replaces BatchNorm running statistics with the exact averages of the batch statistics the
    final weights produce. `stages` is a list of (module, forward) in dependency order: each
    stage's BatchNorms are reset and average over every `forward()` call while everything else
    stays in eval mode (so later stages see the recalibrated earlier ones).

    Why: with few optimizer steps the weights move faster than the momentum-0.1 running averages
    follow, and the exported (eval-mode) model then sees latents shifted by the lag."""
    was = model.training
    model.eval()
    for module, forward in stages:
        bns = _bn_layers(module)
        for bn in bns:
            bn.reset_running_stats()
            bn.momentum = None  # cumulative average
            bn.train()
        forward()
        for bn in bns:
            bn.momentum = 0.1
            bn.eval()
    model.train(was)


def recalibrate_lewm(model, batches) -> None:
    """batches: list of (frames [B,4,3,H,W] normalized, action tokens [B,4,A])."""
    def proj():
        for fr, _ in batches:
            model.encode_normalized(fr.flatten(0, 1))

    def pred():
        for fr, act in batches:
            b, t = fr.shape[:2]
            emb = model.encode_normalized(fr.flatten(0, 1)).view(b, t, -1)
            model.predict(emb[:, :-1], model.action_encoder(act)[:, :-1])

    recalibrate_bn(model, [(model.projector, proj), (model.low_pred_proj_module, pred)])


def resume_args(a, parser, run, ckpt_path):
    """The run's arguments and checkpoint state (None for a fresh run).

    With --resume, what to train comes from the checkpoint (arguments added since take their
    defaults; --reschedule-steps may change the total), how to run from this invocation.
    Without it, an existing checkpoint is an error rather than silently overwritten.
    """
    import argparse

    if not a.resume:
        if ckpt_path.exists():
            raise SystemExit(f"{ckpt_path} exists: pass --resume to continue it or choose another --run")
        return a, None
    if not ckpt_path.exists():
        raise SystemExit(f"--resume: {ckpt_path} does not exist")
    state = torch.load(ckpt_path, map_location="cpu", weights_only=False)
    saved = {**vars(parser().parse_args(["--run", str(run)])), **state["args"]}
    if a.reschedule_steps is not None:
        if a.reschedule_steps < state["step"]:
            raise SystemExit(f"--reschedule-steps {a.reschedule_steps} is before the checkpoint's step {state['step']}")
        saved["steps"] = a.reschedule_steps
    for k in ("device", "threads", "hilewm", "max_steps_now", "log_every", "export_every", "ckpt_every", "reschedule_steps"):
        saved[k] = getattr(a, k)
    return argparse.Namespace(**saved), state


def add_run_args(p) -> None:
    """The arguments both training scripts share: seed and device, the cadence of logs,
    held-out evaluations, checkpoints and exports, the `hilewm forward` check, and schedule
    control across sittings."""
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu", help="cpu | cuda")
    p.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    p.add_argument("--log-every", type=int, default=10)
    p.add_argument("--eval-every", type=int, default=100, help="held-out evaluation every N steps")
    p.add_argument("--eval-clips", type=int, default=512)
    p.add_argument("--ckpt-every", type=int, default=50)
    p.add_argument("--export-every", type=int, default=200)
    p.add_argument("--export-dtype", default="f32", choices=["f32", "f16", "bf16"])
    p.add_argument("--hilewm", help="hilewm binary: check the final export with `hilewm forward`")
    p.add_argument("--reschedule-steps", type=int, default=None,
                   help="with --resume: change the total steps (the cosine then ends there; logged)")
    p.add_argument("--max-steps-now", type=int, default=None,
                   help="stop after this step (the schedule still spans --steps; resume later)")
