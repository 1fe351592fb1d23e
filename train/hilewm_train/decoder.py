"""The latent-to-pixel decoder probe (diagnostics only; docs/models.md section 5).

A query-based transformer from ONE latent z [D] to an image: z -> Linear(D, width) is the single
memory token; a learned grid of (S / patch)^2 patch queries goes through `depth` pre-LayerNorm
residual blocks (self-attention over the queries, cross-attention to the memory token, GELU
MLP), a final LayerNorm and a linear patch head to patch * patch * 3 numbers per query:
ImageNet-normalized pixels (the encoder's input normalization), pixel (ky, kx, c) of patch
(gy, gx) at image row gy * patch + ky, column gx * patch + kx. Output [B, S, S, 3].

With one memory token the cross-attention's softmax weight is exactly 1, so its output is
proj(v(memory)) for every query: its query projection and `norm2` do not change the output
(kept for the paper's block form). The file: the state_dict below with
`__metadata__["config"]` = DecoderConfig JSON (`"kind": "latent_decoder"`).
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from safetensors import safe_open
from safetensors.torch import save_file
from torch import nn

from .modules import IMAGENET_MEAN, IMAGENET_STD

KIND = "latent_decoder"
LN_EPS = 1e-5
DTYPES = {"f32": torch.float32, "f16": torch.float16, "bf16": torch.bfloat16}


@dataclass
class DecoderConfig:
    latent_dim: int = 192
    image_size: int = 64
    patch_size: int = 8
    width: int = 256
    depth: int = 4
    heads: int = 4
    mlp_ratio: int = 4

    @property
    def grid(self) -> int:
        return self.image_size // self.patch_size

    def validate(self) -> "DecoderConfig":
        for k, v in asdict(self).items():
            if not isinstance(v, int) or isinstance(v, bool) or v <= 0:
                raise ValueError(f"decoder config: {k} must be a positive integer, got {v!r}")
        if self.image_size % self.patch_size:
            raise ValueError(f"decoder config: image_size {self.image_size} is not a multiple of patch_size {self.patch_size}")
        if self.width % self.heads:
            raise ValueError(f"decoder config: width {self.width} is not a multiple of heads {self.heads}")
        return self

    def to_json(self) -> dict:
        return {"kind": KIND, **asdict(self)}

    @staticmethod
    def from_json(v: dict) -> "DecoderConfig":
        if not isinstance(v, dict) or v.get("kind") != KIND:
            raise ValueError(f"not a latent decoder config (its \"kind\" is {v.get('kind') if isinstance(v, dict) else None!r}, "
                             f"not \"{KIND}\")")
        fields = set(DecoderConfig.__dataclass_fields__)
        unknown = sorted(set(v) - fields - {"kind"})
        if unknown:
            raise ValueError(f"decoder config: unknown keys {', '.join(unknown)}")
        missing = sorted(fields - set(v))
        if missing:
            raise ValueError(f"decoder config: missing keys {', '.join(missing)}")
        return DecoderConfig(**{k: v[k] for k in fields}).validate()


class SelfAttention(nn.Module):
    def __init__(self, width: int, heads: int):
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(width, 3 * width)
        self.proj = nn.Linear(width, width)

    def forward(self, x):
        b, n, w = x.shape
        q, k, v = self.qkv(x).view(b, n, 3, self.heads, w // self.heads).permute(2, 0, 3, 1, 4)
        return self.proj(F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(b, n, w))


class CrossAttention(nn.Module):
    def __init__(self, width: int, heads: int):
        super().__init__()
        self.heads = heads
        self.q = nn.Linear(width, width)
        self.kv = nn.Linear(width, 2 * width)
        self.proj = nn.Linear(width, width)

    def forward(self, x, memory):
        b, n, w = x.shape
        m = memory.shape[1]
        q = self.q(x).view(b, n, self.heads, w // self.heads).transpose(1, 2)
        k, v = self.kv(memory).view(b, m, 2, self.heads, w // self.heads).permute(2, 0, 3, 1, 4)
        return self.proj(F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(b, n, w))


class Mlp(nn.Module):
    def __init__(self, width: int, ratio: int):
        super().__init__()
        self.fc1 = nn.Linear(width, ratio * width)
        self.fc2 = nn.Linear(ratio * width, width)

    def forward(self, x):
        return self.fc2(F.gelu(self.fc1(x)))


class Block(nn.Module):
    def __init__(self, c: DecoderConfig):
        super().__init__()
        self.norm1 = nn.LayerNorm(c.width, eps=LN_EPS)
        self.self_attn = SelfAttention(c.width, c.heads)
        self.norm2 = nn.LayerNorm(c.width, eps=LN_EPS)
        self.cross_attn = CrossAttention(c.width, c.heads)
        self.norm3 = nn.LayerNorm(c.width, eps=LN_EPS)
        self.mlp = Mlp(c.width, c.mlp_ratio)

    def forward(self, x, memory):
        x = x + self.self_attn(self.norm1(x))
        x = x + self.cross_attn(self.norm2(x), memory)
        return x + self.mlp(self.norm3(x))


class LatentDecoder(nn.Module):
    def __init__(self, config: DecoderConfig):
        super().__init__()
        self.config = config.validate()
        c = config
        self.latent_proj = nn.Linear(c.latent_dim, c.width)
        self.queries = nn.Parameter(torch.randn(c.grid * c.grid, c.width) * 0.02)
        self.blocks = nn.ModuleList(Block(c) for _ in range(c.depth))
        self.norm = nn.LayerNorm(c.width, eps=LN_EPS)
        self.head = nn.Linear(c.width, c.patch_size * c.patch_size * 3)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        """z [B, latent_dim] -> ImageNet-normalized images [B, S, S, 3]."""
        c = self.config
        if z.ndim != 2 or z.shape[1] != c.latent_dim:
            raise ValueError(f"latents must be [B, {c.latent_dim}], got {list(z.shape)}")
        memory = self.latent_proj(z)[:, None]
        x = self.queries[None].expand(z.shape[0], -1, -1)
        for blk in self.blocks:
            x = blk(x, memory)
        out = self.head(self.norm(x))  # [B, g*g, p*p*3]
        g, p = c.grid, c.patch_size
        return out.view(-1, g, g, p, p, 3).permute(0, 1, 3, 2, 4, 5).reshape(-1, g * p, g * p, 3)


def normalize_frames(pixels: torch.Tensor, dtype=torch.float32) -> torch.Tensor:
    """uint8 [B, S, S, 3] -> ImageNet-normalized [B, S, S, 3] (the decoder's target)."""
    mean = torch.tensor(IMAGENET_MEAN, dtype=dtype, device=pixels.device)
    std = torch.tensor(IMAGENET_STD, dtype=dtype, device=pixels.device)
    return (pixels.to(dtype) / 255.0 - mean) / std


def to_unit(x: torch.Tensor) -> torch.Tensor:
    """Normalized [B, S, S, 3] -> pixels in [0, 1] (clamped)."""
    mean = torch.tensor(IMAGENET_MEAN, dtype=x.dtype, device=x.device)
    std = torch.tensor(IMAGENET_STD, dtype=x.dtype, device=x.device)
    return (x * std + mean).clamp(0.0, 1.0)


def psnr(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per-image PSNR (dB) of [0, 1] images [B, S, S, 3]."""
    mse = (pred - target).pow(2).flatten(1).mean(1)
    return 10.0 * torch.log10(1.0 / mse.clamp_min(1e-10))


def ssim(pred: torch.Tensor, target: torch.Tensor, window: int = 11, sigma: float = 1.5) -> torch.Tensor:
    """Per-image SSIM of [0, 1] images [B, S, S, 3]: Gaussian window (11, sigma 1.5), C1 = 0.01^2,
    C2 = 0.03^2, valid positions only, mean over positions and channels (Wang et al. 2004)."""
    window = min(window, pred.shape[1])
    ax = torch.arange(window, dtype=pred.dtype, device=pred.device) - (window - 1) / 2
    g = torch.exp(-ax ** 2 / (2 * sigma ** 2))
    g = g / g.sum()
    k = (g[:, None] * g[None, :]).expand(3, 1, window, window)
    x, y = pred.permute(0, 3, 1, 2), target.permute(0, 3, 1, 2)

    def blur(t):
        return F.conv2d(t, k, groups=3)

    mx, my = blur(x), blur(y)
    sxx, syy, sxy = blur(x * x) - mx ** 2, blur(y * y) - my ** 2, blur(x * y) - mx * my
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    s = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx ** 2 + my ** 2 + c1) * (sxx + syy + c2))
    return s.flatten(1).mean(1)


@torch.no_grad()
def randomize_decoder_(model: LatentDecoder, seed: int) -> None:
    """Seeded random weights for fixtures: LayerNorm affines away from (1, 0), unit-variance
    Linear outputs, O(1) queries."""
    g = torch.Generator().manual_seed(seed)
    for name, p in model.named_parameters():
        if p.ndim == 1 and name.endswith("weight"):
            v = 1.0 + 0.1 * torch.randn(p.shape, generator=g, dtype=torch.float64)
        elif name.endswith("bias"):
            v = 0.1 * torch.randn(p.shape, generator=g, dtype=torch.float64)
        elif name == "queries":
            v = torch.randn(p.shape, generator=g, dtype=torch.float64)
        else:
            v = torch.randn(p.shape, generator=g, dtype=torch.float64) / math.sqrt(p.shape[1])
        p.copy_(v.to(p.dtype))


def save_decoder(model: LatentDecoder, path, dtype: str = "f32", extra_metadata=None) -> None:
    tensors = {k: v.detach().to("cpu", DTYPES[dtype]).contiguous() for k, v in model.state_dict().items()}
    meta = {"config": json.dumps(model.config.to_json())}
    meta.update(extra_metadata or {})
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    save_file(tensors, str(path), metadata=meta)


def load_decoder(path, dtype=torch.float32) -> LatentDecoder:
    """A decoder file, its tensors widened to `dtype`; a file that is not a decoder, or has
    missing, unexpected or mis-shaped tensors, is a ValueError naming each problem."""
    with safe_open(str(path), framework="pt") as f:
        meta = f.metadata() or {}
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    if "config" not in meta:
        raise ValueError(f"{path}: not a latent decoder file (no 'config' in its metadata)")
    try:
        config = DecoderConfig.from_json(json.loads(meta["config"]))
    except (ValueError, TypeError) as e:
        raise ValueError(f"{path}: {e}") from None
    model = LatentDecoder(config)
    want = model.state_dict()
    problems = [f"missing {k}" for k in want if k not in tensors]
    problems += [f"unexpected {k}" for k in tensors if k not in want]
    problems += [f"{k}: file {list(tensors[k].shape)} != model {list(want[k].shape)}"
                 for k in want if k in tensors and tensors[k].shape != want[k].shape]
    if problems:
        raise ValueError(f"{path}: " + "; ".join(problems))
    model = model.to(dtype)
    model.load_state_dict({k: v.to(dtype) for k, v in tensors.items()})
    return model.eval()
