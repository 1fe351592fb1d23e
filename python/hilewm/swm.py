"""Drop-in stable-worldmodel solvers: `CEMSolver`, `ICEMSolver`, `MPPISolver`, and
`EmpiricalMacroSolver` (Hi-LeWM-C: the high level planned from the empirical macro bank, the
low level by CEM toward its first subgoal).

They satisfy stable-worldmodel's `Solver` protocol (0.1.1: `configure(*, action_space, n_envs,
config)`, `action_dim`, `n_envs`, `horizon`, `solve(info_dict, init_action=None)`) and take its
constructor names, so `WorldModelPolicy(hilewm.swm.CEMSolver(...), PlanConfig(...))` runs them
unmodified. Unlike stable-worldmodel's own solvers they plan every env in one batched Rust call
(`batch_size` and `device` are accepted and ignored) and score with a hilewm world model:
`model=` (0.1.1) or `cost=` (newer releases) takes a `hilewm.WorldModel` or a weights path,
`weights=` a path; none of them gives the shipped PushT model.

`info_dict` must hold `pixels` and `goal`: uint8 RGB frames [E, H, W, 3] or [E, T, H, W, 3]
(the last frame is used; channel-first [.., 3, H, W] is accepted too) at the encoder's image
size, as numpy arrays or torch tensors; so give `WorldModelPolicy` no image `transform`. The
candidates are normalized action blocks, as stable-worldmodel's LeWM scores them. This module
does not import stable-worldmodel or torch; `actions` come back as a torch tensor when torch
is importable (WorldModelPolicy slices and reshapes them as tensors), else numpy.
"""
import json
import os

import numpy as np

from . import WorldModel, _checks, load

__all__ = ["CEMSolver", "ICEMSolver", "MPPISolver", "EmpiricalMacroSolver", "ActionScaler"]


class ActionScaler:
    """The model's action normalization as stable-worldmodel's `Transformable`: give it to
    `WorldModelPolicy(solver, config, process={"action": ActionScaler(model)})`. The solvers
    return normalized actions (the model's `action_stats` z-score, what its action encoder
    reads); the policy's `inverse_transform` turns each env action back into env units before
    `env.step`, as it does with the dataset scaler of stable-worldmodel's own LeWM. Without it
    the env receives z-scores, about 1 / std (here ~6.6) times too large."""

    def __init__(self, model):
        if not isinstance(model, WorldModel):
            raise TypeError(f"model: expected a hilewm.WorldModel, got {type(model).__name__}")
        stats = model.config.get("action_stats")
        if not stats:
            raise ValueError("model: its config has no action_stats, so its actions are not normalized "
                             "(give WorldModelPolicy no action process)")
        self.mean = np.asarray(stats["mean"], dtype=np.float64)
        self.std = np.asarray(stats["std"], dtype=np.float64)

    def _width(self, name, x):
        x = np.asarray(x, dtype=np.float64)
        if x.shape[-1:] != self.mean.shape:
            raise ValueError(f"{name}: expected actions [..., {self.mean.shape[0]}], got shape {x.shape}")
        return x

    def transform(self, x):
        """Env-unit actions [..., A] -> normalized."""
        return ((self._width("transform", x) - self.mean) / self.std).astype(np.float32)

    def inverse_transform(self, x):
        """Normalized actions [..., A] -> env units."""
        return (self._width("inverse_transform", x) * self.std + self.mean).astype(np.float32)


def _world_model(model, cost, weights, backend, threads):
    given = [(n, v) for n, v in (("model", model), ("cost", cost), ("weights", weights)) if v is not None]
    if len(given) > 1:
        raise TypeError(f"give one of model=, cost= or weights=, got {', '.join(n for n, _ in given)}")
    if not given:
        return load(backend=backend, threads=threads)
    name, v = given[0]
    if isinstance(v, WorldModel):
        return v
    if isinstance(v, (str, os.PathLike)):
        return load(v, backend=backend, threads=threads)
    raise TypeError(f"{name}: expected a hilewm.WorldModel or a weights path, got {type(v).__name__} "
                    "(stable-worldmodel's PyTorch models run with its own solvers)")


def _frames(name, x, size):
    """info_dict frames as uint8 [E, H, W, 3]: the last of a history, channels last."""
    x = _checks._array(name, x)
    if x.ndim == 5:
        x = x[:, -1]
    if x.ndim == 4 and x.shape[1] == 3 and x.shape[-1] != 3:
        x = np.moveaxis(x, 1, -1)
    if x.dtype != np.uint8:
        raise TypeError(f"{name}: expected uint8 RGB frames [E, (T,) H, W, 3], got dtype {x.dtype} "
                        "(give WorldModelPolicy no image transform: hilewm encodes raw frames)")
    return _checks.pixels(name, x, size)


