"""Item 4's entries (the env, the evaluator and the planner), thin over the native wrappers of
python/src/library.rs: kept in this file so they follow the library's driver entries."""
import json
import os

import numpy as np

from . import WorldModel, _checks, shipped
from ._hilewm import PushT as _PushT
from ._hilewm import Planner as _Planner
from ._hilewm import evaluate as _evaluate

__all__ = ["PushT", "evaluate", "Planner"]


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
    text = _evaluate(model._m, variant, preset, _sets(overrides), episodes, seed, *_data(dataset, bank))
    return json.loads(text)


def _data(dataset, bank):
    """The trajectory files of a cell's episodes and its macro bank: the shipped held-out
    episodes and training-split bank unless given, as `hilewm eval` takes them."""
    dataset = os.fspath(dataset) if dataset is not None else shipped("trajectories-heldout.safetensors")
    if bank is None and dataset == shipped("trajectories-heldout.safetensors"):
        bank = shipped("trajectories-train.safetensors")
    return dataset, os.fspath(bank) if bank is not None else None


def _seed(v):
    if v is not None and (not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 0):
        raise ValueError(f"seed: expected None or an int >= 0, got {v!r}")
    return None if v is None else int(v)


class Planner:
    """One evaluation cell's planner (`variant` flat, hilewm, hilewm-c or oracle of `preset`
    with `overrides`, as `hilewm eval` builds it) for the caller's own env loop. It keeps each
    env's receding-horizon state: buffered actions, warm starts, the current subgoal.

    `weights` a model file or a `hilewm.WorldModel` (None: the shipped LeWM for flat, the
    shipped Hi-LeWM otherwise); `seed` the cell's seed (its random streams); `dataset` gives
    the action statistics when the model file has none and `bank` the hilewm-c macro bank
    (defaults as `evaluate`'s). Per episode batch: `reset(goals)`, then per env step
    `act(frames)` -> actions [E, 2] in env units; frames are encoded only on the steps that
    plan (`needs_observation`), so a loop may render only then."""

    def __init__(self, variant, preset="pusht-d50", overrides=None, weights=None, *, seed=None, dataset=None, bank=None,
                 backend="cpu", precision="f32", threads=None):
        if isinstance(weights, WorldModel):
            self.model = weights
        else:
            from . import load
            if weights is None:
                weights = shipped("lewm.safetensors" if variant == "flat" else "hilewm.safetensors")
            self.model = load(weights, backend=backend, precision=precision, threads=threads)
        self._p = _Planner(self.model._m, variant, preset, _sets(overrides), _seed(seed), *_data(dataset, bank))
        self.config = json.loads(self._p.config)
        self.variant = self.config["variant"]

    def __repr__(self):
        return f"hilewm.Planner({self.variant!r}, model={self.model.path!r}, envs={self.n_envs})"

    @property
    def n_envs(self):
        """Envs of the current batch (0 before the first reset)."""
        b = self._p.batch()
        return 0 if b is None else b[0]

    @property
    def step(self):
        """The env step the next `act` is for (0 after a reset)."""
        b = self._p.batch()
        return 0 if b is None else b[1]

    @property
    def needs_observation(self):
        """Whether the next `act` plans (and so encodes the observation it is given)."""
        return self._p.needs_observation()

    def counts(self):
        """Planning work since the reset: solves and candidate steps scored per level."""
        return dict(zip(("low_solves", "high_solves", "low_rollout_steps", "high_rollout_steps"), self._p.counts()))

    def _latents(self, name, x, rows=None):
        """uint8 frames [E, H, W, 3] (encoded) or float latents [E, D]."""
        x = _checks._array(name, x)
        if x.dtype == np.uint8:
            z = self.model.encode(_checks.pixels(name, x, self.model.image_size))
        else:
            z = _checks.floats(name, x, "[E, D] latents or uint8 frames [E, H, W, 3]", 2, {1: self.model.latent_dim})
        if rows is not None and z.shape[0] != rows:
            raise ValueError(f"{name}: expected {rows} rows (one per env), got {z.shape[0]}")
        return z

    def reset(self, goals, ids=None, waypoints=None):
        """Starts a batch of episodes toward `goals` (frames or latents, one per env). `ids`
        (default 0..E-1) key each env's random streams, as an episode's position in its cell
        does in `eval`; `waypoints` the oracle's stage targets, one frames / latents batch
        per stage."""
        g = self._latents("goals", goals)
        ids = list(range(g.shape[0])) if ids is None else [int(i) for i in ids]
        if waypoints is not None:
            waypoints = [self._latents(f"waypoints[{k}]", w, g.shape[0]) for k, w in enumerate(waypoints)]
        self._p.reset(g, ids, waypoints)

    def act(self, observation=None):
        """The env actions [E, 2] (env units, not clipped) of the next step; `observation` the
        envs' current frames (or latents) when `needs_observation`, else ignored (may be None)."""
        if observation is not None and self._p.needs_observation():
            observation = self._latents("observation", observation, self.n_envs)
        else:
            observation = None
        return self._p.act(observation)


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
