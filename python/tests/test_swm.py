"""hilewm.swm's solvers against stable-worldmodel 0.1.1's Solver protocol (copied below, so
these tests need neither stable-worldmodel nor torch; scripts/swm_client.py drives them with
the real package) and the library's CEM."""
import contextlib
import dis
import linecache
import os
import signal
import sys
import threading
from types import SimpleNamespace
from typing import Any, Protocol, runtime_checkable

import numpy as np
import pytest

import hilewm
from hilewm import swm
from conftest import ROOT, fixture
from test_errors import raises


@runtime_checkable
class Solver(Protocol):
    """stable_worldmodel/solver/solver.py (0.1.1), less its docstrings and type imports."""

    def configure(self, *, action_space: Any, n_envs: int, config: Any) -> None: ...

    @property
    def action_dim(self) -> int: ...

    @property
    def n_envs(self) -> int: ...

    @property
    def horizon(self) -> int: ...

    def solve(self, info_dict: dict, init_action: Any = None) -> dict: ...


ENVS, HORIZON, BLOCK = 3, 4, 5


def space(envs=ENVS, dim=2):
    """A gymnasium Box's batched shape and bounds (the attributes the solvers read)."""
    return SimpleNamespace(shape=(envs, dim), low=-np.ones((envs, dim), np.float32), high=np.ones((envs, dim), np.float32))


def plan_config(horizon=HORIZON, block=BLOCK):
    return SimpleNamespace(horizon=horizon, receding_horizon=1, action_block=block, warm_start=True)


def frames(seed, envs=ENVS, history=None):
    shape = (envs, 28, 28, 3) if history is None else (envs, history, 28, 28, 3)
    return np.random.default_rng(seed).integers(0, 256, shape, dtype=np.uint8)


def info(envs=ENVS):
    return {"pixels": frames(1, envs), "goal": frames(2, envs)}


def configured(cls, model, envs=ENVS, **kw):
    if cls is swm.ICEMSolver:
        kw.setdefault("n_elite_keep", 2)  # of the 4 elites (its default, 5, is more)
    s = cls(model=model, num_samples=16, n_steps=3, topk=4, **kw)
    s.configure(action_space=space(envs), n_envs=envs, config=plan_config())
    return s


@pytest.mark.parametrize("cls", [swm.CEMSolver, swm.ICEMSolver, swm.MPPISolver])
def test_each_solver_satisfies_the_protocol_and_plans_every_env(cls, tiny):
    assert isinstance(cls(model=tiny), Solver), "before configure too"
    s = configured(cls, tiny)
    assert isinstance(s, Solver)
    assert (s.n_envs, s.horizon, s.action_dim) == (ENVS, HORIZON, 2 * BLOCK)
    out = s(info())
    actions = np.asarray(out["actions"])
    assert actions.shape == (ENVS, HORIZON, 2 * BLOCK) and actions.dtype == np.float32 and np.isfinite(actions).all()
    assert len(out["costs"]) == ENVS and all(np.isfinite(out["costs"]))
    # the same seed plans the same; another seed does not
    np.testing.assert_array_equal(np.asarray(configured(cls, tiny).solve(info())["actions"]), actions)
    assert not np.array_equal(np.asarray(configured(cls, tiny, seed=7).solve(info())["actions"]), actions)


def test_cem_plans_what_the_library_cem_plans_on_the_same_latents(tiny):
    """The adapter adds nothing: its plan is the native solver's on the encoded frames."""
    from hilewm._hilewm import Solver as Native

    s = configured(swm.CEMSolver, tiny, seed=5)
    got = np.asarray(s.solve(info())["actions"])
    native = Native("cem", '{"samples": 16, "iterations": 3, "topk": 4, "var_scale": 1.0}', 5)
    native.configure(ENVS, HORIZON, 2 * BLOCK)
    plan, best, subgoal = native.solve(tiny._m, tiny.encode(info()["pixels"]), tiny.encode(info()["goal"]))
    np.testing.assert_array_equal(got, plan)
    assert subgoal is None  # no high level