class _Solver:
    _kind = None

    def __init__(self, model=None, batch_size=1, num_samples=300, var_scale=1.0, n_steps=30, topk=30,
                 device="cpu", seed=1234, callbacks=None, *, cost=None, weights=None, backend="cpu", threads=None):
        if callbacks:
            raise ValueError("callbacks: hilewm solvers run their iterations in Rust and take no callbacks, got "
                             f"{len(callbacks)}")
        for name, v in (("num_samples", num_samples), ("n_steps", n_steps), ("topk", topk), ("batch_size", batch_size)):
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name}: expected an int >= 1, got {v!r}")
        if not 2 <= topk <= num_samples:
            raise ValueError(f"topk: expected 2 to num_samples ({num_samples}) elites, got {topk!r}")
        if not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed: expected an int >= 0, got {seed!r}")
        self.model = _world_model(model, cost, weights, backend, threads)
        self.batch_size, self.device, self.seed = batch_size, device, int(seed)
        self.num_samples, self.var_scale, self.n_steps, self.topk = int(num_samples), float(var_scale), int(n_steps), int(topk)
        self._native = None
        self._configured = False
        # 0 until configure: the protocol's properties must not raise (on Python < 3.12 a
        # runtime_checkable isinstance calls them, and an AttributeError reads as "missing").
        self._n_envs = self._action_dim = 0
        self._config_obj = None

    def _config(self):
        raise NotImplementedError

    def _bounds(self, action_space, block):
        return None

    def _add_high(self, native):
        pass

    def configure(self, *, action_space, n_envs, config):
        """As stable-worldmodel's: the per-step action width times `config.action_block` must be
        the model's action-block width."""
        from ._hilewm import Solver

        shape = getattr(action_space, "shape", None)
        if shape is None or len(shape) < 2:
            raise ValueError(f"action_space: expected a batched space of shape (n_envs, dim), got shape {shape}")
        block = int(getattr(config, "action_block", 1))
        self._n_envs, self._config_obj = int(n_envs), config
        self._action_dim = int(np.prod(shape[1:])) * block
        if self._action_dim != self.model.block_dim:
            raise ValueError(f"action_space x config.action_block: {int(np.prod(shape[1:]))} x {block} = "
                             f"{self._action_dim} action values per step, the model expects {self.model.block_dim}")
        if self._native is None:
            # Once per solver: a later configure restarts the streams and warm starts only, so
            # the empirical solver's bank is built once.
            native = Solver(self._kind, json.dumps(self._config()), self.seed)
            self._add_high(native)
            self._native = native
        self._native.configure(self._n_envs, self.horizon, self._action_dim, self._bounds(action_space, block))
        self._configured = True

    @property
    def n_envs(self):
        return self._n_envs

    @property
    def action_dim(self):
        return self._action_dim

    @property
    def horizon(self):
        return int(self._config_obj.horizon) if self._config_obj is not None else 0

    def __call__(self, *args, **kwargs):
        return self.solve(*args, **kwargs)

    def solve(self, info_dict, init_action=None):
        """Plans every env of `info_dict` in one batched call; returns `actions` [E, horizon,
        action_dim] and `costs` (the lowest cost seen per env)."""
        if not self._configured:
            raise RuntimeError("solve: call configure(action_space=..., n_envs=..., config=...) first "
                               "(WorldModelPolicy.set_env does)")
        if not isinstance(info_dict, dict):
            raise TypeError(f"info_dict: expected a dict, got {type(info_dict).__name__}")
        for key in ("pixels", "goal"):
            if key not in info_dict:
                raise KeyError(f"info_dict: missing key {key!r} (have {sorted(info_dict)})")
        size = self.model.image_size
        pixels = _frames("info_dict['pixels']", info_dict["pixels"], size)
        goal = _frames("info_dict['goal']", info_dict["goal"], size)
        if len(goal) != len(pixels):
            raise ValueError(f"info_dict['goal']: expected {len(pixels)} frames (one per env of 'pixels'), got {len(goal)}")
        envs = len(pixels)
        init, executed = self._init(init_action, envs)
        ctx, g = self.model.encode(pixels), self.model.encode(goal)
        plan, best, subgoal = self._native.solve(self.model._m, ctx, g, init, executed)
        out = {"actions": _tensor(plan), "costs": best.tolist(), "mean": [_tensor(plan)], "var": []}
        if subgoal is not None:
            out["subgoal"] = subgoal
        return out

    def _init(self, init_action, envs):
        """The warm start: stable-worldmodel passes the unexecuted rest of the last plan."""
        if init_action is None:
            return None, None
        a = _checks.floats("init_action", init_action, "[E, t, action_dim]", 3,
                           {0: envs, 2: self._action_dim})
        if a.shape[1] > self.horizon:
            raise ValueError(f"init_action: expected at most {self.horizon} steps, got {a.shape[1]}")
        pad = np.zeros((envs, self.horizon - a.shape[1], self._action_dim), np.float32)
        return np.ascontiguousarray(np.concatenate([a, pad], axis=1)), self.horizon - a.shape[1]


