"""stable-worldmodel 0.1.1's own loop (World.evaluate + WorldModelPolicy, its pymunk PushT)
with its own PyTorch CEMSolver on a PyTorch LeWM built from the shipped weights (fp32), against
hilewm.swm.CEMSolver on the same weights: same env, episodes, seed and budget. Prints the time
per plan (one batched solve of every env that replans) and the success rate of each.

Not in CI (the venv is ~3 GB: torch, torchvision, the env extras). Run it in the venv that
scripts/swm_client.sh makes, at low priority on a shared machine:
    VENV/bin/python scripts/swm_cem_vs_torch.py [--envs 4] [--steps 50] [--samples 100] [--iterations 10] [--threads 1]
The PyTorch model is train/hilewm_train's twin of the Rust model (the parity tests hold them
equal), wrapped as stable-worldmodel's Costable: `get_cost(info_dict, action_candidates)`
encodes the frames once per solve (the info_dict is the same object every iteration) and
scores candidates by the terminal latent distance, as hilewm does.
"""
import argparse
import contextlib
import io
from importlib.metadata import version
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "train"))

import stable_worldmodel as swm  # noqa: E402
from stable_worldmodel.policy import PlanConfig, WorldModelPolicy  # noqa: E402
from stable_worldmodel.solver import CEMSolver as TorchCEMSolver  # noqa: E402

import hilewm  # noqa: E402
import hilewm.swm  # noqa: E402
from hilewm_train.export import load_lewm  # noqa: E402


def last_frames(x):
    """An expanded info_dict entry [B, N, (T,) H, W, 3] -> the first sample's last frame [B, H, W, 3]."""
    x = torch.as_tensor(np.asarray(x) if not torch.is_tensor(x) else x)[:, 0]
    return x[:, -1] if x.ndim == 5 else x


class TorchLeWM:
    """The shipped LeWM in PyTorch as a stable-worldmodel Costable."""

    def __init__(self, path):
        self.model = load_lewm(path, "weights")
        self._info, self._latents = None, None

    def parameters(self):
        return self.model.parameters()

    @torch.inference_mode()
    def get_cost(self, info_dict, action_candidates):
        if info_dict is not self._info:
            pixels, goal = last_frames(info_dict["pixels"]), last_frames(info_dict["goal"])
            self._latents = self.model.encode_pixels(pixels), self.model.encode_pixels(goal)
            self._info = info_dict
        ctx, goal = self._latents
        return self.model.low_cost(ctx, goal, action_candidates.float())

    criterion = get_cost


def run(name, solver, args, image_size, scaler):
    """One World.evaluate with `solver`; every solve timed."""
    times = []
    inner = solver.solve

    def timed(info_dict, init_action=None):
        t = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):  # stable-worldmodel's CEM prints every solve
            out = inner(info_dict, init_action)
        times.append(time.perf_counter() - t)
        return out

    solver.solve = timed
    cfg = PlanConfig(horizon=args.horizon, receding_horizon=1, action_block=5)
    world = swm.World("swm/PushT-v1", num_envs=args.envs, image_shape=(image_size, image_size), max_episode_steps=args.steps)
    # Both solvers return z-scored actions; the policy turns them back into env units.
    world.set_policy(WorldModelPolicy(solver, cfg, process={"action": scaler}))
    t0 = time.perf_counter()
    result = world.evaluate(episodes=args.envs, seed=args.seed)
    wall = time.perf_counter() - t0
    print(f"{name}: {len(times)} plans of {args.envs} envs, {np.mean(times):.3f} s per plan (median {np.median(times):.3f}), "
          f"{wall:.1f} s in all, success {result['success_rate']:.0f} %", flush=True)
    return np.mean(times), result["success_rate"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, default=4)
    ap.add_argument("--steps", type=int, default=50, help="max_episode_steps")
    ap.add_argument("--samples", type=int, default=100)
    ap.add_argument("--iterations", type=int, default=10)
    ap.add_argument("--topk", type=int, default=10)
    ap.add_argument("--horizon", type=int, default=5, help="plan horizon in blocks of 5 env steps")
    ap.add_argument("--seed", type=int, default=0)
    # One thread each by default: on a shared machine torch's OpenMP threads spin-wait on each
    # other (a 40-candidate cost call took 34 s on 2 threads, 0.5 s on 1, at load 10 on 2 cores).
    ap.add_argument("--threads", type=int, default=1, help="threads of torch and of hilewm's CPU backend")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    weights = hilewm.shipped("lewm.safetensors")
    budget = dict(num_samples=args.samples, n_steps=args.iterations, topk=args.topk, seed=args.seed)
    print(f"torch {torch.__version__} ({torch.get_num_threads()} threads), stable-worldmodel {version('stable-worldmodel')}, "
          f"CEM {args.samples} samples x {args.iterations} iterations, top {args.topk}, horizon {args.horizon}; "
          f"{args.envs} episodes of {args.steps} steps, seed {args.seed}", flush=True)
    model = hilewm.load(weights, threads=args.threads)
    scaler = hilewm.swm.ActionScaler(model)
    run("stable-worldmodel CEMSolver + PyTorch LeWM (fp32)", TorchCEMSolver(TorchLeWM(weights), batch_size=args.envs, **budget), args,
        model.image_size, scaler)
    run("hilewm.swm.CEMSolver (CPU backend, f32)", hilewm.swm.CEMSolver(model=model, **budget), args, model.image_size, scaler)


if __name__ == "__main__":
    main()
