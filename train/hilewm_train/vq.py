"""Training the VQ macro encoder (the paper's VQ macro-actions, docs/training.md section 2):
the high-level loss plus an action-chunk reconstruction term through a decoder used only in
training (never exported), a commitment term and a codebook term (VQ-VAE, van den Oord et
al. 2017), and the codebook-usage figures a run reports (perplexity, dead codes).

    loss = next-waypoint MSE + rec_weight * masked MSE(decoder(l_q), chunk)
           + code_weight * ||sg(z_e) - z_q||^2 + beta * ||z_e - sg(z_q)||^2

where z_e is g's continuous latent, z_q its nearest code and l_q = z_e + sg(z_q - z_e) the
straight-through latent the high predictor and the decoder read.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .losses import chunks_between


class ChunkDecoder(nn.Module):
    """Macro latent [B, d_l] -> action chunk [B, max_len, A]: Linear -> GELU -> Linear. Only
    the training loss reads it; it is saved in the run's checkpoint, not in the model file."""

    def __init__(self, latent_dim: int, max_len: int, action_width: int, hidden: int = 256):
        super().__init__()
        self.max_len, self.action_width = max_len, action_width
        self.net = nn.Sequential(nn.Linear(latent_dim, hidden), nn.GELU(), nn.Linear(hidden, max_len * action_width))

    def forward(self, l: torch.Tensor) -> torch.Tensor:
        return self.net(l).view(-1, self.max_len, self.action_width)


def masked_reconstruction(pred: torch.Tensor, chunks: torch.Tensor, lens: torch.Tensor) -> torch.Tensor:
    """Mean squared error over the valid tokens only (padding carries no action)."""
    valid = (torch.arange(chunks.shape[1], device=lens.device)[None, :] < lens[:, None]).to(chunks.dtype)
    err = ((pred - chunks) ** 2).sum(-1) * valid
    return err.sum() / (valid.sum() * chunks.shape[-1])


def vq_high_loss(model, decoder: ChunkDecoder, z: torch.Tensor, actions: torch.Tensor, tau: torch.Tensor,
                 beta: float = 0.25, rec_weight: float = 1.0, code_weight: float = 1.0) -> dict:
    """As `losses.high_loss`, for a VQ encoder: {"loss", "pred", "rec", "codebook", "commit",
    "codes" [B * (n-1)]}. z: frozen latents [B, F, D]; actions [B, F, A]; tau [B, n]."""
    if not model.is_vq:
        raise ValueError("vq_high_loss needs a model whose latent_action_encoder has a vq codebook")
    b, n = tau.shape
    max_len = model.latent_action_encoder.config.max_seq_len
    chunks, lens = chunks_between(actions, tau, max_len)
    chunks, lens = chunks.flatten(0, 1), lens.flatten()
    enc = model.encode_macros_vq(chunks, lens)
    macros = enc["macros"].view(b, n - 1, -1)
    zw = torch.gather(z, 1, tau[..., None].expand(-1, -1, z.shape[-1]))
    pred = F.mse_loss(model.high_predict(zw[:, :-1], macros), zw[:, 1:])
    rec = masked_reconstruction(decoder(enc["macros"]), chunks, lens)
    codebook = F.mse_loss(enc["z_q"], enc["z_e"].detach())
    commit = F.mse_loss(enc["z_e"], enc["z_q"].detach())
    loss = pred + rec_weight * rec + code_weight * codebook + beta * commit
    return {"loss": loss, "pred": pred, "rec": rec, "codebook": codebook, "commit": commit, "codes": enc["codes"]}


@torch.no_grad()
def init_codebook_from_data(model, actions: torch.Tensor, tau: torch.Tensor, generator: torch.Generator) -> int:
    """Sets the codebook to distinct continuous latents z_e of training chunks (actions [B, F, A],
    tau [B, n]), drawn without replacement by `generator`. The default uniform(+-1/K) rows lie
    near 0 while z_e is of order 1, so most codes would never be nearest and stay dead; rows
    taken from the data all start inside the latents' cloud. Returns the chunks it chose from."""
    enc_cfg = model.latent_action_encoder.config
    k = enc_cfg.vq.codebook_size
    chunks, lens = chunks_between(actions, tau, enc_cfg.max_seq_len)
    # The rows are the deterministic encoder's latents: dropout off for this one call.
    encoder = model.latent_action_encoder
    was_training = encoder.training
    encoder.eval()
    z_e = model.encode_macros_vq(chunks.flatten(0, 1), lens.flatten())["z_e"]
    encoder.train(was_training)
    if z_e.shape[0] < k:
        raise ValueError(f"codebook init needs >= {k} chunks, the batch has {z_e.shape[0]}")
    rows = torch.randperm(z_e.shape[0], generator=generator)[:k].to(z_e.device)
    model.latent_action_encoder.codebook.weight.copy_(z_e[rows])
    return int(z_e.shape[0])


def code_usage(codes: torch.Tensor, codebook_size: int) -> dict:
    """Perplexity exp(H) of the code frequencies (codebook_size when every code is used
    equally, 1 when one code takes all) and the number of codes never chosen."""
    counts = torch.bincount(codes.flatten().cpu(), minlength=codebook_size).double()
    p = counts / counts.sum().clamp(min=1.0)
    entropy = -(p[p > 0] * p[p > 0].log()).sum().item()
    return {"perplexity": math.exp(entropy), "dead_codes": int((counts == 0).sum().item()), "codes_used": int((counts > 0).sum().item())}
