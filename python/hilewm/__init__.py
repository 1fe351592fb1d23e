"""hilewm from Python: LeWM / Hi-LeWM world models as numpy functions, the library's batched
planners, and drop-in stable-worldmodel solvers (`hilewm.swm`). docs/python.md has examples.

Every call releases the GIL while Rust computes; solvers check for Ctrl-C between iterations.
"""
import json
import os

from . import _checks
from ._hilewm import Model as _Model
from ._hilewm import has_gpu, read_tensors, shipped_dir

__all__ = ["load", "WorldModel", "read_tensors", "shipped", "has_gpu", "PushT", "evaluate", "Planner"]


def shipped(name="hilewm.safetensors"):
    """Path of a shipped PushT file (weights/pusht/NAME): under $HILEWM_WEIGHTS when set, else
    the source tree this package was built from."""
    root = os.environ.get("HILEWM_WEIGHTS") or shipped_dir()
    return os.path.join(root, name)


class WorldModel:
    """A model on a backend. Method and output names are those of `hilewm forward`:
    encode -> emb, rollout -> low_final, cost -> low_cost, high_rollout -> high_subgoals,
    high_cost -> high_cost, macro_latents -> macro_latents."""

    def __init__(self, native):
        self._m = native
        self.config = json.loads(native.config_json())
        self.path = native.path
        self.backend = native.backend_name
        self.note = native.note
        # D, A (action-block width), the encoder's image size, d_l (None for a LeWM file)
        self.latent_dim, self.block_dim, self.image_size, self.macro_dim = native.dims()

    def __repr__(self):
        return f"hilewm.WorldModel({self.path!r}, backend={self.backend!r}, precision={self.precision!r})"

    @property
    def precision(self):
        return self._m.precision()

    def describe(self):
        backend, device, details = self._m.describe()
        return {"backend": backend, "device": device, **dict(details)}

    def encode(self, pixels):
        """pixels uint8 [B, H, W, 3] -> emb float32 [B, D]."""
        return self._m.encode(_checks.pixels("pixels", pixels, self.image_size))

    def rollout(self, context, actions):
        """context [E, D], normalized action blocks [E, N, h, A] -> final latents [E, N, D]."""
        return self._m.rollout(_latents("context", context), _cands("actions", actions))

    def cost(self, context, goal, actions):
        """-> terminal costs [E, N] (squared distance of the final latent to the goal)."""
        return self._m.cost(_latents("context", context), _latents("goal", goal), _cands("actions", actions))

    def high_rollout(self, context, macros):
        """context [E, D], macro latents [E, N, h, d_l] -> every predicted waypoint [E, N, h, D]."""
        return self._m.high_rollout(_latents("context", context), _cands("macros", macros))

    def high_cost(self, context, goal, macros):
        """-> terminal high-level costs [E, N]."""
        return self._m.high_cost(_latents("context", context), _latents("goal", goal), _cands("macros", macros))

    def macro_latents(self, chunks, chunk_lens):
        """Normalized action chunks [B, L, A] with true lengths [B] -> macro latents [B, d_l]."""
        chunks = _checks.floats("chunks", chunks, "[B, L, A]", 3)
        return self._m.macro_latents(chunks, _checks.lengths("chunk_lens", chunk_lens, chunks.shape[0]))

    def forward(self, inputs):
        """The `hilewm forward` contract: a dict of inputs by name -> a dict of outputs."""
        if not isinstance(inputs, dict):
            raise TypeError(f"inputs: expected a dict of arrays by name, got {type(inputs).__name__}")
        return self._m.forward({k: _forward_input(k, v) for k, v in inputs.items()})


def _latents(name, x):
    return _checks.floats(name, x, "[E, D]", 2)


def _cands(name, x):
    return _checks.floats(name, x, "[E, N, h, width]", 4)


def _forward_input(name, v):
    v = _checks._array(f"inputs[{name!r}]", v)
    if v.dtype == "uint8":
        return _checks.np.ascontiguousarray(v)
    if _checks.np.issubdtype(v.dtype, _checks.np.integer):
        return _checks.np.ascontiguousarray(v, dtype="int64")
    return _checks.floats(f"inputs[{name!r}]", v, "any", v.ndim)


def load(path=None, backend="cpu", precision="f32", threads=None):
    """A world model from a safetensors file (None: the shipped PushT Hi-LeWM, whose low level
    is the shipped LeWM). backend "cpu" | "gpu" | "auto" (the GPU when one opens, else the CPU,
    saying why in `.note`); precision "f32" | "bf16" | "f16"; threads None = all cores."""
    if path is None:
        path = shipped()
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path: expected a file path or None, got {type(path).__name__}")
    if backend not in ("cpu", "gpu", "auto"):
        raise ValueError(f"backend: expected 'cpu', 'gpu' or 'auto', got {backend!r}")
    if threads is not None and (not isinstance(threads, int) or isinstance(threads, bool) or threads < 1):
        raise ValueError(f"threads: expected None (all cores) or an int >= 1, got {threads!r}")
    return WorldModel(_Model(os.fspath(path), backend, precision, threads or 0))


from ._library import Planner, PushT, evaluate  # noqa: E402  (they build on WorldModel above)
