"""Building blocks whose attribute names reproduce the upstream state_dict keys exactly.

Encoder: the Hugging Face `ViTModel` layout (transformers 4.x names), written in plain torch.
Predictor, projector and action embedder: the LeWM modules (`module.py` of le-wm /
`stable_worldmodel.wm.lewm`). Macro-action encoder: Hi-LeWM's latent action encoder.
The numerical contract is docs/models.md; comments point at its sections.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .config import CnnConfig, EmbedderConfig, MacroEncoderConfig, PredictorConfig, ProjConfig, VitConfig

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


# ----- 1.1 encoder: ViT in the HF layout -----

class _PatchEmbeddings(nn.Module):
    def __init__(self, c: VitConfig):
        super().__init__()
        self.projection = nn.Conv2d(3, c.hidden, kernel_size=c.patch_size, stride=c.patch_size)

    def forward(self, x):
        # [B,C,gh,gw] -> [B, gh*gw, C]: patches row-major over (row, col).
        return self.projection(x).flatten(2).transpose(1, 2)


class _ViTEmbeddings(nn.Module):
    def __init__(self, c: VitConfig):
        super().__init__()
        self.cls_token = nn.Parameter(torch.zeros(1, 1, c.hidden))
        self.patch_embeddings = _PatchEmbeddings(c)
        self.position_embeddings = nn.Parameter(torch.zeros(1, c.tokens, c.hidden))
        self.dropout = nn.Dropout(0.0)

    def forward(self, pixel_values):
        x = self.patch_embeddings(pixel_values)
        cls = self.cls_token.expand(x.shape[0], -1, -1)
        x = torch.cat([cls, x], dim=1)
        if x.shape[1] != self.position_embeddings.shape[1]:
            raise ValueError(f"image gives {x.shape[1]} tokens, position_embeddings hold "
                             f"{self.position_embeddings.shape[1]}")
        return self.dropout(x + self.position_embeddings)


class _ViTSelfAttention(nn.Module):
    def __init__(self, c: VitConfig):
        super().__init__()
        self.heads = c.heads
        self.query = nn.Linear(c.hidden, c.hidden)
        self.key = nn.Linear(c.hidden, c.hidden)
        self.value = nn.Linear(c.hidden, c.hidden)

    def forward(self, x):
        b, t, d = x.shape
        q, k, v = (m(x).view(b, t, self.heads, d // self.heads).transpose(1, 2)
                   for m in (self.query, self.key, self.value))
        out = F.scaled_dot_product_attention(q, k, v)
        return out.transpose(1, 2).reshape(b, t, d)


class _ViTSelfOutput(nn.Module):
    def __init__(self, c: VitConfig):
        super().__init__()
        self.dense = nn.Linear(c.hidden, c.hidden)
        self.dropout = nn.Dropout(0.0)

    def forward(self, x):
        return self.dropout(self.dense(x))


class _ViTAttention(nn.Module):
    def __init__(self, c: VitConfig):
        super().__init__()
        self.attention = _ViTSelfAttention(c)
        self.output = _ViTSelfOutput(c)

    def forward(self, x):
        return self.output(self.attention(x))


class _ViTIntermediate(nn.Module):
    def __init__(self, c: VitConfig):
        super().__init__()
        self.dense = nn.Linear(c.hidden, c.mlp)

    def forward(self, x):
        return F.gelu(self.dense(x))


class _ViTOutput(nn.Module):
    def __init__(self, c: VitConfig):
        super().__init__()
        self.dense = nn.Linear(c.mlp, c.hidden)
        self.dropout = nn.Dropout(0.0)

    def forward(self, x):
        return self.dropout(self.dense(x))


class _ViTLayer(nn.Module):
    def __init__(self, c: VitConfig):
        super().__init__()
        self.attention = _ViTAttention(c)
        self.intermediate = _ViTIntermediate(c)
        self.output = _ViTOutput(c)
        self.layernorm_before = nn.LayerNorm(c.hidden, eps=1e-12)
        self.layernorm_after = nn.LayerNorm(c.hidden, eps=1e-12)

    def forward(self, x):
        x = x + self.attention(self.layernorm_before(x))
        return x + self.output(self.intermediate(self.layernorm_after(x)))


class _ViTEncoder(nn.Module):
    def __init__(self, c: VitConfig):
        super().__init__()
        self.layer = nn.ModuleList([_ViTLayer(c) for _ in range(c.layers)])

    def forward(self, x):
        for layer in self.layer:
            x = layer(x)
        return x


class ViTEncoder(nn.Module):
    """HF `ViTModel(add_pooling_layer=False)`; returns the last hidden state [B, T, hidden]."""

    def __init__(self, c: VitConfig):
        super().__init__()
        self.config = c
        self.embeddings = _ViTEmbeddings(c)
        self.encoder = _ViTEncoder(c)
        self.layernorm = nn.LayerNorm(c.hidden, eps=1e-12)

    def forward(self, pixel_values):
        return self.layernorm(self.encoder(self.embeddings(pixel_values)))

    def embed(self, pixel_values):
        """The image embedding [B, hidden]: the CLS token of the last hidden state."""
        return self(pixel_values)[:, 0]


class CnnEncoder(nn.Module):
    """hilewm's conv encoder: per layer Conv2d(k, stride 2, padding k // 2) + GELU, the last
    feature map flattened (channel, row, column) -> Linear -> [B, hidden]. Far cheaper to train
    than a ViT on 64 px frames, and it learns the block's angle within minutes on a CPU."""

    def __init__(self, c: CnnConfig):
        super().__init__()
        self.config = c
        ins = [3, *c.channels[:-1]]
        self.convs = nn.ModuleList([nn.Conv2d(i, o, k, stride=2, padding=k // 2)
                                    for i, o, k in zip(ins, c.channels, c.kernels)])
        self.fc = nn.Linear(c.channels[-1] * c.final_size ** 2, c.hidden)

    def embed(self, pixel_values):
        x = pixel_values
        for conv in self.convs:
            x = F.gelu(conv(x))
        return self.fc(x.flatten(1))


def build_encoder(c: "VitConfig | CnnConfig") -> nn.Module:
    return CnnEncoder(c) if isinstance(c, CnnConfig) else ViTEncoder(c)


def preprocess_pixels(pixels: torch.Tensor, dtype=torch.float32) -> torch.Tensor:
    """uint8 [B,H,W,3] -> ImageNet-normalized [B,3,H,W] (docs/models.md 1.1)."""
    if pixels.dtype != torch.uint8 or pixels.ndim != 4 or pixels.shape[-1] != 3:
        raise ValueError(f"pixels must be uint8 [B,H,W,3], got {pixels.dtype} {list(pixels.shape)}")
    x = pixels.to(dtype) / 255.0
    mean = torch.tensor(IMAGENET_MEAN, dtype=dtype, device=pixels.device)
    std = torch.tensor(IMAGENET_STD, dtype=dtype, device=pixels.device)
    return ((x - mean) / std).permute(0, 3, 1, 2).contiguous()


# ----- 1.2 projector / pred_proj -----

class MLP(nn.Module):
    """Linear -> BatchNorm1d -> GELU -> Linear as `net.0..3`."""

    def __init__(self, c: ProjConfig):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(c.input, c.hidden),
            nn.BatchNorm1d(c.hidden),
            nn.GELU(),
            nn.Linear(c.hidden, c.output),
        )

    def forward(self, x):
        # BatchNorm1d wants [N, C]: fold any leading dims.
        lead = x.shape[:-1]
        return self.net(x.reshape(-1, x.shape[-1])).reshape(*lead, -1)


