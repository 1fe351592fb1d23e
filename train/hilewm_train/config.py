"""Model configs in the JSON form the Rust side reads (src/model/config/).

The on-disk form is the upstream hydra model tree as JSON (docs/models.md section 3) plus
hilewm's optional top-level keys `frameskip`, `action_dim`, `action_stats` and explicit ViT
sizes that override the `size` preset. `from_json` accepts what the Rust loader accepts and
`to_json` writes what the Rust `to_json` writes, so a file made here loads there unchanged.
"""
from __future__ import annotations

import copy
import json
from dataclasses import dataclass, replace
from typing import Any, Optional

VIT_SIZES = {"tiny": (192, 12, 3, 768), "small": (384, 12, 6, 1536), "base": (768, 12, 12, 3072)}


class ConfigError(ValueError):
    """A config that does not describe a valid model; the message names the key."""


@dataclass
class VitConfig:
    image_size: int
    patch_size: int
    hidden: int
    layers: int
    heads: int
    mlp: int

    @property
    def grid(self) -> int:
        return self.image_size // self.patch_size

    @property
    def tokens(self) -> int:
        return self.grid * self.grid + 1


@dataclass
class CnnConfig:
    """Conv encoder (hilewm's own, not upstream): per layer Conv2d(k, stride 2, padding k // 2)
    + GELU, then the feature map flattened in (channel, row, column) order -> Linear -> hidden."""

    image_size: int
    channels: list
    kernels: list
    hidden: int

    @property
    def final_size(self) -> int:
        return self.image_size >> len(self.channels)


@dataclass
class ProjConfig:
    input: int
    hidden: int
    output: int


@dataclass
class EmbedderConfig:
    input_dim: int
    smoothed_dim: int
    emb_dim: int
    mlp_scale: int


@dataclass
class PredictorConfig:
    num_frames: int
    dim: int
    depth: int
    heads: int
    dim_head: int
    mlp_dim: int
    dropout: float = 0.1
    emb_dropout: float = 0.0

    @property
    def inner(self) -> int:
        return self.heads * self.dim_head


@dataclass
class MacroEncoderConfig:
    input_dim: int
    latent_dim: int
    model_dim: int
    num_layers: int
    num_heads: int
    mlp_dim: int
    max_seq_len: int
    dropout: float = 0.1
    # A VQ codebook after output_proj (the paper's VQ macro-actions), None: continuous.
    vq: "VqConfig | None" = None


@dataclass
class VqConfig:
    """`latent_action_encoder.vq`: each latent is replaced by its nearest of `codebook_size`
    codes, `code_dim` (= latent_dim) wide."""
    codebook_size: int
    code_dim: int


@dataclass
class HighConfig:
    predictor: PredictorConfig
    pred_proj: ProjConfig
    macro_encoder: MacroEncoderConfig
    history: int


@dataclass
class ActionStats:
    mean: list
    std: list


