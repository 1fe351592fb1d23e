"""The numpy world model against `hilewm forward`: every call equals the CLI's output on the
committed fixtures bit for bit (same library, same backend), and the fixtures' float64
PyTorch outputs within the Rust parity tests' CPU tolerance."""
import subprocess

import numpy as np
import pytest

import hilewm
from conftest import MODEL_FIXTURES, fixture

# tests/model/parity.rs's CPU_TOL: max |a - b| / max |b| against float64 PyTorch.
CPU_TOL = 4e-6


def per_call(m, inp):
    """Each output of `forward`, computed by the call of the same name."""
    out = {}
    if "pixels" in inp:
        out["emb"] = m.encode(inp["pixels"])
    if "actions" in inp:
        out["low_final"] = m.rollout(inp["context"], inp["actions"])
        if "goal" in inp:
            out["low_cost"] = m.cost(inp["context"], inp["goal"], inp["actions"])
    if "macros" in inp:
        out["high_subgoals"] = m.high_rollout(inp["context"], inp["macros"])
        if "goal" in inp:
            out["high_cost"] = m.high_cost(inp["context"], inp["goal"], inp["macros"])
    if "chunks" in inp:
        out["macro_latents"] = m.macro_latents(inp["chunks"], inp["chunk_lens"])
    return out


@pytest.mark.parametrize("name", MODEL_FIXTURES)
def test_every_call_equals_the_cli_forward_and_pytorch(name, cli, tmp_path):
    m = hilewm.load(fixture(name, "model"), threads=1)
    inp = hilewm.read_tensors(fixture(name, "inputs"))
    expected = hilewm.read_tensors(fixture(name, "expected"))
    out = tmp_path / "out.safetensors"
    subprocess.run([cli, "forward", "--weights", fixture(name, "model"), "--inputs", fixture(name, "inputs"),
                    "--out", out, "--threads", "1"], check=True, capture_output=True)
    from_cli = hilewm.read_tensors(out)
    calls, whole = per_call(m, inp), m.forward(inp)
    assert sorted(calls) == sorted(from_cli) == sorted(whole) == sorted(expected)
    for k, want in from_cli.items():
        assert calls[k].dtype == np.float32 and calls[k].shape == want.shape, k
        np.testing.assert_array_equal(calls[k], want, err_msg=f"{name}/{k}: call vs CLI")
        np.testing.assert_array_equal(whole[k], want, err_msg=f"{name}/{k}: forward vs CLI")
        err = np.abs(calls[k] - expected[k]).max() / np.abs(expected[k]).max()
        assert err <= CPU_TOL, f"{name}/{k}: rel err {err:.2e} against PyTorch"


def test_float64_and_strided_inputs_give_the_float32_contiguous_answer(tiny):
    inp = hilewm.read_tensors(fixture("tiny", "inputs"))
    ctx, goal, acts = inp["context"], inp["goal"], inp["actions"]
    want = tiny.cost(ctx, goal, acts)
    np.testing.assert_array_equal(tiny.cost(ctx.astype(np.float64), goal, acts.astype(np.float64)), want)
    # a transposed copy transposed back: the same values through a non-contiguous view
    strided = np.ascontiguousarray(acts.transpose(3, 2, 1, 0)).transpose(3, 2, 1, 0)
    assert not strided.flags.c_contiguous
    np.testing.assert_array_equal(tiny.cost(ctx, goal, strided), want)


def test_thread_count_does_not_change_a_number(tiny):
    inp = hilewm.read_tensors(fixture("tiny", "inputs"))
    two = hilewm.load(fixture("tiny", "model"), threads=2)
    for k, v in per_call(tiny, inp).items():
        np.testing.assert_array_equal(per_call(two, inp)[k], v, err_msg=k)


def test_the_model_reports_its_sizes_and_backend(tiny):
    assert (tiny.latent_dim, tiny.block_dim, tiny.image_size, tiny.macro_dim) == (32, 10, 28, 8)
    assert tiny.backend == "cpu" and tiny.precision == "f32" and tiny.note is None
    assert tiny.describe()["backend"] == "cpu"
    lewm = hilewm.load(fixture("tiny-lewm", "model"))
    assert lewm.macro_dim is None and lewm.image_size == 30


def test_the_shipped_model_loads_by_default():
    m = hilewm.load(threads=1)
    assert m.path == hilewm.shipped("hilewm.safetensors") and m.macro_dim is not None
    z = m.encode(np.zeros((1, m.image_size, m.image_size, 3), np.uint8))
    assert z.shape == (1, m.latent_dim) and np.isfinite(z).all()
