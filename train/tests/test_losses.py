"""Training objectives of docs/training.md on the tiny model."""
import torch

import hilewm_train as h
from hilewm_train.losses import (chunks_between, fixed_stride_waypoints, high_loss, lewm_loss,
                                 sample_waypoints_random_sorted, sigreg)


def test_sigreg_prefers_gaussians():
    g = torch.Generator().manual_seed(0)
    gauss = torch.randn(2, 256, 16, generator=g)
    skew = torch.rand(2, 256, 16, generator=g) * 4
    a = sigreg(gauss, torch.Generator().manual_seed(1))
    b = sigreg(skew, torch.Generator().manual_seed(1))
    assert a < 5.0 and b > 20 * a  # under the null the statistic is O(1)


def test_random_sorted_waypoints():
    tau = sample_waypoints_random_sorted(500, torch.Generator().manual_seed(0))
    assert tau.shape == (500, 5)
    assert (tau[:, 0] == 2).all()
    gaps = tau[:, 1:] - tau[:, :-1]
    assert (gaps >= 1).all()
    span = tau[:, -1] - tau[:, 0]
    assert span.min() == 4 and span.max() == 15
    assert (tau[:, -1] <= 17).all()
    assert fixed_stride_waypoints(2).tolist() == [[2, 7, 12, 17]] * 2


def test_chunks_between_takes_the_tokens_between_waypoints():
    acts = torch.arange(18.0)[None, :, None].expand(1, 18, 2).clone()
    tau = torch.tensor([[2, 3, 7, 12, 17]])
    chunks, lens = chunks_between(acts, tau, 15)
    assert lens.tolist() == [[1, 4, 5, 5]]
    assert chunks[0, 1, :4, 0].tolist() == [3, 4, 5, 6]
    assert (chunks[0, 1, 4:] == 0).all()


def test_losses_backpropagate():
    m = h.build(h.tiny())
    h.randomize_(m, 0)
    m.train()
    g = torch.Generator().manual_seed(0)
    frames = torch.randn(3, 4, 3, 28, 28, generator=g)
    acts = torch.randn(3, 4, 10, generator=g)
    out = lewm_loss(m, frames, acts, generator=g)
    out["loss"].backward()
    assert torch.isfinite(out["loss"]) and out["sigreg"] > 0
    assert m.encoder.embeddings.cls_token.grad is not None
    m.zero_grad()
    z = torch.randn(3, 18, 32, generator=g)
    tau = sample_waypoints_random_sorted(3, g)
    loss = high_loss(m, z, torch.randn(3, 18, 10, generator=g), tau)
    loss.backward()
    assert m.latent_action_encoder.input_proj.weight.grad.abs().sum() > 0
    assert m.low_predictor.pos_embedding.grad is None


def test_training_math_stays_on_the_models_device():
    """On CUDA every tensor of a step must live on the GPU: a constant made on the CPU (an
    arange, a normalization mean) raises there. The meta device raises the same way, so the
    LeWM step and the high level's model calls are run on it (shapes only) to catch such
    constants without a GPU (high_loss and encode_macros check the gaps' values, which a meta
    tensor does not have)."""
    m = h.build(h.tiny()).to("meta").train()
    px = torch.zeros(6, 28, 28, 3, dtype=torch.uint8, device="meta")
    assert m.encode_pixels(px).shape == (6, 32)
    frames = torch.zeros(3, 4, 3, 28, 28, device="meta")
    out = lewm_loss(m, frames, torch.zeros(3, 4, 10, device="meta"))
    out["loss"].backward()
    mask = torch.ones(3, 15, dtype=torch.bool, device="meta")
    macros = m.latent_action_encoder(torch.zeros(3, 15, 10, device="meta"), mask)
    assert m.high_predict(torch.zeros(3, 1, 32, device="meta"), macros[:, None]).shape == (3, 1, 32)