@dataclass
class ModelConfig:
    """layout is "lewm" (`predictor`, `pred_proj`) or "hilewm" (`low_*`, `high_*`, ...)."""

    layout: str
    encoder: "VitConfig | CnnConfig"
    projector: ProjConfig
    action_encoder: EmbedderConfig
    predictor: PredictorConfig
    pred_proj: ProjConfig
    history: int
    frameskip: int
    action_dim: int
    action_stats: Optional[ActionStats] = None
    high: Optional[HighConfig] = None

    @property
    def latent_dim(self) -> int:
        return self.projector.output

    @property
    def block_dim(self) -> int:
        return self.action_encoder.input_dim

    @property
    def low_predictor_prefix(self) -> str:
        return "predictor" if self.layout == "lewm" else "low_predictor"

    @property
    def low_pred_proj_prefix(self) -> str:
        return "pred_proj" if self.layout == "lewm" else "low_pred_proj"

    def copy(self) -> "ModelConfig":
        return copy.deepcopy(self)

    def lewm_only(self) -> "ModelConfig":
        """The same low level in the LeWM-only layout."""
        return replace(self.copy(), layout="lewm", high=None)

    def validate(self) -> None:
        p = []
        d = self.latent_dim
        e = self.encoder
        if isinstance(e, CnnConfig):
            n = len(e.channels)
            if n == 0 or len(e.kernels) != n:
                p.append(f"encoder: {n} channels and {len(e.kernels)} kernel_sizes; give one of each per conv layer")
            elif e.image_size == 0 or e.image_size % (1 << n) != 0:
                p.append(f"encoder image_size {e.image_size} is not a multiple of 2^{n} ({n} stride-2 convs)")
            if any(k % 2 == 0 for k in e.kernels) or 0 in e.channels or e.hidden == 0:
                p.append("encoder kernel_sizes must be odd, channels and hidden_size > 0")
        else:
            if e.patch_size == 0 or e.image_size % e.patch_size != 0:
                p.append(f"encoder image_size {e.image_size} is not a multiple of patch_size {e.patch_size}")
            if e.heads == 0 or e.hidden % e.heads != 0:
                p.append(f"encoder hidden {e.hidden} is not divisible by its {e.heads} heads")
        if self.projector.input != e.hidden:
            p.append(f"projector input_dim {self.projector.input} != encoder hidden {e.hidden}")
        if self.predictor.dim != d:
            p.append(f"predictor width {self.predictor.dim} != latent dim {d}")
        if self.pred_proj.input != d or self.pred_proj.output != d:
            p.append(f"pred_proj must map {d} -> {d}")
        if self.action_encoder.emb_dim != d:
            p.append(f"action_encoder emb_dim {self.action_encoder.emb_dim} != latent dim {d}")
        if self.frameskip == 0 or self.action_dim * self.frameskip != self.action_encoder.input_dim:
            p.append(
                f"action_encoder input_dim {self.action_encoder.input_dim} != frameskip "
                f"{self.frameskip} x action_dim {self.action_dim}"
            )
        if self.action_stats is not None:
            s = self.action_stats
            if len(s.mean) != self.action_dim or len(s.std) != self.action_dim:
                p.append(f"action_stats must have {self.action_dim} means and stds")
            elif any(not (v > 0.0) for v in s.std):
                p.append("action_stats std must be > 0")
        preds = [("predictor", self.predictor)]
        if self.high is not None:
            preds.append(("high_predictor", self.high.predictor))
        for name, c in preds:
            if min(c.num_frames, c.depth, c.heads, c.dim_head) == 0:
                p.append(f"{name}: num_frames, depth, heads and dim_head must be > 0")
        if self.high is not None:
            h = self.high
            if h.predictor.dim != d:
                p.append(f"high_predictor width {h.predictor.dim} != latent dim {d}")
            m = h.macro_encoder
            if m.input_dim != self.block_dim:
                p.append(f"latent_action_encoder input_dim {m.input_dim} != action block width {self.block_dim}")
            if m.num_heads == 0 or m.model_dim % m.num_heads != 0:
                p.append(f"latent_action_encoder model_dim {m.model_dim} not divisible by {m.num_heads} heads")
            if h.pred_proj.input != d or h.pred_proj.output != d:
                p.append("high_pred_proj must map D -> D")
            if m.vq is not None:
                if m.vq.codebook_size < 1:
                    p.append("latent_action_encoder.vq.codebook_size must be >= 1")
                if m.vq.code_dim != m.latent_dim:
                    p.append(f"latent_action_encoder.vq.code_dim {m.vq.code_dim} != latent_dim {m.latent_dim} "
                             "(the nearest code replaces the latent)")
        if p:
            raise ConfigError("; ".join(p))

    # ----- JSON (the upstream hydra tree, as config.rs writes it) -----

    def to_json(self) -> dict:
        e = self.encoder

        def pred(c: PredictorConfig) -> dict:
            return {"num_frames": c.num_frames, "input_dim": c.dim, "hidden_dim": c.dim, "output_dim": c.dim,
                    "depth": c.depth, "heads": c.heads, "mlp_dim": c.mlp_dim, "dim_head": c.dim_head,
                    "dropout": c.dropout, "emb_dropout": c.emb_dropout}

        def proj(c: ProjConfig) -> dict:
            return {"input_dim": c.input, "hidden_dim": c.hidden, "output_dim": c.output,
                    "norm_fn": {"_target_": "torch.nn.BatchNorm1d"}}

        if isinstance(e, CnnConfig):
            enc = {"_target_": "hilewm.cnn", "kind": "cnn", "image_size": e.image_size,
                   "channels": list(e.channels), "kernel_sizes": list(e.kernels), "hidden_size": e.hidden}
        else:
            enc = {"_target_": "stable_worldmodel.wm.utils.vit_hf", "size": "custom",
                   "patch_size": e.patch_size, "image_size": e.image_size, "pretrained": False,
                   "hidden_size": e.hidden, "num_hidden_layers": e.layers,
                   "num_attention_heads": e.heads, "intermediate_size": e.mlp}
        v: dict[str, Any] = {
            "encoder": enc,
            "projector": proj(self.projector),
            "action_encoder": {"input_dim": self.action_encoder.input_dim,
                               "smoothed_dim": self.action_encoder.smoothed_dim,
                               "emb_dim": self.action_encoder.emb_dim,
                               "mlp_scale": self.action_encoder.mlp_scale},
            "history_size": self.history,
            "frameskip": self.frameskip,
            "action_dim": self.action_dim,
        }
        if self.high is None:
            v["_target_"] = "stable_worldmodel.wm.lewm.LeWM"
            v["predictor"] = pred(self.predictor)
            v["pred_proj"] = proj(self.pred_proj)
        else:
            h = self.high
            g = h.macro_encoder
            v["_target_"] = "hi_jepa.HiJEPA"
            v["low_predictor"] = pred(self.predictor)
            v["low_pred_proj"] = proj(self.pred_proj)
            v["high_predictor"] = pred(h.predictor)
            v["high_pred_proj"] = proj(h.pred_proj)
            v["latent_action_encoder"] = {"input_dim": g.input_dim, "latent_dim": g.latent_dim,
                                          "model_dim": g.model_dim, "num_layers": g.num_layers,
                                          "num_heads": g.num_heads, "mlp_dim": g.mlp_dim,
                                          "dropout": g.dropout, "max_seq_len": g.max_seq_len}
            if g.vq is not None:
                v["latent_action_encoder"]["vq"] = {"codebook_size": g.vq.codebook_size, "code_dim": g.vq.code_dim}
            v["macro_to_condition"] = {"in_features": g.latent_dim, "out_features": h.predictor.dim}
            v["high_history_size"] = h.history
        if self.action_stats is not None:
            v["action_stats"] = {"mean": list(self.action_stats.mean), "std": list(self.action_stats.std)}
        return v

    def to_json_string(self) -> str:
        return json.dumps(self.to_json(), separators=(",", ":"))

    @staticmethod
    def from_json(v: Any) -> "ModelConfig":
        if isinstance(v, (str, bytes)):
            v = json.loads(v)
        root = _Obj(v, "")
        encoder = _encoder_from(root.child("encoder"))
        hi = root.has("high_predictor")
        pn, ppn = ("low_predictor", "low_pred_proj") if hi else ("predictor", "pred_proj")
        ae = root.child("action_encoder")
        input_dim = ae.int("input_dim")
        action_encoder = EmbedderConfig(input_dim, ae.opt_int("smoothed_dim", input_dim),
                                        ae.int("emb_dim"), ae.opt_int("mlp_scale", 4))
        frameskip = root.opt_int("frameskip", 5)
        action_dim = root.opt_int("action_dim", None)
        if action_dim is None:
            if frameskip > 0 and input_dim % frameskip == 0:
                action_dim = input_dim // frameskip
            else:
                raise ConfigError(f"action_encoder.input_dim {input_dim} is not a multiple of frameskip {frameskip}")
        stats = None
        if v.get("action_stats") is not None:
            s = root.child("action_stats")
            stats = ActionStats(s.float_list("mean"), s.float_list("std"))
        high = None
        if hi:
            g = root.child("latent_action_encoder")
            me = MacroEncoderConfig(g.int("input_dim"), g.int("latent_dim"), g.int("model_dim"),
                                    g.int("num_layers"), g.int("num_heads"), g.int("mlp_dim"),
                                    g.opt_int("max_seq_len", 15), g.opt_float("dropout", 0.1))
            if g.has("vq"):
                q = g.child("vq")
                me.vq = VqConfig(q.int("codebook_size"), q.int("code_dim"))
            if root.has("macro_to_condition"):
                inf = root.child("macro_to_condition").opt_int("in_features", me.latent_dim)
                if inf != me.latent_dim:
                    raise ConfigError(f"macro_to_condition.in_features {inf} != latent_action_encoder.latent_dim {me.latent_dim}")
            high = HighConfig(_predictor_from(root.child("high_predictor")),
                              _proj_from(root.child("high_pred_proj")), me,
                              root.opt_int("high_history_size", 4))
        c = ModelConfig(
            layout="hilewm" if hi else "lewm",
            encoder=encoder,
            projector=_proj_from(root.child("projector")),
            action_encoder=action_encoder,
            predictor=_predictor_from(root.child(pn)),
            pred_proj=_proj_from(root.child(ppn)),
            history=root.opt_int("history_size", 3),
            frameskip=frameskip,
            action_dim=action_dim,
            action_stats=stats,
            high=high,
        )
        c.validate()
        return c