# ----- 1.3 action encoder -----

class Embedder(nn.Module):
    def __init__(self, c: EmbedderConfig):
        super().__init__()
        self.patch_embed = nn.Conv1d(c.input_dim, c.smoothed_dim, kernel_size=1, stride=1)
        self.embed = nn.Sequential(
            nn.Linear(c.smoothed_dim, c.mlp_scale * c.emb_dim),
            nn.SiLU(),
            nn.Linear(c.mlp_scale * c.emb_dim, c.emb_dim),
        )

    def forward(self, x):
        """x: [B, T, input_dim] normalized action blocks -> [B, T, emb_dim]."""
        x = self.patch_embed(x.transpose(1, 2)).transpose(1, 2)
        return self.embed(x)


# ----- 1.4 predictor -----

class FeedForward(nn.Module):
    def __init__(self, dim, hidden, dropout):
        super().__init__()
        # Dropouts at 3 and 5 keep the upstream indices (`net.0`, `net.1`, `net.4`).
        self.net = nn.Sequential(
            nn.LayerNorm(dim),
            nn.Linear(dim, hidden),
            nn.GELU(),
            nn.Dropout(dropout),
            nn.Linear(hidden, dim),
            nn.Dropout(dropout),
        )

    def forward(self, x):
        return self.net(x)