def test_cem_starts_from_init_action_and_its_best_cost_is_a_real_cost(tiny):
    s = tiny_var = swm.CEMSolver(model=tiny, num_samples=8, n_steps=1, topk=2, var_scale=1e-30)
    s.configure(action_space=space(), n_envs=ENVS, config=plan_config())
    init = np.random.default_rng(3).normal(size=(ENVS, HORIZON - 1, 2 * BLOCK)).astype(np.float32)
    out = tiny_var.solve(info(), init_action=init)
    want = np.concatenate([init, np.zeros((ENVS, 1, 2 * BLOCK), np.float32)], axis=1)
    # with a std of 1e-30 every candidate is the (zero-padded) starting mean
    np.testing.assert_allclose(np.asarray(out["actions"]), want, atol=1e-6)
    i = info()
    cost = tiny.cost(tiny.encode(i["pixels"]), tiny.encode(i["goal"]), want[:, None])
    np.testing.assert_allclose(out["costs"], cost[:, 0], rtol=1e-6)


def test_frame_histories_and_channel_first_frames_plan_as_their_last_frame(tiny):
    s = configured(swm.CEMSolver, tiny)
    want = np.asarray(s.solve(info())["actions"])
    hist = {"pixels": np.concatenate([frames(9, history=2)[:, :1], info()["pixels"][:, None]], axis=1),
            "goal": np.moveaxis(info()["goal"], -1, 1)}
    np.testing.assert_array_equal(np.asarray(configured(swm.CEMSolver, tiny).solve(hist)["actions"]), want)


def test_a_subset_of_envs_plans_with_the_first_streams(tiny):
    s = configured(swm.ICEMSolver, tiny)
    out = s.solve({k: v[:2] for k, v in info().items()})
    assert np.asarray(out["actions"]).shape == (2, HORIZON, 2 * BLOCK)


def test_model_cost_and_weights_name_the_world_model(tiny):
    path = fixture("tiny", "model")
    for kw in ({"model": path}, {"cost": path}, {"weights": path}, {"cost": tiny}):
        assert configured(swm.CEMSolver, None, **kw).model.block_dim == 10 if "model" not in kw else True
    with raises(TypeError, "give one of model=, cost= or weights=", "model, weights"):
        swm.CEMSolver(model=tiny, weights=path)
    with raises(TypeError, "model", "hilewm.WorldModel or a weights path", "object"):
        swm.CEMSolver(model=object())


def test_bad_solver_arguments_and_info_dicts_are_named(tiny):
    with raises(ValueError, "num_samples", "int >= 1", "0"):
        swm.CEMSolver(model=tiny, num_samples=0)
    with raises(ValueError, "callbacks", "no callbacks"):
        swm.CEMSolver(model=tiny, callbacks=[object()])
    with raises(ValueError, "topk", "2 to num_samples (16)", "40"):
        swm.CEMSolver(model=tiny, num_samples=16, topk=40)
    with raises(ValueError, "n_elite_keep", "0 to topk (30)", "31"):
        swm.ICEMSolver(model=tiny, n_elite_keep=31)
    with raises(ValueError, "action_space x config.action_block", "2 x 4 = 8", "expects 10"):
        swm.CEMSolver(model=tiny).configure(action_space=space(), n_envs=ENVS, config=plan_config(block=4))
    with raises(RuntimeError, "configure"):
        swm.CEMSolver(model=tiny).solve(info())
    s = configured(swm.CEMSolver, tiny)
    with raises(KeyError, "missing key 'goal'", "['pixels']"):
        s.solve({"pixels": frames(1)})
    with raises(TypeError, "info_dict['pixels']", "uint8", "float32", "no image transform"):
        s.solve({"pixels": frames(1).astype(np.float32), "goal": frames(2)})
    with raises(ValueError, "info_dict['goal']", "size 28 on axis 1"):
        s.solve({"pixels": frames(1), "goal": np.zeros((ENVS, 30, 30, 3), np.uint8)})
    with raises(ValueError, "info_dict['goal']", "expected 3 frames", "got 2"):
        s.solve({"pixels": frames(1), "goal": frames(2, envs=2)})
    with raises(ValueError, "context", "1 to 3 rows", "got 4"):
        s.solve(info(envs=4))
    with raises(ValueError, "init_action", "size 10 on axis 2", "[3, 2, 8]"):
        s.solve(info(), init_action=np.zeros((ENVS, 2, 8), np.float32))
    with raises(ValueError, "init_action", "at most 4 steps", "5"):
        s.solve(info(), init_action=np.zeros((ENVS, 5, 10), np.float32))
    with raises(ValueError, "init_action", "finite", "nan"):
        s.solve(info(), init_action=np.full((ENVS, 2, 10), np.nan, np.float32))


