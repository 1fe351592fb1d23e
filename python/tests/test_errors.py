"""Every bad input gets an exception naming the argument, what was expected and what came."""
import numpy as np
import pytest

import hilewm
from conftest import fixture

E, N, H, D, A, DL = 2, 3, 4, 32, 10, 8


def z(*shape):
    return np.zeros(shape, np.float32)


def raises(exc, *words):
    """pytest.raises whose message must contain every one of `words`."""
    class Check:
        def __enter__(self):
            self.r = pytest.raises(exc)
            self.info = self.r.__enter__()
            return self.info

        def __exit__(self, *a):
            out = self.r.__exit__(*a)
            msg = str(self.info.value)
            for w in words:
                assert w in msg, f"{w!r} not in {msg!r}"
            return out

    return Check()


def test_load_names_a_missing_file_a_bad_backend_precision_and_threads(tmp_path):
    with raises(FileNotFoundError, "nope.safetensors"):
        hilewm.load(tmp_path / "nope.safetensors")
    with raises(ValueError, "backend", "'cpu', 'gpu' or 'auto'", "'tpu'"):
        hilewm.load(fixture("tiny", "model"), backend="tpu")
    with raises(ValueError, "precision", "f64"):
        hilewm.load(fixture("tiny", "model"), precision="f64")
    with raises(ValueError, "threads", "int >= 1", "0"):
        hilewm.load(fixture("tiny", "model"), threads=0)
    with raises(TypeError, "path", "int"):
        hilewm.load(3)
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"not a safetensors file")
    with raises(ValueError, "bad.safetensors"):
        hilewm.load(bad)


def test_a_cpu_only_build_says_how_to_get_the_gpu():
    if hilewm.has_gpu():
        pytest.skip("this build has the GPU backend")
    with raises(ValueError, "without the GPU backend", "gpu"):
        hilewm.load(fixture("tiny", "model"), backend="gpu")
    auto = hilewm.load(fixture("tiny", "model"), backend="auto")
    assert auto.backend == "cpu" and "using the CPU backend" in auto.note


def test_pixels_dtype_shape_and_size(tiny):
    with raises(TypeError, "pixels", "uint8", "float32"):
        tiny.encode(np.zeros((1, 28, 28, 3), np.float32))
    with raises(ValueError, "pixels", "[B, H, W, 3]", "[28, 28, 3]"):
        tiny.encode(np.zeros((28, 28, 3), np.uint8))
    with raises(ValueError, "pixels", "size 3 on axis 3", "[1, 28, 28, 4]"):
        tiny.encode(np.zeros((1, 28, 28, 4), np.uint8))
    with raises(ValueError, "pixels", "size 28 on axis 1", "[1, 32, 32, 3]"):
        tiny.encode(np.zeros((1, 32, 32, 3), np.uint8))
    with raises(TypeError, "pixels", "expected an array", "list"):
        tiny.encode([[1, 2], [3]])


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_values_are_named_with_their_index(tiny, bad):
    acts = z(E, N, H, A)
    acts[1, 2, 3, 4] = bad
    with raises(ValueError, "actions", "finite", str(bad), "[1, 2, 3, 4]"):
        tiny.cost(z(E, D), z(E, D), acts)
    ctx = z(E, D)
    ctx[0, 5] = bad
    with raises(ValueError, "context", "finite", "[0, 5]"):
        tiny.rollout(ctx, z(E, N, H, A))


def test_candidate_dtype_rank_and_width(tiny):
    with raises(TypeError, "actions", "float32", "int64"):
        tiny.rollout(z(E, D), np.zeros((E, N, H, A), np.int64))
    with raises(ValueError, "actions", "[E, N, h, width]", "[2, 3, 10]"):
        tiny.rollout(z(E, D), z(E, N, A))
    with raises(ValueError, "width 9", "expects 10"):
        tiny.rollout(z(E, D), z(E, N, H, 9))
    with raises(ValueError, "context", "[E, D]", "[32]"):
        tiny.rollout(z(D), z(E, N, H, A))
    with raises(ValueError, "context latents", "[2, 32]", "[3, 32]"):
        tiny.cost(z(3, D), z(E, D), z(E, N, H, A))
    with raises(ValueError, "goal latents", "[2, 32]", "[2, 31]"):
        tiny.cost(z(E, D), z(E, 31), z(E, N, H, A))
    with raises(ValueError, "empty"):
        tiny.rollout(z(E, D), z(E, 0, H, A))


def test_high_level_calls_and_chunks(tiny):
    with raises(ValueError, "macro candidates have width 10", "expects 8"):
        tiny.high_rollout(z(E, D), z(E, N, H, 10))
    lewm = hilewm.load(fixture("tiny-lewm", "model"))
    with raises(ValueError, "no high level"):
        lewm.high_cost(z(E, D), z(E, D), z(E, N, H, DL))
    with raises(ValueError, "no macro encoder"):
        lewm.macro_latents(z(2, 3, A), [1, 2])
    with raises(TypeError, "chunk_lens", "integer", "float64"):
        tiny.macro_latents(z(2, 3, A), np.array([1.0, 2.0]))
    with raises(ValueError, "chunk_lens", "[B]", "size 2 on axis 0", "[3]"):
        tiny.macro_latents(z(2, 3, A), [1, 2, 3])
    with raises(ValueError, "chunk 1 has length 4", "1..=3"):
        tiny.macro_latents(z(2, 3, A), [1, 4])
    with raises(ValueError, "chunk_lens", ">= 1", "-1"):
        tiny.macro_latents(z(2, 3, A), [1, -1])


def test_forward_names_unknown_and_missing_inputs(tiny):
    with raises(TypeError, "inputs", "dict", "list"):
        tiny.forward([])
    with raises(ValueError, "unknown input tensor 'pixel'"):
        tiny.forward({"pixel": np.zeros((1, 28, 28, 3), np.uint8)})
    with raises(ValueError, "'actions' needs 'context'"):
        tiny.forward({"actions": z(E, N, H, A)})
    with raises(ValueError, "'chunks' needs 'chunk_lens'"):
        tiny.forward({"chunks": z(2, 3, A)})
    with raises(ValueError, "nothing to compute"):
        tiny.forward({})


def test_read_tensors_names_the_file(tmp_path):
    with raises(FileNotFoundError, "missing.safetensors"):
        hilewm.read_tensors(tmp_path / "missing.safetensors")


def test_a_rust_panic_is_a_runtime_error_naming_the_call_not_a_crash():
    from hilewm import _hilewm

    with raises(RuntimeError, "_panic_in_rust", "internal error", "boom"):
        _hilewm._panic_in_rust("boom")
