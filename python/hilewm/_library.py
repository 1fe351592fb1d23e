"""Item 4's entries (the env and the evaluator), thin over the native wrappers of
python/src/library.rs: kept in this file so they follow the library's driver entries."""
import json
import os

import numpy as np

from . import WorldModel, _checks, shipped
from ._hilewm import PushT as _PushT
from ._hilewm import evaluate as _evaluate

__all__ = ["PushT", "evaluate"]


def _sets(overrides):
    """{"low.cem.samples": 64} or ["low.cem.samples=64"] -> `--set` strings."""
    if overrides is None:
        return []
    if isinstance(overrides, dict):
        # JSON numbers, booleans and strings are TOML values too
        return [f"{k}={json.dumps(v)}" for k, v in overrides.items()]
    if isinstance(overrides, (list, tuple)) and all(isinstance(s, str) for s in overrides):
        return list(overrides)
    raise TypeError(f"overrides: expected a dict of field -> value or a list of 'field=value' strings, got {type(overrides).__name__}")


def evaluate(model, variant, preset="pusht-d50", overrides=None, episodes=None, seed=None, dataset=None, bank=None):
    """One evaluation cell, as `hilewm eval --variant V --preset P --set ... --episodes N
    --seeds S` runs it: returns its record as the results files hold it (`config`, per-episode
    `records`, `summary`, `setup_seconds`). `dataset` / `bank` default to the shipped held-out
    episodes and the training split's macro bank."""
    if not isinstance(model, WorldModel):
        raise TypeError(f"model: expected a hilewm.WorldModel (hilewm.load(...)), got {type(model).__name__}")
    for name, v in (("episodes", episodes), ("seed", seed)):
        if v is not None and (not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < (1 if name == "episodes" else 0)):
            raise ValueError(f"{name}: expected None or an int >= {1 if name == 'episodes' else 0}, got {v!r}")
    dataset = os.fspath(dataset) if dataset is not None else shipped("trajectories-heldout.safetensors")
    if bank is None and dataset == shipped("trajectories-heldout.safetensors"):
        bank = shipped("trajectories-train.safetensors")
    bank = os.fspath(bank) if bank is not None else None
    text = _evaluate(model._m, variant, preset, _sets(overrides), episodes, seed, dataset, bank)
    return json.loads(text)


class PushT:
    """`n` rapier2d PushT envs stepped together. States are float64 [n, 7] (agent x, y, block
    x, y, angle, agent vx, vy; world pixels, y down); actions float32 [n, 2] agent targets in
    env units; frames uint8 [n, image_size, image_size, 3]."""

    def __init__(self, n, image_size=224):
        if not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n: expected an int >= 1 envs, got {n!r}")
        self._e = _PushT(int(n), int(image_size))
        self.n, self.image_size = int(n), int(image_size)

    def __len__(self):
        return self.n

    def reset(self, seeds):
        """Random starts (one seed per env, or one int for seeds s, s+1, ...) -> states."""
        if isinstance(seeds, (int, np.integer)):
            seeds = [int(seeds) + i for i in range(self.n)]
        return self._e.reset([int(s) for s in seeds])

    def set_state(self, states):
        self._e.set_state(_states("states", states, self.n))

    def state(self):
        return self._e.state()

    def step(self, actions):
        return self._e.step(_checks.floats("actions", actions, "[n, 2]", 2, {0: self.n, 1: 2}))

    def render(self):
        return self._e.render()

    def is_success(self, goals):
        """The success test of each env's current state against goal states [n, 7]."""
        return np.array(self._e.is_success(_states("goals", goals, self.n)))


def _states(name, x, n):
    return _checks.floats(name, x, "[n, 7]", 2, {0: n, 1: 7}, dtype=np.float64)
