"""The real client: stable-worldmodel 0.1.1 (from PyPI) drives hilewm.swm.CEMSolver through
its own WorldModelPolicy on its own (pymunk) PushT, with the shipped LeWM, for a short episode.

Needs a venv with stable-worldmodel 0.1.1, its env extras and the hilewm wheel (torch and
torchvision come with it, ~3 GB): scripts/swm_client.sh makes one and runs this. What it
checks: the policy accepts the solver (its runtime Solver protocol assert), every env step
gets finite actions of the env's shape, and every replan is one batched hilewm solve.
"""
import sys
import time

import numpy as np
import stable_worldmodel as swm
from stable_worldmodel.policy import PlanConfig, WorldModelPolicy
from stable_worldmodel.solver import Solver

import hilewm
import hilewm.swm

ENVS, STEPS = 2, 10

model = hilewm.load(hilewm.shipped("lewm.safetensors"))
solver = hilewm.swm.CEMSolver(model=model, num_samples=64, n_steps=5, topk=8, seed=0)
assert isinstance(solver, Solver), "hilewm.swm.CEMSolver must satisfy stable-worldmodel's Solver protocol"

# LeWM plans blocks of 5 env steps (A = 5 x 2); no image transform: hilewm encodes raw frames.
cfg = PlanConfig(horizon=5, receding_horizon=1, action_block=5)
# The solver's actions are z-scored by the model's action statistics: the policy's action
# process turns them back into env units before each env step.
policy = WorldModelPolicy(solver, cfg, process={"action": hilewm.swm.ActionScaler(model)})
world = swm.World("swm/PushT-v1", num_envs=ENVS, image_shape=(model.image_size, model.image_size),
                  max_episode_steps=STEPS)
world.set_policy(policy)

solves = []
inner = solver.solve


def timed(info_dict, init_action=None):
    t = time.perf_counter()
    out = inner(info_dict, init_action)
    actions = np.asarray(out["actions"])
    assert actions.shape[1:] == (cfg.horizon, solver.action_dim) and np.isfinite(actions).all(), actions.shape
    solves.append(time.perf_counter() - t)
    return out


solver.solve = timed
t0 = time.perf_counter()
# stable-worldmodel's own loop: reset, WorldModelPolicy.get_action, env steps, its success test
result = world.evaluate(episodes=ENVS, seed=0)
print(f"stable-worldmodel 0.1.1 World.evaluate + WorldModelPolicy + hilewm.swm.CEMSolver (shipped LeWM, "
      f"{solver.num_samples} samples x {solver.n_steps} iterations): {ENVS} episodes of {STEPS} steps in "
      f"{time.perf_counter() - t0:.1f} s, {len(solves)} batched solves of {ENVS} envs, {np.mean(solves):.3f} s per solve, "
      f"success {result['success_rate']:.0f} %")
assert len(solves) >= STEPS // (cfg.receding_horizon * cfg.action_block), len(solves)
