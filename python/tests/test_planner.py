"""hilewm.Planner driving hilewm.PushT in a Python loop reproduces hilewm.evaluate (itself equal
to the CLI's `eval`, test_library.py) record for record on the same seed, and names bad use."""
import math

import numpy as np
import pytest

import hilewm
from conftest import fixture
from test_errors import raises
from test_library import SETS

HIGH = ["high.solver.samples=8", "high.solver.iterations=2", "high.solver.topk=3"]
PRESET, OFFSET, EPISODES, SEED = "pusht-d25", 25, 3, 7


def goal_errors(goal, state):
    """The records' final errors, as the library computes them (eval/pusht.rs)."""
    pos = math.sqrt(sum((float(goal[i]) - float(state[i])) ** 2 for i in range(4)))
    d = (float(goal[4]) - float(state[4])) % math.tau
    return pos, min(d, math.tau - d)


def run_loop(planner, model, starts, goals, budget, waypoints=None):
    """The evaluation loop of eval/batch.rs in Python: render and encode only when the
    planner replans, success tested after every step."""
    n = len(starts)
    env, goal_env = hilewm.PushT(n, model.image_size), hilewm.PushT(n, model.image_size)

    def frames_of(states):
        goal_env.set_state(states)
        return goal_env.render()

    env.set_state(starts)
    planner.reset(frames_of(goals), waypoints=None if waypoints is None else [frames_of(w) for w in waypoints])
    first = [None] * n
    for step in range(budget):
        frames = env.render() if planner.needs_observation else None
        env.step(planner.act(frames))
        for i, ok in enumerate(env.is_success(goals)):
            if ok and first[i] is None:
                first[i] = step + 1
    final = env.state()
    return [(f is not None, f, *goal_errors(g, s)) for f, g, s in zip(first, goals, final)]


# Every variant as `eval` runs it, on the tiny fixtures: flat on the LeWM, the hierarchical
# ones (online, empirical-macro, staged, oracle) on the Hi-LeWM.
CASES = {
    "flat": ("flat", "tiny-lewm", []),
    "hilewm": ("hilewm", "tiny", HIGH),
    "hilewm-c": ("hilewm-c", "tiny", HIGH + ["high.solver.bank_size=256"]),
    "hilewm-staged": ("hilewm", "tiny", HIGH + ["staged=true"]),
    "oracle": ("oracle", "tiny", HIGH + ["high.horizon=2"]),
}


@pytest.mark.parametrize("case", CASES)
def test_a_planner_in_a_python_loop_reproduces_evaluate(case):
    variant, model, extra = CASES[case]
    sets = SETS + extra
    m = hilewm.load(fixture(model, "model"), threads=1)
    want = hilewm.evaluate(m, variant, PRESET, overrides=sets, episodes=EPISODES, seed=SEED)
    states = hilewm.read_tensors(hilewm.shipped("trajectories-heldout.safetensors"))["state"].astype(np.float64)
    rows = np.array([r["start_row"] for r in want["records"]])
    planner = hilewm.Planner(variant, PRESET, sets, weights=m, seed=SEED)
    assert planner.config == {**want["config"], "episodes": planner.config["episodes"]}
    waypoints = None
    if variant == "oracle":
        # eval/run.rs's oracle_states: stage k aims k stage durations ahead, capped at the goal
        stages, dur = planner.config["high"]["horizon"], math.ceil(OFFSET / planner.config["high"]["horizon"])
        waypoints = [states[np.minimum(rows + k * dur, rows + OFFSET)] for k in range(1, stages + 1)]
    got = run_loop(planner, m, states[rows], states[rows + OFFSET], 2 * OFFSET, waypoints)
    assert got == [(r["success"], r["first_success_step"], r["final_pos_error"], r["final_angle_error"]) for r in want["records"]]
    counts = planner.counts()
    assert counts["low_solves"] > 0 and (counts["high_solves"] > 0) == (variant in ("hilewm", "hilewm-c"))
    assert planner.n_envs == EPISODES and planner.step == 2 * OFFSET


def test_a_planner_takes_latents_and_names_bad_use():
    m = hilewm.load(fixture("tiny-lewm", "model"), threads=1)
    p = hilewm.Planner("flat", PRESET, SETS, weights=m, seed=1)
    with raises(ValueError, "reset(goals) first"):
        p.act()
    goals = np.zeros((2, m.latent_dim), np.float32)
    p.reset(goals)
    assert p.needs_observation and p.step == 0
    with raises(ValueError, "observation", "step 0", "needs"):
        p.act()
    with raises(ValueError, "observation", "2 rows", "got 3"):
        p.act(np.zeros((3, m.latent_dim), np.float32))
    a = p.act(np.ones((2, m.latent_dim), np.float32))
    assert a.shape == (2, 2) and a.dtype == np.float32 and p.step == 1
    assert not p.needs_observation  # r = 5: the next steps pop the buffered plan
    np.testing.assert_array_equal(p.act(None).shape, (2, 2))
    with raises(ValueError, "goals", "[E, D]", f"size {m.latent_dim} on axis 1"):
        p.reset(np.zeros((2, 3), np.float32))
    with raises(ValueError, "waypoints", "only the oracle"):
        p.reset(goals, waypoints=[goals])
    with raises(ValueError, "hilewm", "high-level weights"):
        hilewm.Planner("hilewm", PRESET, SETS + HIGH, weights=m)
    with raises(ValueError, "variant", "unknown variant 'flatt'"):
        hilewm.Planner("flatt", PRESET, weights=m)
    with raises(ValueError, "overrides", "unknown field `nope`"):
        hilewm.Planner("flat", PRESET, {"low.cem.nope": 1}, weights=m)
    with raises(ValueError, "seed", "int >= 0", "-1"):
        hilewm.Planner("flat", PRESET, weights=m, seed=-1)
    oracle = hilewm.Planner("oracle", PRESET, SETS + HIGH, weights=hilewm.load(fixture("tiny", "model"), threads=1))
    with raises(ValueError, "waypoints", "oracle variant needs"):
        oracle.reset(goals)