class Attention(nn.Module):
    """Affine LayerNorm, then causal multi-head attention with a bias-free fused qkv."""

    def __init__(self, dim, heads, dim_head, dropout):
        super().__init__()
        inner = heads * dim_head
        self.heads = heads
        self.dropout = dropout
        self.norm = nn.LayerNorm(dim)
        self.to_qkv = nn.Linear(dim, inner * 3, bias=False)
        self.to_out = nn.Sequential(nn.Linear(inner, dim), nn.Dropout(dropout))

    def forward(self, x, causal=True):
        b, t, _ = x.shape
        qkv = self.to_qkv(self.norm(x)).chunk(3, dim=-1)
        q, k, v = (y.view(b, t, self.heads, -1).transpose(1, 2) for y in qkv)
        drop = self.dropout if self.training else 0.0
        out = F.scaled_dot_product_attention(q, k, v, dropout_p=drop, is_causal=causal)
        return self.to_out(out.transpose(1, 2).reshape(b, t, -1))


class ConditionalBlock(nn.Module):
    """AdaLN-zero block; norm1/norm2 are LayerNorms without affine (eps 1e-6), no keys."""

    def __init__(self, dim, heads, dim_head, mlp_dim, dropout):
        super().__init__()
        self.attn = Attention(dim, heads, dim_head, dropout)
        self.mlp = FeedForward(dim, mlp_dim, dropout)
        self.norm1 = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.norm2 = nn.LayerNorm(dim, elementwise_affine=False, eps=1e-6)
        self.adaLN_modulation = nn.Sequential(nn.SiLU(), nn.Linear(dim, 6 * dim))
        nn.init.zeros_(self.adaLN_modulation[-1].weight)
        nn.init.zeros_(self.adaLN_modulation[-1].bias)

    def forward(self, x, c):
        sh_a, sc_a, g_a, sh_m, sc_m, g_m = self.adaLN_modulation(c).chunk(6, dim=-1)
        x = x + g_a * self.attn(self.norm1(x) * (1 + sc_a) + sh_a)
        return x + g_m * self.mlp(self.norm2(x) * (1 + sc_m) + sh_m)


class Transformer(nn.Module):
    # input_proj / cond_proj / output_proj are identities at equal widths (no keys), which is
    # the only case config.rs accepts.
    def __init__(self, c: PredictorConfig):
        super().__init__()
        self.norm = nn.LayerNorm(c.dim)
        self.layers = nn.ModuleList(
            [ConditionalBlock(c.dim, c.heads, c.dim_head, c.mlp_dim, c.dropout) for _ in range(c.depth)]
        )

    def forward(self, x, c):
        for block in self.layers:
            x = block(x, c)
        return self.norm(x)