def _inside(frame, code, marker):
    """Whether `frame` runs `code` at a call instruction on the line holding `marker`: its thread
    is then inside the function called there (between instructions, or in Python code below,
    a thread shows another offset or another frame)."""
    if frame is None or frame.f_code is not code or marker not in linecache.getline(code.co_filename, frame.f_lineno):
        return False
    at = [i for i in dis.get_instructions(code) if i.offset == frame.f_lasti]
    # CPython 3.11's specialized PRECALL makes some calls itself; 3.12 has CALL alone.
    return bool(at) and at[0].opname.startswith(("CALL", "PRECALL"))


@contextlib.contextmanager
def interrupted_inside(code, marker, work=lambda: None):
    """Expects KeyboardInterrupt from the body: another thread waits until the main thread is
    inside the native call on `code`'s `marker` line, runs `work()` and then sends SIGINT. An
    alarm fails the test if that thread never gets there (a safety net against a hang, not a
    time limit)."""
    main, done = threading.get_ident(), threading.Event()

    def other():
        while not done.is_set():
            if _inside(sys._current_frames().get(main), code, marker):
                work()
                os.kill(os.getpid(), signal.SIGINT)
                return

    def held(*_):
        raise TimeoutError("no other thread ran while the main thread was inside the native call: was the GIL held?")

    previous = signal.signal(signal.SIGALRM, held)
    # Python raises KeyboardInterrupt on SIGINT only with its default handler installed, which it
    # skips when started with SIGINT ignored (a background job of a non-interactive shell).
    previous_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.alarm(300)
    t = threading.Thread(target=other)
    t.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
        signal.signal(signal.SIGINT, previous_int)
        done.set()
        t.join()


def long_solver(tiny):
    """A solve of a billion iterations: it ends only by Ctrl-C."""
    s = swm.CEMSolver(model=tiny, num_samples=4, n_steps=10**9, topk=2)
    s.configure(action_space=space(), n_envs=ENVS, config=plan_config())
    return s


NATIVE_SOLVE = (swm._Solver.solve.__code__, "self._native.solve(")


def test_ctrl_c_stops_a_long_solve_between_iterations(tiny):
    """A never-ending solve ends with KeyboardInterrupt once SIGINT arrives: the solver looks at
    Python's signals before every cost call."""
    s = long_solver(tiny)
    with interrupted_inside(*NATIVE_SOLVE):
        s.solve(info())
    # the solver is usable afterwards
    assert np.asarray(configured(swm.CEMSolver, tiny).solve(info())["actions"]).shape == (ENVS, HORIZON, 10)


def test_other_python_threads_run_while_a_solve_computes(tiny):
    """The GIL is released during a solve: once the main thread is inside a never-ending native
    solve, another thread appends 1,000 items (each needs the GIL) and only then sends SIGINT,
    the one way that solve returns. Were the GIL held, that thread could not run."""
    progress = []
    with interrupted_inside(*NATIVE_SOLVE, work=lambda: [progress.append(i) for i in range(1000)]):
        long_solver(tiny).solve(info())
    assert progress == list(range(1000))


# A small Hi-LeWM-C high level on the tiny fixture: its bank of 256 entries builds in ms.
MACRO_HIGH = {"high.solver.samples": 8, "high.solver.iterations": 2, "high.solver.topk": 3, "high.solver.bank_size": 256}


def macro_solver(model, horizon=2, **kw):
    s = swm.EmpiricalMacroSolver(model=model, num_samples=8, n_steps=2, topk=3, seed=7, overrides=MACRO_HIGH, **kw)
    s.configure(action_space=space(), n_envs=ENVS, config=plan_config(horizon=horizon))
    return s


