"""LeWM and Hi-LeWM (`HiJEPA`) with the upstream top-level attribute names, and the planning
rollouts of docs/models.md 1.5 and 2.2."""
from __future__ import annotations

import torch
from torch import nn

from .config import ModelConfig
from .modules import (ARPredictor, Embedder, LatentActionEncoder, MLP, build_encoder,
                      lengths_to_mask, preprocess_pixels)


class _WorldModel(nn.Module):
    """Shared by both layouts; subclasses name the low-level predictor and its projector."""

    config: ModelConfig

    @property
    def low_predictor_module(self) -> ARPredictor:
        return getattr(self, self.config.low_predictor_prefix)

    @property
    def low_pred_proj_module(self) -> MLP:
        return getattr(self, self.config.low_pred_proj_prefix)

    # ----- encoding -----

    def encode_normalized(self, images: torch.Tensor) -> torch.Tensor:
        """ImageNet-normalized [B,3,H,W] -> latents [B,D] (projector of the image embedding)."""
        return self.projector(self.encoder.embed(images))

    def encode_pixels(self, pixels: torch.Tensor) -> torch.Tensor:
        """uint8 [B,H,W,3] -> latents [B,D]."""
        dtype = next(self.parameters()).dtype
        return self.encode_normalized(preprocess_pixels(pixels, dtype))

    # ----- training-time (teacher-forced) prediction -----

    def predict(self, emb: torch.Tensor, act_emb: torch.Tensor) -> torch.Tensor:
        """emb, act_emb [B,T,D] -> next-latent predictions [B,T,D] (causal)."""
        return self.low_pred_proj_module(self.low_predictor_module(emb, act_emb))

    # ----- planning rollout (docs/models.md 1.5) -----

    def low_rollout(self, context: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """context [E,D], actions [E,N,h,A] normalized blocks -> z_h^ [E,N,D].

        Step t runs the predictor on the last <= num_frames latents of [z_0, z_1^, ..., z_t^]
        with their action embeddings (positions restart at 0) and appends the last token.
        """
        e, n, h, a = actions.shape
        if context.shape[0] != e:
            raise ValueError(f"context has {context.shape[0]} envs, actions {e}")
        act = self.action_encoder(actions.reshape(e * n, h, a))
        z = context[:, None, :].expand(e, n, -1).reshape(e * n, 1, -1)
        w = self.low_predictor_module.config.num_frames
        for t in range(h):
            s = max(0, t + 1 - w)
            out = self.low_predictor_module(z[:, s:t + 1], act[:, s:t + 1])[:, -1]
            z = torch.cat([z, self.low_pred_proj_module(out)[:, None]], dim=1)
        return z[:, -1].reshape(e, n, -1)

    def low_cost(self, context, goal, actions) -> torch.Tensor:
        """Terminal cost sum_d (z_h^ - z_goal)^2 -> [E,N]."""
        return terminal_cost(self.low_rollout(context, actions), goal)


class LeWM(_WorldModel):
    def __init__(self, config: ModelConfig):
        super().__init__()
        config.validate()
        if config.layout != "lewm":
            config = config.lewm_only()
        self.config = config
        self.encoder = build_encoder(config.encoder)
        self.projector = MLP(config.projector)
        self.action_encoder = Embedder(config.action_encoder)
        self.predictor = ARPredictor(config.predictor)
        self.pred_proj = MLP(config.pred_proj)


class HiJEPA(_WorldModel):
    def __init__(self, config: ModelConfig):
        super().__init__()
        config.validate()
        if config.high is None:
            raise ValueError("HiJEPA needs a config with a high level (high_predictor, ...)")
        self.config = config
        h = config.high
        self.encoder = build_encoder(config.encoder)
        self.projector = MLP(config.projector)
        self.action_encoder = Embedder(config.action_encoder)
        self.low_predictor = ARPredictor(config.predictor)
        self.low_pred_proj = MLP(config.pred_proj)
        self.high_predictor = ARPredictor(h.predictor)
        self.high_pred_proj = MLP(h.pred_proj)
        self.latent_action_encoder = LatentActionEncoder(h.macro_encoder)
        self.macro_to_condition = nn.Linear(h.macro_encoder.latent_dim, h.predictor.dim)

    HIGH_MODULES = ("high_predictor", "high_pred_proj", "latent_action_encoder", "macro_to_condition")

    def high_parameters(self):
        """The trainable high level (LeWM stays frozen)."""
        for name in self.HIGH_MODULES:
            yield from getattr(self, name).parameters()

    @property
    def is_vq(self) -> bool:
        return self.config.high.macro_encoder.vq is not None

    def encode_macros(self, chunks: torch.Tensor, lens: torch.Tensor) -> torch.Tensor:
        """chunks [B,L,A] right-padded, lens i64 [B] -> macro latents l [B,d_l]: for a VQ
        encoder the straight-through quantized latent (the code's row forward, the gradient
        handed to the continuous latent backward)."""
        return self.encode_macros_vq(chunks, lens)["macros"]

    def encode_macros_vq(self, chunks: torch.Tensor, lens: torch.Tensor) -> dict:
        """{"macros": what the high predictor reads, "z_e": the continuous latent, and for a
        VQ encoder "z_q": the chosen codes' rows, "codes": their indices i64 [B]}."""
        mask = lengths_to_mask(lens, chunks.shape[1])
        z_e = self.latent_action_encoder(chunks, mask)
        if not self.is_vq:
            return {"macros": z_e, "z_e": z_e}
        codes, z_q = self.latent_action_encoder.quantize(z_e)
        # Straight through, spelled so the value is the code's row bit for bit (z_e - sg(z_e)
        # is exactly 0; z_e + sg(z_q - z_e) rounds) and only z_e receives the gradient.
        return {"macros": z_q.detach() + (z_e - z_e.detach()), "z_e": z_e, "z_q": z_q, "codes": codes}

    def high_predict(self, emb: torch.Tensor, macros: torch.Tensor) -> torch.Tensor:
        """Teacher-forced: waypoint latents [B,T,D], macros [B,T,d_l] -> next waypoints [B,T,D]."""
        return self.high_pred_proj(self.high_predictor(emb, self.macro_to_condition(macros)))

    def high_rollout(self, context: torch.Tensor, macros: torch.Tensor) -> torch.Tensor:
        """context [E,D], macros [E,N,h,d_l] -> every waypoint z_1^..z_h^ [E,N,h,D] (docs/models.md 2.2)."""
        e, n, h, dl = macros.shape
        if context.shape[0] != e:
            raise ValueError(f"context has {context.shape[0]} envs, macros {e}")
        cond = self.macro_to_condition(macros.reshape(e * n, h, dl))
        z = context[:, None, :].expand(e, n, -1).reshape(e * n, 1, -1)
        w = self.high_predictor.config.num_frames
        for k in range(h):
            s = max(0, k + 1 - w)
            out = self.high_predictor(z[:, s:k + 1], cond[:, s:k + 1])[:, -1]
            z = torch.cat([z, self.high_pred_proj(out)[:, None]], dim=1)
        return z[:, 1:].reshape(e, n, h, -1)

    def high_cost(self, context, goal, macros) -> torch.Tensor:
        return terminal_cost(self.high_rollout(context, macros)[:, :, -1], goal)


def encoder_difference(a: nn.Module, b: nn.Module) -> str | None:
    """The first tensor of the encoder and projector in which world models `a` and `b` differ
    (name, shape or value; BatchNorm's step counters aside), or None when they encode alike."""
    for part in ("encoder", "projector"):
        theirs = getattr(b, part).state_dict()
        for k, v in getattr(a, part).state_dict().items():
            if k.endswith("num_batches_tracked"):
                continue
            w = theirs.get(k)
            if w is None or w.shape != v.shape or not torch.equal(v.cpu(), w.cpu().to(v.dtype)):
                return f"{part}.{k}"
    return None


def terminal_cost(final: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    """final [E,N,D], goal [E,D] -> sum over D of squared differences [E,N]."""
    return ((final - goal[:, None, :]) ** 2).sum(-1)


def build(config: ModelConfig) -> _WorldModel:
    """The module tree of a config's layout."""
    return HiJEPA(config) if config.layout == "hilewm" else LeWM(config)
