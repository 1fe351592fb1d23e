"""Argument checks of the numpy API: each names the argument, what was expected and what came.

Arrays are converted, never silently reinterpreted: a float64 array becomes float32 (one copy),
a non-contiguous view a contiguous copy; a C-contiguous float32 array goes to Rust untouched
(zero-copy). Integers, bools, objects and NaN / inf are refused.
"""
import numpy as np


def _array(name, x):
    if hasattr(x, "detach") and hasattr(x, "cpu"):  # a torch tensor, without importing torch
        x = x.detach().cpu().numpy()
    if not isinstance(x, np.ndarray):
        try:
            x = np.asarray(x)
        except Exception as e:  # ragged lists and the like
            raise TypeError(f"{name}: expected an array, got {type(x).__name__} ({e})") from None
    return x


def _shape(name, x, layout, ndim, sizes):
    if x.ndim != ndim:
        raise ValueError(f"{name}: expected shape {layout}, got {list(x.shape)}")
    for axis, want in sizes.items():
        if want is not None and x.shape[axis] != want:
            raise ValueError(f"{name}: expected shape {layout} with size {want} on axis {axis}, got {list(x.shape)}")


def floats(name, x, layout, ndim, sizes=None, dtype=np.float32):
    """A finite C-contiguous array of `dtype` (float32, or float64 for env states) of `ndim`
    dimensions (`sizes`: axis -> required size)."""
    x = _array(name, x)
    if x.dtype not in (np.float32, np.float64, np.float16):
        raise TypeError(f"{name}: expected a float32 array (float64 / float16 are converted), got dtype {x.dtype}")
    _shape(name, x, layout, ndim, sizes or {})
    x = np.ascontiguousarray(x, dtype=dtype)
    bad = ~np.isfinite(x)
    if bad.any():
        at = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(f"{name}: expected finite values, got {x[at]} at index {list(at)}")
    return x


def pixels(name, x, size=None):
    """uint8 RGB frames [B, H, W, 3] (H = W = `size` when given), C-contiguous."""
    x = _array(name, x)
    if x.dtype != np.uint8:
        raise TypeError(f"{name}: expected a uint8 array of RGB frames [B, H, W, 3], got dtype {x.dtype}")
    _shape(name, x, "[B, H, W, 3]", 4, {3: 3, 1: size, 2: size})
    return np.ascontiguousarray(x)


def lengths(name, x, batch):
    """Integer chunk lengths [B] as a list of non-negative ints."""
    x = _array(name, x)
    if not np.issubdtype(x.dtype, np.integer):
        raise TypeError(f"{name}: expected an integer array [B], got dtype {x.dtype}")
    _shape(name, x, "[B]", 1, {0: batch})
    if (x < 0).any():
        raise ValueError(f"{name}: expected lengths >= 1, got {int(x.min())}")
    return [int(v) for v in x]
