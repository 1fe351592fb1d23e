"""hilewm.evaluate against the CLI's `eval`, record for record, and hilewm.PushT against
itself (batched = one at a time) and its success test."""
import json
import subprocess

import numpy as np
import pytest

import hilewm
from conftest import fixture
from test_errors import raises

# A small cell on the tiny fixture models (28x28 frames), seconds each.
SETS = ["low.cem.samples=8", "low.cem.iterations=2", "low.cem.topk=3"]


@pytest.mark.parametrize("variant,model", [("flat", "tiny-lewm"), ("hilewm", "tiny")])
def test_evaluate_equals_the_cli_eval_record_for_record(variant, model, cli, tmp_path):
    sets = SETS + (["high.solver.samples=8", "high.solver.iterations=2", "high.solver.topk=3"] if variant != "flat" else [])
    out = tmp_path / "eval.jsonl"
    cmd = [cli, "eval", "--variant", variant, "--preset", "pusht-d25", "--weights", fixture(model, "model"),
           "--episodes", "3", "--seeds", "7", "--out", out, "--threads", "1"]
    subprocess.run(cmd + [a for s in sets for a in ("--set", s)], check=True, capture_output=True)
    line = json.loads(out.read_text().splitlines()[1])
    want = line["result"]
    m = hilewm.load(fixture(model, "model"), threads=1)
    got = hilewm.evaluate(m, variant, "pusht-d25", overrides=sets, episodes=3, seed=7)
    assert got["config"] == want["config"]
    timing = {"plan_seconds"}
    strip = lambda recs: [{k: v for k, v in r.items() if k not in timing} for r in recs]
    assert strip(got["records"]) == strip(want["records"]) and len(got["records"]) == 3
    for k in ("episodes", "successes", "success_rate", "mean_final_pos_error", "mean_first_success_step"):
        assert got["summary"][k] == want["summary"][k], k


def test_evaluate_takes_a_dict_of_overrides_and_names_bad_ones(tmp_path):
    m = hilewm.load(fixture("tiny-lewm", "model"), threads=1)
    a = hilewm.evaluate(m, "flat", "pusht-d25", overrides={"low.cem.samples": 8, "low.cem.iterations": 2, "low.cem.topk": 3},
                        episodes=2, seed=7)
    b = hilewm.evaluate(m, "flat", "pusht-d25", overrides=SETS, episodes=2, seed=7)
    assert [r["final_pos_error"] for r in a["records"]] == [r["final_pos_error"] for r in b["records"]]
    with raises(ValueError, "variant", "unknown variant 'flatt'"):
        hilewm.evaluate(m, "flatt")
    with raises(ValueError, "preset", "pusht-d0"):
        hilewm.evaluate(m, "flat", "pusht-d0")
    with raises(ValueError, "overrides", "unknown field `nope`"):
        hilewm.evaluate(m, "flat", overrides={"low.cem.nope": 1})
    with raises(TypeError, "overrides", "dict", "int"):
        hilewm.evaluate(m, "flat", overrides=3)
    with raises(ValueError, "episodes", "int >= 1", "0"):
        hilewm.evaluate(m, "flat", episodes=0)
    with raises(TypeError, "model", "hilewm.WorldModel", "str"):
        hilewm.evaluate("lewm.safetensors", "flat")
    with raises(FileNotFoundError, "nope.safetensors"):
        hilewm.evaluate(m, "flat", dataset=tmp_path / "nope.safetensors", episodes=1)


def test_pusht_batched_steps_equal_single_envs_and_render():
    env = hilewm.PushT(3, image_size=32)
    s0 = env.reset(11)
    assert s0.shape == (3, 7) and s0.dtype == np.float64
    actions = np.random.default_rng(0).uniform(100, 400, (5, 3, 2)).astype(np.float32)
    for a in actions:
        batched = env.step(a)
    for i in range(3):
        one = hilewm.PushT(1, image_size=32)
        one.reset([11 + i])
        for a in actions:
            single = one.step(a[i:i + 1])
        np.testing.assert_array_equal(single[0], batched[i])
    frames = env.render()
    assert frames.shape == (3, 32, 32, 3) and frames.dtype == np.uint8 and frames.std() > 0
    # a state is its own goal; a moved block is not
    assert env.is_success(env.state()).tolist() == [True] * 3
    moved = env.state()
    moved[:, 2] += 100
    assert env.is_success(moved).tolist() == [False] * 3
    env.set_state(s0)
    np.testing.assert_array_equal(env.state()[:, :5], s0[:, :5])


def test_pusht_names_bad_arguments():
    env = hilewm.PushT(2)
    with raises(ValueError, "n", "int >= 1", "0"):
        hilewm.PushT(0)
    with raises(ValueError, "seeds", "2 rows", "got 3"):
        env.reset([1, 2, 3])
    with raises(ValueError, "actions", "size 2 on axis 1", "[2, 3]"):
        env.step(np.zeros((2, 3), np.float32))
    with raises(ValueError, "actions", "finite", "nan"):
        env.step(np.full((2, 2), np.nan))
    with raises(ValueError, "states", "size 7 on axis 1", "[2, 6]"):
        env.set_state(np.zeros((2, 6)))
    with raises(ValueError, "goals", "size 2 on axis 0", "[1, 7]"):
        env.is_success(np.zeros((1, 7)))
    with raises(ValueError, "image_size"):
        hilewm.PushT(1, image_size=0)
