"""Training objectives of spec/training.md on the tiny model."""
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