def test_the_empirical_macro_solver_satisfies_the_protocol_and_plans_every_env(tiny):
    assert isinstance(swm.EmpiricalMacroSolver(model=tiny, overrides=MACRO_HIGH), Solver), "before configure too"
    s = macro_solver(tiny)
    assert isinstance(s, Solver) and (s.n_envs, s.horizon, s.action_dim) == (ENVS, 2, 2 * BLOCK)
    out = s.solve(info())
    actions = np.asarray(out["actions"])
    assert actions.shape == (ENVS, 2, 2 * BLOCK) and np.isfinite(actions).all()
    assert out["subgoal"].shape == (ENVS, tiny.latent_dim) and len(out["costs"]) == ENVS
    np.testing.assert_array_equal(np.asarray(macro_solver(tiny).solve(info())["actions"]), actions)
    # a second solve warm-starts and plans again; a subset of envs plans on fresh streams
    assert np.asarray(s.solve(info(), init_action=actions[:, 1:])["actions"]).shape == actions.shape
    assert np.asarray(s.solve({k: v[:2] for k, v in info().items()})["actions"]).shape == (2, 2, 2 * BLOCK)
    # configure again (a new episode batch): the streams restart, the bank is kept
    s.configure(action_space=space(), n_envs=ENVS, config=plan_config(horizon=2))
    np.testing.assert_array_equal(np.asarray(s.solve(info())["actions"]), actions)


def test_the_empirical_macro_solver_plans_what_a_hilewm_c_planner_plans_first(tiny):
    """Its first solve is the CLI's hilewm-c first step: the same bank, high-level solve and
    subgoal, then the same low-level CEM (h_l = 2 blocks) toward it."""
    i = info()
    plan = np.asarray(macro_solver(tiny).solve(i)["actions"])
    low = {"low.cem.samples": 8, "low.cem.iterations": 2, "low.cem.topk": 3}
    planner = hilewm.Planner("hilewm-c", "pusht-d25", {**low, **MACRO_HIGH}, weights=tiny, seed=7)
    assert planner.config["low"]["horizon"] == 2
    planner.reset(i["goal"])
    stats = tiny.config["action_stats"]
    first = plan[:, 0, :2] * np.float32(stats["std"]) + np.float32(stats["mean"])
    np.testing.assert_array_equal(planner.act(i["pixels"]), first)


def test_the_empirical_macro_solver_names_a_lewm_file_and_bad_high_settings(tiny):
    with raises(ValueError, "model", "Hi-LeWM file", "LeWM"):
        swm.EmpiricalMacroSolver(model=hilewm.load(fixture("tiny-lewm", "model"), threads=1))
    bad = {"overrides": {**MACRO_HIGH, "high.solver.nope": 1}, "preset": "pusht-d0"}
    for (key, value), words in zip(bad.items(), [("overrides", "unknown field `nope`"), ("preset", "pusht-d0")]):
        with raises(ValueError, *words):
            swm.EmpiricalMacroSolver(model=tiny, **{"overrides": MACRO_HIGH, key: value}).configure(
                action_space=space(), n_envs=ENVS, config=plan_config())


def test_the_action_scaler_undoes_the_models_normalization():
    # The shipped LeWM: its actions are z-scored by the exploration data's statistics.
    model = hilewm.load(str(ROOT / "weights" / "pusht" / "lewm.safetensors"), threads=1)
    stats = model.config["action_stats"]
    scaler = swm.ActionScaler(model)
    env = np.array([[0.1, -0.2], [0.0, 0.0]])
    z = scaler.transform(env)
    np.testing.assert_allclose(z[1], -np.array(stats["mean"]) / np.array(stats["std"]), rtol=1e-6)
    np.testing.assert_allclose(scaler.inverse_transform(z), env, atol=1e-6)
    # A normalized action of 1 is one std in env units.
    np.testing.assert_allclose(scaler.inverse_transform(np.ones((1, 2))), [np.add(stats["mean"], stats["std"])], rtol=1e-6)
    with pytest.raises(ValueError, match=r"expected actions \[\.\.\., 2\], got shape \(3,\)"):
        scaler.inverse_transform(np.zeros(3))
    with pytest.raises(TypeError, match="model: expected a hilewm.WorldModel"):
        swm.ActionScaler("lewm.safetensors")
