"""safetensors export and import with the config (the upstream model tree as JSON) in
`__metadata__["config"]`.

Keys are the upstream names, no prefix. The ViT layer keys can be written in transformers 4.x
names (as released) or 5.x names; loading accepts both, as the Rust loader does.

A Hi-LeWM file is whole, or split: it holds the high level only, and its metadata names the LeWM
file that is its low level (`low_level_file`, relative to its own folder) with that file's
sha256 (`low_level_sha256`), so a shipped LeWM and the Hi-LeWM on it store the low level once.

A file may also be sharded (`save_model(max_file_bytes=...)`, for repositories that cap file
sizes): the main file holds some tensors and the config, and its metadata `shard_files` lists
the other files (relative to its folder) with their sha256; each shard names its main file in
`shard_of`. Loading the main file loads them all; a shard alone is refused.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import re
from collections import OrderedDict
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import save_file

from .config import ModelConfig
from .models import HiJEPA, LeWM, build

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


LOW_LEVEL_FILE = "low_level_file"
LOW_LEVEL_SHA256 = "low_level_sha256"
HIGH_LEVEL = tuple(m + "." for m in HiJEPA.HIGH_MODULES)
LEWM_MODULES = ("encoder.", "projector.", "action_encoder.", "predictor.", "pred_proj.")


def hilewm_name(lewm_key: str) -> str:
    """A LeWM tensor's name in a Hi-LeWM model: `predictor.*` -> `low_predictor.*`, `pred_proj.*`
    -> `low_pred_proj.*`; the encoder, projector and action encoder keep theirs."""
    for old, new in (("predictor.", "low_predictor."), ("pred_proj.", "low_pred_proj.")):
        if lewm_key.startswith(old):
            return new + lewm_key[len(old):]
    return lewm_key


def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


SHARD_FILES = "shard_files"
SHARD_OF = "shard_of"


def save_model(model, path, dtype="f32", vit_names=4, counters=True, extra_metadata=None, low_level=None,
               max_file_bytes=None) -> None:
    """Writes `model` with its config. `low_level`: a LeWM file that holds this Hi-LeWM model's
    low level (checked: its config and every tensor, as stored); then only the high level is
    written, naming that file (relative to `path`'s folder) and its sha256. `max_file_bytes`:
    no file over that size; tensors that do not fit the main file go, in order, into shards
    `NAME.shard-K.safetensors` beside it."""
    meta = {"config": model.config.to_json_string()}
    meta.update(extra_metadata or {})
    for k in (LOW_LEVEL_FILE, LOW_LEVEL_SHA256, SHARD_FILES, SHARD_OF):
        meta.pop(k, None)
    tensors = export_tensors(model, dtype, vit_names, counters)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    if low_level is not None:
        _check_holds_low_level(model, low_level)
        tensors = OrderedDict((k, v) for k, v in tensors.items() if k.startswith(HIGH_LEVEL))
        rel = os.path.relpath(Path(low_level).resolve(), Path(path).resolve().parent)
        meta[LOW_LEVEL_FILE] = Path(rel).as_posix()
        meta[LOW_LEVEL_SHA256] = file_sha256(low_level)
    if max_file_bytes is None:
        save_file(tensors, str(path), metadata=meta)
    else:
        _save_sharded(tensors, Path(path), meta, max_file_bytes)


# room for each file's JSON header (names, shapes, offsets, metadata)
_HEADER_ROOM = 1 << 16


def _save_sharded(tensors, path: Path, meta: dict, max_file_bytes: int) -> None:
    """Each file is written to a temporary name and renamed, the shards before the main file
    that records their digests (a crash in between leaves a main file whose shard digests do
    not match, which loading reports)."""
    groups, size = [[]], 0
    for k, v in tensors.items():
        n = v.numel() * v.element_size()
        if n + _HEADER_ROOM > max_file_bytes:
            raise ValueError(f"tensor {k} ({n} bytes) alone exceeds max_file_bytes {max_file_bytes}")
        if groups[-1] and size + n + _HEADER_ROOM > max_file_bytes:
            groups.append([])
            size = 0
        groups[-1].append(k)
        size += n

    def write(target: Path, keys, metadata):
        tmp = target.with_name(f".{target.name}.tmp-{os.getpid()}")
        save_file(OrderedDict((k, tensors[k]) for k in keys), str(tmp), metadata=metadata)
        os.replace(tmp, target)

    shards = []
    for i, keys in enumerate(groups[1:], 1):
        shard = path.with_name(f"{path.stem}.shard-{i}{path.suffix}")
        write(shard, keys, {SHARD_OF: path.name})
        shards.append({"file": shard.name, "sha256": file_sha256(shard)})
    write(path, groups[0], dict(meta, **{SHARD_FILES: json.dumps(shards)}) if shards else meta)


def model_files(path) -> list[Path]:
    """Every file a model file is made of: itself and its shards (not a split file's low level)."""
    with safe_open(str(path), framework="pt") as f:
        meta = f.metadata() or {}
    return [Path(path)] + [Path(path).parent / s["file"] for s in json.loads(meta.get(SHARD_FILES, "[]"))]


def _check_holds_low_level(model, low_level) -> None:
    """`low_level` must be a LeWM file of `model`'s low level, each tensor equal to the model's
    rounded to the file's dtype, so the split pair loads as the model it was written from."""
    if model.config.high is None:
        raise ValueError(f"only a Hi-LeWM model can be written on a low-level file ({low_level}); this is a LeWM")
    _check_low_config(read_config(low_level), model.config, low_level, "the model being written")
    meta, low = _read_tensors(low_level)
    if LOW_LEVEL_FILE in meta:
        raise ValueError(f"{low_level} names a low-level file itself; the low level must be a whole LeWM file")
    state = model.state_dict()
    counter = lambda k: k.endswith("num_batches_tracked")  # noqa: E731
    held = {hilewm_name(k) for k in low}
    differ = [k for k, v in low.items() if not counter(k)
              and (hilewm_name(k) not in state or not torch.equal(state[hilewm_name(k)].to("cpu", v.dtype), v))]
    differ += [f"{k} (missing)" for k in state if not k.startswith(HIGH_LEVEL) and not counter(k) and k not in held]
    if differ:
        raise ValueError(f"{low_level} does not hold the model's low level: {len(differ)} tensors differ or are "
                         f"not in it ({', '.join(differ[:5])}{', ...' if len(differ) > 5 else ''})")


def _check_low_config(low_cfg: ModelConfig, config: ModelConfig, low_path, of) -> None:
    if low_cfg.layout != "lewm":
        raise ValueError(f"{low_path} is a Hi-LeWM file; the low level of {of} must be a LeWM file")
    want = config.lewm_only()
    if low_cfg != want:
        a, b = low_cfg.to_json(), want.to_json()
        keys = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
        raise ValueError(f"{low_path} is not the low level of {of}: its config differs in {', '.join(keys) or 'values'}")


def _read_tensors(path):
    """(metadata, tensors under canonical names) of a model file, with its shards' tensors."""
    with safe_open(str(path), framework="pt") as f:
        meta, tensors = (f.metadata() or {}), {canonical_key(k): f.get_tensor(k) for k in f.keys()}
    if SHARD_OF in meta:
        raise ValueError(f"{path}: is a shard of {meta[SHARD_OF]}; load that file")
    try:
        shards = json.loads(meta.get(SHARD_FILES, "[]"))
        names = [(s["file"], s["sha256"]) for s in shards]
    except (ValueError, TypeError, KeyError):
        raise ValueError(f"{path}: '{SHARD_FILES}' is not a list of {{file, sha256}}") from None
    for name, want in names:
        shard = Path(path).parent / name
        if not shard.is_file():
            raise ValueError(f"{path}: its shard {shard} does not exist")
        got = file_sha256(shard)
        if got != want.lower():
            raise ValueError(f"{path}: its shard {shard} has sha256 {got}, not the recorded {want}")
        with safe_open(str(shard), framework="pt") as f:
            if (f.metadata() or {}).get(SHARD_OF) != Path(path).name:
                raise ValueError(f"{shard}: is not a shard of {path} (its '{SHARD_OF}' differs)")
            for k in f.keys():
                c = canonical_key(k)
                if c in tensors:
                    raise ValueError(f"{path}: tensor {c} is in more than one of its files (again in {shard})")
                tensors[c] = f.get_tensor(k)
    return meta, tensors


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
    meta, tensors = _read_tensors(path)
    split = []
    if LOW_LEVEL_FILE in meta:
        tensors, split = _with_low_level(path, meta, config, tensors)
    elif LOW_LEVEL_SHA256 in meta:
        raise ValueError(f"{path}: has '{LOW_LEVEL_SHA256}' but no '{LOW_LEVEL_FILE}' in its metadata")
    want = model.state_dict()
    missing = [k for k in want if k not in tensors and not k.endswith("num_batches_tracked")]
    unexpected = [k for k in tensors if k not in want]
    shapes = [f"{k}: file {list(tensors[k].shape)} != model {list(want[k].shape)}"
              for k in want if k in tensors and tensors[k].shape != want[k].shape]
    bad = [f"{k} is not finite" for k, v in tensors.items() if v.is_floating_point() and not torch.isfinite(v).all()]
    problems = split + ([f"missing {k}" for k in missing] + [f"unexpected {k}" for k in unexpected] + shapes + bad)
    if problems:
        raise ValueError(f"{path}: " + "; ".join(problems))
    state = {k: (v.to(dtype) if v.is_floating_point() else v) for k, v in tensors.items()}
    model = model.to(dtype)
    model.load_state_dict(state, strict=False)
    return model.eval()


def load_kind(path, flag: str, kind: type, wrong: str):
    """A model file given on the command line as `flag`, in f32, that must be a `kind`; an
    unreadable file or another kind of model ends the script with a message naming the flag
    (`wrong`: what is said of another kind)."""
    try:
        model = load_model(path, torch.float32)
    except Exception as e:  # noqa: BLE001 - any unreadable file is the same user error
        raise SystemExit(f"{flag}: {path} is not a loadable model file: {e}") from None
    if not isinstance(model, kind):
        raise SystemExit(f"{flag}: {path} {wrong}")
    return model


def load_lewm(path, flag: str) -> LeWM:
    """A LeWM file given on the command line as `flag` (`load_kind`)."""
    return load_kind(path, flag, LeWM, "is not a LeWM file")


def _with_low_level(path, meta, config: ModelConfig, high: dict):
    """The tensors of a split Hi-LeWM file (`high`) and of the LeWM file it names, in Hi-LeWM
    names, after checking that file's sha256 and config; and the tensors in the wrong file."""
    name = meta[LOW_LEVEL_FILE]
    if config.high is None:
        raise ValueError(f"{path}: is a LeWM file but names a low-level file ('{LOW_LEVEL_FILE}': '{name}')")
    want = meta.get(LOW_LEVEL_SHA256)
    if want is None:
        raise ValueError(f"{path}: names its low level '{name}' but has no '{LOW_LEVEL_SHA256}' to check it by")
    low_path = Path(path).parent / name
    if not low_path.is_file():
        raise ValueError(f"{path}: its low level is the LeWM file {low_path} ('{LOW_LEVEL_FILE}': '{name}'), "
                         "which does not exist")
    got = file_sha256(low_path)
    if got != want.lower():
        raise ValueError(f"{path}: its low level {low_path} has sha256 {got}, but it was made for a LeWM file "
                         f"with sha256 {want}: the LeWM file was changed or replaced")
    _check_low_config(read_config(low_path), config, low_path, path)
    low_meta, low = _read_tensors(low_path)
    if LOW_LEVEL_FILE in low_meta:
        raise ValueError(f"{low_path}: is the low level of {path} but names a low-level file itself")
    wrong = [f"unexpected {k} in {path} (a split file holds the high level only)" for k in high if not k.startswith(HIGH_LEVEL)]
    wrong += [f"unexpected {k} in {low_path} (not a LeWM tensor)" for k in low if not k.startswith(LEWM_MODULES)]
    merged = {k: v for k, v in high.items() if k.startswith(HIGH_LEVEL)}
    merged.update({hilewm_name(k): v for k, v in low.items() if k.startswith(LEWM_MODULES)})
    return merged, wrong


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