class ARPredictor(nn.Module):
    def __init__(self, c: PredictorConfig):
        super().__init__()
        self.config = c
        self.pos_embedding = nn.Parameter(torch.randn(1, c.num_frames, c.dim))
        self.dropout = nn.Dropout(c.emb_dropout)
        self.transformer = Transformer(c)

    def forward(self, x, c):
        """x, c: [B, T, D] with T <= num_frames; positions start at 0 for the oldest token."""
        t = x.shape[1]
        if t > self.config.num_frames:
            raise ValueError(f"{t} tokens exceed the predictor's num_frames {self.config.num_frames}")
        x = self.dropout(x + self.pos_embedding[:, :t])
        return self.transformer(x, c)


# ----- 2.1 macro-action encoder g -----

class LatentActionEncoder(nn.Module):
    """Post-norm transformer over [CLS, chunk tokens] with a key padding mask; CLS -> l."""

    def __init__(self, c: MacroEncoderConfig):
        super().__init__()
        self.config = c
        self.input_proj = nn.Linear(c.input_dim, c.model_dim)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, c.model_dim))
        self.pos_embedding = nn.Parameter(torch.zeros(1, c.max_seq_len + 1, c.model_dim))
        layer = nn.TransformerEncoderLayer(
            d_model=c.model_dim, nhead=c.num_heads, dim_feedforward=c.mlp_dim,
            dropout=c.dropout, activation="gelu", batch_first=True,
        )
        # enable_nested_tensor=False: the padded path is the plain math, the same in every dtype.
        self.encoder = nn.TransformerEncoder(layer, num_layers=c.num_layers, enable_nested_tensor=False)
        self.output_proj = nn.Linear(c.model_dim, c.latent_dim)
        nn.init.normal_(self.cls_token, std=0.02)
        nn.init.normal_(self.pos_embedding, std=0.02)
        if c.vq is not None:
            # `latent_action_encoder.codebook.weight` [K, d_l].
            self.codebook = nn.Embedding(c.vq.codebook_size, c.vq.code_dim)
            nn.init.uniform_(self.codebook.weight, -1.0 / c.vq.codebook_size, 1.0 / c.vq.codebook_size)

    def forward(self, chunks, mask=None):
        """chunks [B, L, input_dim]; mask [B, L] bool, True for valid tokens -> [B, latent_dim]."""
        b, length, _ = chunks.shape
        if length > self.config.max_seq_len:
            raise ValueError(f"chunk length {length} exceeds max_seq_len {self.config.max_seq_len}")
        x = torch.cat([self.cls_token.expand(b, -1, -1), self.input_proj(chunks)], dim=1)
        x = x + self.pos_embedding[:, : length + 1]
        pad = None
        if mask is not None:
            valid = torch.cat([torch.ones(b, 1, dtype=torch.bool, device=mask.device), mask.bool()], dim=1)
            pad = ~valid
        h = self.encoder(x, src_key_padding_mask=pad)
        return self.output_proj(h[:, 0])

    def quantize(self, z: torch.Tensor):
        """Continuous latents z [B, d_l] -> (codes i64 [B], their rows z_q [B, d_l]): the nearest
        code by squared distance summed directly (not expanded), ties to the lower index
        (torch.argmin), as both Rust backends compute it."""
        cb = self.codebook.weight
        dist = ((z[:, None, :] - cb[None, :, :]) ** 2).sum(-1)
        codes = dist.argmin(-1)
        return codes, cb[codes]


def lengths_to_mask(lens: torch.Tensor, length: int) -> torch.Tensor:
    """i64 [B] chunk lengths -> bool [B, length], True on the first lens[b] tokens."""
    if lens.ndim != 1:
        raise ValueError("chunk_lens must be 1-D")
    if (lens < 1).any() or (lens > length).any():
        raise ValueError(f"chunk_lens must lie in 1..={length}, got {lens.tolist()}")
    return torch.arange(length, device=lens.device)[None, :] < lens[:, None]