def _tensor(a):
    try:
        import torch
    except ImportError:
        return a
    return torch.from_numpy(a)


class CEMSolver(_Solver):
    """stable-worldmodel's CEMSolver: Gaussian CEM, the first candidate the current mean, top-k
    refit with the unbiased std, the final mean returned; `init_action` is the starting mean."""
    _kind = "cem"

    def _config(self):
        return {"samples": self.num_samples, "iterations": self.n_steps, "topk": self.topk, "var_scale": self.var_scale}


class ICEMSolver(_Solver):
    """stable-worldmodel's ICEMSolver: colored noise (`noise_beta`), momentum `alpha`,
    `n_elite_keep` elites carried over, candidates clipped to the action space's bounds."""
    _kind = "icem"

    def __init__(self, model=None, batch_size=1, num_samples=300, var_scale=1.0, n_steps=30, topk=30, noise_beta=2.0,
                 alpha=0.1, n_elite_keep=5, return_mean=True, device="cpu", seed=1234, callbacks=None, **kw):
        super().__init__(model, batch_size, num_samples, var_scale, n_steps, topk, device, seed, callbacks, **kw)
        if not 0 <= n_elite_keep <= topk:
            raise ValueError(f"n_elite_keep: expected 0 to topk ({topk}), got {n_elite_keep!r}")
        self.noise_beta, self.alpha, self.n_elite_keep, self.return_mean = float(noise_beta), float(alpha), int(n_elite_keep), bool(return_mean)

    def _config(self):
        return {"samples": self.num_samples, "iterations": self.n_steps, "topk": self.topk, "var_scale": self.var_scale,
                "beta": self.noise_beta, "momentum": self.alpha, "keep_frac": self.n_elite_keep / self.topk,
                "return_best": not self.return_mean, "decay": 1.0, "clip": True}

    def _bounds(self, action_space, block):
        lo, hi = getattr(action_space, "low", None), getattr(action_space, "high", None)
        if lo is None or hi is None:
            return None
        lo, hi = np.asarray(lo, np.float32)[0].ravel(), np.asarray(hi, np.float32)[0].ravel()
        return np.tile(lo, block).tolist(), np.tile(hi, block).tolist()


class MPPISolver(_Solver):
    """stable-worldmodel's MPPISolver: softmax(-cost / `temperature`) weights over the top-k."""
    _kind = "mppi"

    def __init__(self, model=None, batch_size=1, num_samples=300, var_scale=1.0, n_steps=30, topk=30, temperature=0.5,
                 device="cpu", seed=1234, **kw):
        super().__init__(model, batch_size, num_samples, var_scale, n_steps, topk, device, seed, None, **kw)
        if not temperature > 0:
            raise ValueError(f"temperature: expected a number > 0, got {temperature!r}")
        self.temperature = float(temperature)

    def _config(self):
        return {"samples": self.num_samples, "iterations": self.n_steps, "topk": self.topk, "var_scale": self.var_scale,
                "lambda": self.temperature, "normalize": False, "noise_decay": 1.0, "clip": False}


class EmpiricalMacroSolver(CEMSolver):
    """Hi-LeWM-C as one stable-worldmodel solver, for a Hi-LeWM file: each `solve` plans the
    high level as the CLI's hilewm-c does (empirical-macro CEM over macro latents drawn from a
    bank of the training actions, scored by p_hi toward the goal), rolls its first macro out
    into a subgoal latent, and plans the low level (this class's CEM settings, as
    `CEMSolver`'s) toward that subgoal. The high level's settings are the `[high]` config of
    `preset`'s hilewm-c cell with `overrides` (e.g. {"high.solver.samples": 300}); its bank
    is built at the first `configure` from `bank` (default: the shipped training split)
    with `seed`.
    `solve` returns the subgoal latents [E, D] too (`"subgoal"`)."""

    def __init__(self, model=None, batch_size=1, num_samples=300, var_scale=1.0, n_steps=30, topk=30, device="cpu",
                 seed=1234, callbacks=None, *, preset="pusht-d25", overrides=None, bank=None, **kw):
        super().__init__(model, batch_size, num_samples, var_scale, n_steps, topk, device, seed, callbacks, **kw)
        if self.model.macro_dim is None:
            raise ValueError(f"model: the empirical-macro solver needs a Hi-LeWM file (p_hi and the macro encoder), "
                             f"got a LeWM ({self.model.path})")
        from ._library import _data, _sets

        # The bank's source and the action statistics' fallback (a model file without them),
        # as `evaluate` takes them.
        self._high = (preset, _sets(overrides), *_data(None, bank))
        self.preset = preset

    def _add_high(self, native):
        native.set_macro_high(self.model._m, *self._high)
