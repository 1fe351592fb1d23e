"""Planning rollouts follow docs/models.md 1.5 and 2.2 window by window."""
import pytest
import torch

import hilewm_train as h


@pytest.fixture(scope="module")
def model():
    m = h.build(h.tiny())
    h.randomize_(m, 11)
    return m.double().eval()


def _g(seed):
    return torch.Generator().manual_seed(seed)


@torch.no_grad()
def test_low_windows_h5(model):
    # Windows for H = 5: [z0],[z0,z1],[z0,z1,z2],[z1,z2,z3],[z2,z3,z4] -> z5, each with the
    # action embeddings of its own tokens, positions from 0.
    d = model.config.latent_dim
    ctx = torch.randn(1, d, generator=_g(1), dtype=torch.float64)
    acts = torch.randn(1, 1, 5, 10, generator=_g(2), dtype=torch.float64)
    emb = model.action_encoder(acts[0])  # [1,5,D]
    z = [ctx]
    windows = [(0, 1), (0, 2), (0, 3), (1, 4), (2, 5)]
    for lo, hi in windows:
        x = torch.stack(z[lo:hi], dim=1)
        out = model.low_predictor(x, emb[:, lo:hi])
        z.append(model.low_pred_proj(out[:, -1]))
    got = model.low_rollout(ctx, acts)
    assert torch.allclose(got[0, 0], z[5][0], rtol=0, atol=1e-12)


@torch.no_grad()
def test_high_windows_h6_and_every_waypoint(model):
    d = model.config.latent_dim
    dl = model.config.high.macro_encoder.latent_dim
    ctx = torch.randn(1, d, generator=_g(3), dtype=torch.float64)
    macros = torch.randn(1, 1, 6, dl, generator=_g(4), dtype=torch.float64)
    cond = model.macro_to_condition(macros[0])
    z = [ctx]
    for lo, hi in [(0, 1), (0, 2), (0, 3), (0, 4), (1, 5), (2, 6)]:
        out = model.high_predictor(torch.stack(z[lo:hi], dim=1), cond[:, lo:hi])
        z.append(model.high_pred_proj(out[:, -1]))
    got = model.high_rollout(ctx, macros)
    assert got.shape == (1, 1, 6, d)
    for k in range(6):
        assert torch.allclose(got[0, 0, k], z[k + 1][0], rtol=0, atol=1e-12), k


@torch.no_grad()
def test_costs_are_terminal_sums_of_squares(model):
    d = model.config.latent_dim
    ctx = torch.randn(2, d, generator=_g(5), dtype=torch.float64)
    goal = torch.randn(2, d, generator=_g(6), dtype=torch.float64)
    acts = torch.randn(2, 3, 4, 10, generator=_g(7), dtype=torch.float64)
    final = model.low_rollout(ctx, acts)
    want = ((final - goal[:, None]) ** 2).sum(-1)
    assert torch.allclose(model.low_cost(ctx, goal, acts), want, rtol=0, atol=0)
    macros = torch.randn(2, 3, 2, 8, generator=_g(8), dtype=torch.float64)
    sub = model.high_rollout(ctx, macros)
    assert torch.allclose(model.high_cost(ctx, goal, macros), ((sub[:, :, -1] - goal[:, None]) ** 2).sum(-1))


@torch.no_grad()
def test_candidates_and_envs_are_independent(model):
    d = model.config.latent_dim
    ctx = torch.randn(2, d, generator=_g(9), dtype=torch.float64)
    acts = torch.randn(2, 3, 5, 10, generator=_g(10), dtype=torch.float64)
    full = model.low_rollout(ctx, acts)
    for e in range(2):
        for n in range(3):
            one = model.low_rollout(ctx[e:e + 1], acts[e:e + 1, n:n + 1])
            assert torch.allclose(one[0, 0], full[e, n], rtol=0, atol=1e-12)


@torch.no_grad()
def test_predictor_is_causal(model):
    d = model.config.latent_dim
    x = torch.randn(1, 3, d, generator=_g(11), dtype=torch.float64)
    c = torch.randn(1, 3, d, generator=_g(12), dtype=torch.float64)
    a = model.low_predictor(x, c)
    x2, c2 = x.clone(), c.clone()
    x2[:, 2] += 1.0
    c2[:, 2] -= 1.0
    b = model.low_predictor(x2, c2)
    assert torch.allclose(a[:, :2], b[:, :2], rtol=0, atol=1e-12)
    assert not torch.allclose(a[:, 2], b[:, 2])


@torch.no_grad()
def test_adaln_conditioning_matters(model):
    # randomize_ makes adaLN non-zero, so actions change the rollout (upstream init would not).
    d = model.config.latent_dim
    ctx = torch.randn(1, d, generator=_g(13), dtype=torch.float64)
    acts = torch.randn(1, 2, 3, 10, generator=_g(14), dtype=torch.float64)
    out = model.low_rollout(ctx, acts)
    assert (out[0, 0] - out[0, 1]).abs().max() > 1e-3


@torch.no_grad()
def test_macro_padding_is_masked(model):
    chunks = torch.randn(3, 9, 10, generator=_g(15), dtype=torch.float64)
    lens = torch.tensor([1, 9, 4])
    ref = model.encode_macros(chunks, lens)
    noisy = chunks.clone()
    for b, n in enumerate(lens.tolist()):
        noisy[b, n:] = 1e3
    assert torch.allclose(model.encode_macros(noisy, lens), ref, rtol=0, atol=1e-12)
    # Trimming the padding away gives the same latent.
    for b, n in enumerate(lens.tolist()):
        alone = model.encode_macros(chunks[b:b + 1, :n], torch.tensor([n]))
        assert torch.allclose(alone[0], ref[b], rtol=0, atol=1e-10)
    with pytest.raises(ValueError, match="chunk_lens"):
        model.encode_macros(chunks, torch.tensor([0, 9, 4]))
    with pytest.raises(ValueError, match="max_seq_len"):
        model.encode_macros(torch.zeros(1, 16, 10, dtype=torch.float64), torch.tensor([3]))


@torch.no_grad()
def test_pixels_preprocessing(model):
    px = torch.randint(0, 256, (2, 28, 28, 3), generator=_g(16), dtype=torch.uint8)
    x = px.double() / 255
    mean = torch.tensor([0.485, 0.456, 0.406], dtype=torch.float64)
    std = torch.tensor([0.229, 0.224, 0.225], dtype=torch.float64)
    img = ((x - mean) / std).permute(0, 3, 1, 2)
    assert torch.allclose(model.encode_pixels(px), model.encode_normalized(img), rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="uint8"):
        model.encode_pixels(px.float())


def test_trainable_in_train_mode():
    m = h.build(h.tiny())
    h.randomize_(m, 1)
    m.train()
    px = torch.randint(0, 256, (4, 28, 28, 3), dtype=torch.uint8)
    emb = m.encode_pixels(px)
    pred = m.predict(emb[None, :3], m.action_encoder(torch.randn(1, 3, 10)))
    loss = ((pred - emb[None, 1:]) ** 2).mean()
    loss.backward()
    assert m.encoder.embeddings.patch_embeddings.projection.weight.grad is not None
    assert m.low_predictor.transformer.layers[0].adaLN_modulation[1].weight.grad.abs().sum() > 0
