"""stable-worldmodel 0.1.1's own loop (World.evaluate + WorldModelPolicy, its pymunk PushT)
with its own PyTorch CEMSolver on a PyTorch LeWM built from the shipped weights (fp32), against
hilewm.swm.CEMSolver on the same weights: same env, episodes, seed and budget. Prints the time
per plan (one batched solve of every env that replans) and the success rate of each.

Not in CI (the venv is ~3 GB: torch, torchvision, the env extras). Run it in the venv that
scripts/swm_client.sh makes, at low priority on a shared machine:
    VENV/bin/python scripts/swm_cem_vs_torch.py [--envs 4] [--steps 50] [--samples 100] [--iterations 10] [--threads 1]
        [--heldout [--offset 25] [--renderer hilewm]]   # dataset goals, see --help
The PyTorch model is train/hilewm_train's twin of the Rust model (the parity tests hold them
equal), wrapped as stable-worldmodel's Costable: `get_cost(info_dict, action_candidates)`
encodes the frames once per solve (the info_dict is the same object every iteration) and
scores candidates by the terminal latent distance, as hilewm does.
"""
import argparse
import contextlib
from functools import partial
import io
import json
from importlib.metadata import version
import sys
import time
from pathlib import Path

import gymnasium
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


class HilewmFrames(gymnasium.Wrapper):
    """Draws the pymunk env's state with hilewm's renderer, the frames the shipped model was
    trained on (stable-worldmodel's own frames differ by about 2 / 255 a pixel, which moves the
    model's latents by about as much as 25 steps of the task do). Physics, goals, the success
    test and the loop stay stable-worldmodel's."""

    def __init__(self, env, size):
        super().__init__(env)
        self.pusht = hilewm.PushT(1, image_size=size)

    def render(self):
        self.pusht.set_state(np.asarray(self.env.unwrapped._get_obs(), dtype=np.float64)[None, :7])
        return self.pusht.render()[0]


class HeldoutGoals:
    """stable-worldmodel's dataset interface (`column_names`, `load_chunk`) over hilewm's shipped
    held-out trajectories, for `World.evaluate(dataset=...)`: an episode is named by its start
    row and its goal is the state `goal_offset` rows later. The frames are drawn by
    stable-worldmodel's own PushT renderer at the dataset's states, drawn as its reset draws
    a goal frame, resized as its MegaWrapper resizes observations, so start, goal and the env's frames share
    one renderer."""

    column_names = ["pixels", "state"]

    def __init__(self, path, image_size, renderer):
        from PIL import Image
        from safetensors.numpy import load_file

        self.states = load_file(str(path))["state"].astype(np.float64)
        self.env = gymnasium.make("swm/PushT-v1", render_mode="rgb_array")
        if renderer == "hilewm":
            self.env = HilewmFrames(self.env, image_size)
        self.env.reset(seed=0)
        self.size, self.Image = image_size, Image

    def frame(self, state):
        # As the env's own reset draws its goal frame: set the state (one physics step) and render.
        u = self.env.unwrapped
        u._set_state(state)
        img = self.Image.fromarray(self.env.render()).resize((self.size, self.size), self.Image.BILINEAR)
        return torch.from_numpy(np.array(img)).permute(2, 0, 1)

    def load_chunk(self, rows, starts, ends):
        out = []
        for row, a, b in zip(rows, starts, ends):
            s = self.states[[row + a, row + b - 1]]  # only the first and last rows are read
            out.append({"state": torch.from_numpy(s), "pixels": torch.stack([self.frame(x) for x in s])})
        return out


# Each env starts from the dataset state and is judged against the goal state.
SET_STATES = [{"method": "_set_state", "args": {"state": {"value": "state", "in_dataset": True}}},
              {"method": "_set_goal_state", "args": {"goal_state": {"value": "goal_state", "in_dataset": True}}}]


def heldout_starts(results, n):
    """The first n start rows of the shipped table's flat d = 25 cell (seed 42) and its records."""
    for line in open(results):
        r = json.loads(line)
        if r.get("key", "").startswith("flat-d25-s42"):
            return r["result"]["records"][:n]
    raise SystemExit(f"{results}: no flat-d25-s42 cell")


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
    frames = [partial(HilewmFrames, size=image_size)] if args.renderer == "hilewm" else []
    world = swm.World("swm/PushT-v1", num_envs=args.envs, image_shape=(image_size, image_size), max_episode_steps=args.steps,
                      pre_wrappers=frames)
    # Both solvers return z-scored actions; the policy turns them back into env units.
    world.set_policy(WorldModelPolicy(solver, cfg, process={"action": scaler}))
    t0 = time.perf_counter()
    if args.heldout:
        result = world.evaluate(dataset=args.goals, episodes_idx=[r["start_row"] for r in args.records],
                                start_steps=[0] * args.envs, goal_offset=args.offset, eval_budget=2 * args.offset,
                                callables=SET_STATES)
    else:
        result = world.evaluate(episodes=args.envs, seed=args.seed)
    wall = time.perf_counter() - t0
    solved = "".join("1" if x else "0" for x in result["episode_successes"])
    print(f"{name}: {len(times)} plans of {args.envs} envs, {np.mean(times):.3f} s per plan (median {np.median(times):.3f}), "
          f"{wall:.1f} s in all, success {result['success_rate']:.0f} % (episodes {solved})", flush=True)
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
    ap.add_argument("--heldout", action="store_true",
                    help="dataset goals: --envs held-out episodes of the shipped table's flat d = 25 cell "
                         "(start rows from results/pusht/best-s42.jsonl), goal --offset rows on, budget 2 x offset steps")
    ap.add_argument("--offset", type=int, default=25, help="goal offset d with --heldout")
    ap.add_argument("--renderer", choices=["swm", "hilewm"], default="swm",
                    help="who draws the frames: stable-worldmodel's pymunk renderer, or hilewm's (the model's training frames)")
    args = ap.parse_args()
    root = Path(__file__).resolve().parents[1]
    if args.heldout:
        args.records = heldout_starts(root / "results/pusht/best-s42.jsonl", args.envs)
        hits = "".join("1" if r["success"] else "0" for r in args.records)
        print(f"hilewm eval's flat d = 25 cell (CEM 300 x 30) on these episodes: {hits}", flush=True)
    torch.set_num_threads(args.threads)
    weights = hilewm.shipped("lewm.safetensors")
    budget = dict(num_samples=args.samples, n_steps=args.iterations, topk=args.topk, seed=args.seed)
    print(f"torch {torch.__version__} ({torch.get_num_threads()} threads), stable-worldmodel {version('stable-worldmodel')}, "
          f"CEM {args.samples} samples x {args.iterations} iterations, top {args.topk}, horizon {args.horizon}; "
          f"{args.envs} episodes of {args.steps} steps, seed {args.seed}", flush=True)
    model = hilewm.load(weights, threads=args.threads)
    scaler = hilewm.swm.ActionScaler(model)
    if args.heldout:
        args.goals = HeldoutGoals(root / "weights/pusht/trajectories-heldout.safetensors", model.image_size, args.renderer)
    run("stable-worldmodel CEMSolver + PyTorch LeWM (fp32)", TorchCEMSolver(TorchLeWM(weights), batch_size=args.envs, **budget), args,
        model.image_size, scaler)
    run("hilewm.swm.CEMSolver (CPU backend, f32)", hilewm.swm.CEMSolver(model=model, **budget), args, model.image_size, scaler)


if __name__ == "__main__":
    main()