def _encoder_from(enc: "_Obj") -> "VitConfig | CnnConfig":
    kind = enc.opt_str("kind") or "vit"
    if kind == "cnn":
        return CnnConfig(enc.int("image_size"), enc.int_list("channels"), enc.int_list("kernel_sizes"),
                         enc.int("hidden_size"))
    if kind != "vit":
        raise ConfigError(f"encoder.kind '{kind}' is not one of vit, cnn")
    size = enc.opt_str("size")
    if size in VIT_SIZES:
        hidden, layers, heads, mlp = VIT_SIZES[size]
    elif size in (None, "custom"):
        hidden = layers = heads = mlp = 0
    else:
        raise ConfigError(f"encoder.size '{size}' is not one of tiny, small, base, custom")
    hidden = enc.opt_int("hidden_size", hidden)
    layers = enc.opt_int("num_hidden_layers", layers)
    heads = enc.opt_int("num_attention_heads", heads)
    mlp = enc.opt_int("intermediate_size", mlp)
    if 0 in (hidden, layers, heads, mlp):
        raise ConfigError("encoder: give a size preset (tiny/small/base) or hidden_size, "
                          "num_hidden_layers, num_attention_heads and intermediate_size")
    return VitConfig(enc.opt_int("image_size", 224), enc.opt_int("patch_size", 14), hidden, layers, heads, mlp)


