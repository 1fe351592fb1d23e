"""Training objectives of docs/training.md (for the training scripts of issue 6).

LeWM: teacher-forced next-latent MSE + lambda * SIGReg over the encoder latents.
Hi-LeWM high level: waypoints along an 18-frame clip, macro-actions from the action tokens
between consecutive waypoints, next-waypoint MSE (LeWM frozen, latents precomputable).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F


def sigreg(z: torch.Tensor, generator: torch.Generator | None = None, num_proj: int = 1024,
           knots: int = 17) -> torch.Tensor:
    """Epps-Pulley test of isotropic Gaussianity along random unit directions.
    z: [T, B, D] -> scalar (mean over T and projections of the weighted statistic, times B)."""
    t = torch.linspace(0, 3, knots, dtype=torch.float32, device=z.device)
    dt = 3 / (knots - 1)
    w = torch.full((knots,), 2 * dt, dtype=torch.float32, device=z.device)
    w[[0, -1]] = dt
    phi = torch.exp(-t.square() / 2)
    w = w * phi
    a = torch.randn(z.shape[-1], num_proj, generator=generator, device=z.device, dtype=torch.float32)
    a = a / a.norm(p=2, dim=0)
    x = (z.float() @ a).unsqueeze(-1) * t  # [T, B, P, K]
    err = (x.cos().mean(-3) - phi).square() + x.sin().mean(-3).square()  # [T, P, K]
    return ((err @ w) * z.shape[-2]).mean()


def lewm_loss(model, frames: torch.Tensor, actions: torch.Tensor, lam: float = 0.09,
              generator: torch.Generator | None = None) -> dict:
    """frames: ImageNet-normalized [B, 4, 3, H, W]; actions: normalized tokens [B, 4, A].
    Returns {"loss", "pred", "sigreg"}; `pred` is mean((pred - emb[:, 1:4])^2), no stop-gradient."""
    b, t = frames.shape[:2]
    emb = model.encode_normalized(frames.flatten(0, 1)).view(b, t, -1)
    act = model.action_encoder(actions)
    pred = model.predict(emb[:, :-1], act[:, :-1])
    pred_loss = F.mse_loss(pred, emb[:, 1:])
    reg = sigreg(emb.transpose(0, 1), generator)
    return {"loss": pred_loss + lam * reg, "pred": pred_loss, "sigreg": reg}


def sample_waypoints_random_sorted(batch: int, generator: torch.Generator, n: int = 5, first: int = 2,
                                   min_span: int = 4, max_span: int = 15) -> torch.Tensor:
    """[batch, n] increasing frame indices: the first at `first`, total span S uniform in
    {min_span..max_span}; each of the n-1 gaps is 1 plus a uniform multinomial share of S-(n-1)."""
    gaps_n = n - 1
    if min_span < gaps_n:
        raise ValueError(f"min_span {min_span} < {gaps_n} gaps")
    span = torch.randint(min_span, max_span + 1, (batch,), generator=generator)
    gaps = torch.ones(batch, gaps_n, dtype=torch.int64)
    probs = torch.full((gaps_n,), 1.0 / gaps_n)
    for i in range(batch):
        extra = int(span[i]) - gaps_n
        if extra:
            draws = torch.multinomial(probs, extra, replacement=True, generator=generator)
            gaps[i] += torch.bincount(draws, minlength=gaps_n)
    return torch.cat([torch.full((batch, 1), first, dtype=torch.int64), first + gaps.cumsum(1)], dim=1)


def fixed_stride_waypoints(batch: int, n: int = 4, first: int = 2, stride: int = 5) -> torch.Tensor:
    return (first + stride * torch.arange(n)).expand(batch, n).clone()


def chunks_between(actions: torch.Tensor, tau: torch.Tensor, max_len: int):
    """actions [B, F, A] tokens (token k = frame k -> k+1), tau [B, n] -> right-padded chunks
    [B, n-1, max_len, A] of tokens tau_i .. tau_{i+1}-1 and their lengths [B, n-1]."""
    b, _, a = actions.shape
    lens = tau[:, 1:] - tau[:, :-1]
    if (lens < 1).any() or (lens > max_len).any():
        raise ValueError(f"waypoint gaps must lie in 1..={max_len}")
    steps = torch.arange(max_len, device=tau.device)[None, None, :]
    idx = tau[:, :-1, None] + steps  # [B, n-1, L]
    valid = steps < lens[..., None]
    idx = torch.where(valid, idx, torch.zeros_like(idx)).clamp(max=actions.shape[1] - 1)
    chunks = torch.gather(actions[:, None].expand(b, idx.shape[1], -1, a), 2, idx[..., None].expand(-1, -1, -1, a))
    return chunks * valid[..., None], lens


def high_loss(model, z: torch.Tensor, actions: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
    """z: frozen latents [B, F, D] of the clip's frames; actions [B, F, A]; tau [B, n] waypoints.
    mean((high_pred_proj(high_predictor(z[tau_1..n-1], c(l))) - z[tau_2..n])^2)."""
    b, n = tau.shape
    max_len = model.latent_action_encoder.config.max_seq_len
    chunks, lens = chunks_between(actions, tau, max_len)
    macros = model.encode_macros(chunks.flatten(0, 1), lens.flatten()).view(b, n - 1, -1)
    zw = torch.gather(z, 1, tau[..., None].expand(-1, -1, z.shape[-1]))
    pred = model.high_predict(zw[:, :-1], macros)
    return F.mse_loss(pred, zw[:, 1:])
