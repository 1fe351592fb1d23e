"""safetensors export and import with the config in `__metadata__["config"]` (spec/models.md 3).

Keys are the upstream names, no prefix. The ViT layer keys can be written in transformers 4.x
names (as released) or 5.x names; loading accepts both, as the Rust loader does.
"""
from __future__ import annotations

import json
import math
import re
from collections import OrderedDict
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import save_file

from .config import ModelConfig
from .models import build

DTYPES = {"f32": torch.float32, "f16": torch.float16, "bf16": torch.bfloat16}

# transformers 5 (`encoder.layers.N.`) <-> 4 (`encoder.encoder.layer.N.`) layer tails.
_V5_TO_V4 = [
    ("attention.q_proj.", "attention.attention.query."),
    ("attention.k_proj.", "attention.attention.key."),
    ("attention.v_proj.", "attention.attention.value."),
    ("attention.o_proj.", "attention.output.dense."),
    ("mlp.fc1.", "intermediate.dense."),
    ("mlp.fc2.", "output.dense."),
]
_V5_LAYER = re.compile(r"^encoder\.(?:encoder\.)?layers\.(\d+)\.(.*)$")
_V4_LAYER = re.compile(r"^encoder\.encoder\.layer\.(\d+)\.(.*)$")


def canonical_key(k: str) -> str:
    """A transformers >= 5 ViT key -> the 4.x name used by the module tree; others unchanged."""
    m = _V5_LAYER.match(k)
    if not m:
        return k
    idx, tail = m.groups()
    for new, old in _V5_TO_V4:
        if tail.startswith(new):
            tail = old + tail[len(new):]
            break
    return f"encoder.encoder.layer.{idx}.{tail}"


def v5_key(k: str) -> str:
    """A 4.x ViT key -> the transformers 5 name (`encoder.layers.N.attention.q_proj`, ...)."""
    m = _V4_LAYER.match(k)
    if not m:
        return k
    idx, tail = m.groups()
    for new, old in _V5_TO_V4:
        if tail.startswith(old):
            tail = new + tail[len(old):]
            break
    return f"encoder.layers.{idx}.{tail}"


def export_tensors(model, dtype="f32", vit_names=4, counters=True) -> "OrderedDict[str, torch.Tensor]":
    """The state_dict as it goes to disk (on the CPU, whatever the model's device): float tensors
    in `dtype`, int counters kept as i64."""
    out = OrderedDict()
    for k, v in model.state_dict().items():
        if k.endswith("num_batches_tracked"):
            if counters:
                out[k] = v.detach().to("cpu", torch.int64).clone()
            continue
        key = v5_key(k) if vit_names == 5 else k
        out[key] = v.detach().to("cpu", DTYPES[dtype]).contiguous().clone()
    return out


def save_model(model, path, dtype="f32", vit_names=4, counters=True, extra_metadata=None) -> None:
    meta = {"config": model.config.to_json_string()}
    if extra_metadata:
        meta.update(extra_metadata)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    save_file(export_tensors(model, dtype, vit_names, counters), str(path), metadata=meta)


def read_config(path) -> ModelConfig:
    with safe_open(str(path), framework="pt") as f:
        meta = f.metadata() or {}
    if "config" in meta:
        return ModelConfig.from_json(meta["config"])
    side = Path(path).with_name("config.json")
    if side.exists():
        return ModelConfig.from_json(json.loads(side.read_text()))
    raise ValueError(f"{path}: no config in __metadata__ and no config.json beside it")


def load_model(path, dtype=torch.float32, config: ModelConfig | None = None):
    """Build the model of the file's config and load its tensors (widened to `dtype`), in eval mode."""
    config = config or read_config(path)
    model = build(config)
    tensors = {}
    with safe_open(str(path), framework="pt") as f:
        for k in f.keys():
            tensors[canonical_key(k)] = f.get_tensor(k)
    want = model.state_dict()
    missing = [k for k in want if k not in tensors and not k.endswith("num_batches_tracked")]
    unexpected = [k for k in tensors if k not in want]
    shapes = [f"{k}: file {list(tensors[k].shape)} != model {list(want[k].shape)}"
              for k in want if k in tensors and tensors[k].shape != want[k].shape]
    bad = [f"{k} is not finite" for k, v in tensors.items() if v.is_floating_point() and not torch.isfinite(v).all()]
    problems = ([f"missing {k}" for k in missing] + [f"unexpected {k}" for k in unexpected] + shapes + bad)
    if problems:
        raise ValueError(f"{path}: " + "; ".join(problems))
    state = {k: (v.to(dtype) if v.is_floating_point() else v) for k, v in tensors.items()}
    model = model.to(dtype)
    model.load_state_dict(state, strict=False)
    return model.eval()


@torch.no_grad()
def randomize_(model, seed: int) -> None:
    """Seeded random weights that exercise every term: non-zero adaLN modulations (upstream
    initializes them to zero, which would hide the conditioning), BatchNorm running statistics
    away from (0, 1), LayerNorm affines away from (1, 0). Scales keep activations O(1)."""
    g = torch.Generator().manual_seed(seed)

    def normal(shape, std):
        return torch.randn(shape, generator=g, dtype=torch.float64) * std

    for name, p in list(model.named_parameters()) + list(model.named_buffers()):
        shape = p.shape
        if name.endswith("num_batches_tracked"):
            p.fill_(1000)
            continue
        if name.endswith("running_mean"):
            v = normal(shape, 0.2)
        elif name.endswith("running_var"):
            v = 0.5 + torch.rand(shape, generator=g, dtype=torch.float64)
        elif p.ndim == 1 and name.endswith("weight"):  # LayerNorm / BatchNorm gamma
            v = 1.0 + normal(shape, 0.1)
        elif name.endswith("bias"):
            v = normal(shape, 0.1)
        elif name.endswith(("cls_token", "position_embeddings", "pos_embedding")):
            v = normal(shape, 0.5)
        else:  # Linear / Conv / in_proj weights: unit-variance outputs
            fan_in = math.prod(shape[1:])
            v = normal(shape, 1.0 / math.sqrt(fan_in))
        p.copy_(v.to(p.dtype))