def _predictor_from(o: "_Obj") -> PredictorConfig:
    hidden = o.int("hidden_dim")
    for k in ("input_dim", "output_dim"):
        w = o.opt_int(k, None)
        if w is not None and w != hidden:
            raise ConfigError(f"{o.key(k)} = {w} differs from hidden_dim {hidden}: predictors with "
                              "input/output projections are not supported")
    return PredictorConfig(o.int("num_frames"), hidden, o.int("depth"), o.int("heads"),
                           o.opt_int("dim_head", 64), o.int("mlp_dim"),
                           o.opt_float("dropout", 0.0), o.opt_float("emb_dropout", 0.0))


def _proj_from(o: "_Obj") -> ProjConfig:
    inp = o.int("input_dim")
    return ProjConfig(inp, o.opt_int("hidden_dim", 2048), o.opt_int("output_dim", inp))


class _Obj:
    """A JSON object with its dotted path, for error messages that name the key."""

    def __init__(self, v: Any, path: str):
        if not isinstance(v, dict):
            raise ConfigError(f"'{path or '<root>'}' must be an object")
        self.v, self.path = v, path

    def key(self, k: str) -> str:
        return f"{self.path}.{k}" if self.path else k

    def has(self, k: str) -> bool:
        return self.v.get(k) is not None

    def child(self, k: str) -> "_Obj":
        if k not in self.v:
            raise ConfigError(f"missing '{self.key(k)}'")
        return _Obj(self.v[k], self.key(k))

    def opt_int(self, k: str, default):
        x = self.v.get(k)
        if x is None:
            return default
        if isinstance(x, bool) or not isinstance(x, int) or x < 0:
            raise ConfigError(f"'{self.key(k)}' must be a non-negative integer, got {x!r}")
        return x

    def int(self, k: str) -> int:
        x = self.opt_int(k, None)
        if x is None:
            raise ConfigError(f"missing '{self.key(k)}'")
        return x

    def opt_float(self, k: str, default: float) -> float:
        x = self.v.get(k)
        if x is None:
            return default
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise ConfigError(f"'{self.key(k)}' must be a number, got {x!r}")
        return float(x)

    def opt_str(self, k: str):
        x = self.v.get(k)
        if x is None:
            return None
        if not isinstance(x, str):
            raise ConfigError(f"'{self.key(k)}' must be a string, got {x!r}")
        return x

    def int_list(self, k: str) -> list:
        x = self.v.get(k)
        if not isinstance(x, list) or not all(isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in x):
            raise ConfigError(f"'{self.key(k)}' must be a list of non-negative integers")
        return list(x)

    def float_list(self, k: str) -> list:
        x = self.v.get(k)
        if not isinstance(x, list) or not all(isinstance(f, (int, float)) and not isinstance(f, bool) for f in x):
            raise ConfigError(f"'{self.key(k)}' must be a list of numbers")
        return [float(f) for f in x]


# ----- presets (the same as config.rs) -----

def lewm_pusht() -> ModelConfig:
    """The published PushT LeWM (18,034,478 parameters)."""
    return ModelConfig(
        layout="lewm",
        encoder=VitConfig(224, 14, 192, 12, 3, 768),
        projector=ProjConfig(192, 2048, 192),
        action_encoder=EmbedderConfig(10, 10, 192, 4),
        predictor=PredictorConfig(3, 192, 6, 16, 64, 2048),
        pred_proj=ProjConfig(192, 2048, 192),
        history=3, frameskip=5, action_dim=2,
    )


def hilewm_pusht() -> ModelConfig:
    """The published PushT Hi-LeWM (LeWM + a 12,491,936-parameter high level)."""
    c = lewm_pusht()
    c.layout = "hilewm"
    c.high = HighConfig(
        predictor=replace(c.predictor, num_frames=4),
        pred_proj=replace(c.pred_proj),
        macro_encoder=MacroEncoderConfig(10, 32, 192, 2, 4, 768, 15),
        history=4,
    )
    return c


def tiny() -> ModelConfig:
    """A tiny Hi-LeWM for tests: width 32, one block, 28x28 images."""
    return ModelConfig(
        layout="hilewm",
        encoder=VitConfig(28, 7, 32, 1, 2, 64),
        projector=ProjConfig(32, 64, 32),
        action_encoder=EmbedderConfig(10, 10, 32, 4),
        predictor=PredictorConfig(3, 32, 1, 2, 16, 64),
        pred_proj=ProjConfig(32, 64, 32),
        history=3, frameskip=5, action_dim=2,
        action_stats=ActionStats([0.0, 0.0], [1.0, 1.0]),
        high=HighConfig(
            predictor=PredictorConfig(4, 32, 1, 2, 16, 64),
            pred_proj=ProjConfig(32, 64, 32),
            macro_encoder=MacroEncoderConfig(10, 8, 32, 1, 2, 64, 15),
            history=4,
        ),
    )


PRESETS = {"lewm-pusht": lewm_pusht, "hilewm-pusht": hilewm_pusht, "tiny": tiny}


def preset(name: str) -> ModelConfig:
    if name not in PRESETS:
        raise ConfigError(f"unknown model preset '{name}' (known: {', '.join(PRESETS)})")
    return PRESETS[name]()
