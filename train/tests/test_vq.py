"""The VQ macro encoder: nearest-code lookup by hand, the straight-through latent, its training
losses (reconstruction through the training-only decoder, commitment, codebook) and the
codebook-usage figures."""
import pytest
import torch

import hilewm_train as h
from hilewm_train.config import ConfigError, VqConfig
from hilewm_train.losses import fixed_stride_waypoints
from hilewm_train.losses import chunks_between
from hilewm_train.vq import ChunkDecoder, code_usage, init_codebook_from_data, masked_reconstruction, vq_high_loss
from make_fixtures import tiny_vq_config
from rust_names import expected_tensors


def test_quantize_by_hand_ties_to_the_lower_index():
    m = h.build(tiny_vq_config())
    g = m.latent_action_encoder
    with torch.no_grad():
        g.codebook.weight.zero_()
        g.codebook.weight[1, 0] = 2.0
        g.codebook.weight[2, 1] = 2.0
        g.codebook.weight[3, 0] = 2.0  # a duplicate of code 1
    z = torch.zeros(3, 8)
    z[0, 0] = 1.2  # nearer code 1 than code 0, and code 3 ties with 1
    z[1, 1] = 5.0  # code 2
    z[2, :2] = 1.0  # equidistant from 0, 1, 2, 3: the lowest index
    codes, rows = g.quantize(z)
    assert codes.tolist() == [1, 2, 0]
    assert torch.equal(rows, g.codebook.weight[codes])


def test_straight_through_latent_reads_the_code_and_passes_the_gradient():
    torch.manual_seed(0)
    m = h.build(tiny_vq_config()).eval()  # no dropout: two calls encode alike
    chunks = torch.randn(4, 5, 10)
    lens = torch.tensor([5, 2, 3, 1])
    enc = m.encode_macros_vq(chunks, lens)
    assert torch.equal(enc["macros"], enc["z_q"])
    assert torch.equal(m.encode_macros(chunks, lens), enc["z_q"])
    enc["macros"].sum().backward()
    assert m.latent_action_encoder.output_proj.weight.grad.abs().sum() > 0
    # Gradient reaches the codebook only through the codebook term, never through l_q.
    assert m.latent_action_encoder.codebook.weight.grad is None


def test_vq_state_dict_matches_rust_names_and_config_round_trips():
    c = tiny_vq_config()
    model = h.build(c)
    got = {k: tuple(v.shape) for k, v in model.state_dict().items() if not k.endswith("num_batches_tracked")}
    assert got == {n: s for n, s, _ in expected_tensors(c)}
    assert got["latent_action_encoder.codebook.weight"] == (16, 8)
    assert h.ModelConfig.from_json(c.to_json()) == c
    assert c.to_json()["latent_action_encoder"]["vq"] == {"codebook_size": 16, "code_dim": 8}


def test_bad_vq_config_names_the_field():
    c = tiny_vq_config()
    c.high.macro_encoder.vq = VqConfig(16, 7)
    with pytest.raises(ConfigError, match="vq.code_dim 7 != latent_dim 8"):
        c.validate()


def test_masked_reconstruction_ignores_padding():
    chunks = torch.zeros(2, 3, 2)
    pred = torch.zeros(2, 3, 2)
    pred[0, 2] = 100.0  # padding of chunk 0 (length 2)
    pred[1, 0, 0] = 2.0  # a valid token: squared error 4 over 2 * 2 + 3 * 2 = 10 values
    assert masked_reconstruction(pred, chunks, torch.tensor([2, 3])).item() == pytest.approx(0.4)


def test_vq_loss_terms_backpropagate_to_every_part():
    torch.manual_seed(1)
    m = h.build(tiny_vq_config())
    dec = ChunkDecoder(8, 15, 10, hidden=16)
    z = torch.randn(3, 18, 32)
    acts = torch.randn(3, 18, 10)
    out = vq_high_loss(m, dec, z, acts, fixed_stride_waypoints(3), beta=0.25, rec_weight=0.5)
    want = out["pred"] + 0.5 * out["rec"] + out["codebook"] + 0.25 * out["commit"]
    assert out["loss"].item() == pytest.approx(want.item())
    # codebook and commitment terms hold the same value (they differ in where the gradient goes).
    assert out["codebook"].item() == pytest.approx(out["commit"].item())
    assert out["codes"].shape == (9,)
    out["loss"].backward()
    for name, p in [("codebook", m.latent_action_encoder.codebook.weight), ("encoder", m.latent_action_encoder.input_proj.weight),
                    ("decoder", dec.net[0].weight), ("predictor", m.high_predictor.pos_embedding)]:
        assert p.grad is not None and p.grad.abs().sum() > 0, name
    assert "decoder" not in " ".join(m.state_dict())  # the decoder is never part of the model file
    with pytest.raises(ValueError, match="vq codebook"):
        vq_high_loss(h.build(h.tiny()), dec, z, acts, fixed_stride_waypoints(3))


def test_code_usage_by_hand():
    u = code_usage(torch.tensor([0, 0, 1, 1]), 4)
    assert u == {"perplexity": pytest.approx(2.0), "dead_codes": 2, "codes_used": 2}
    assert code_usage(torch.tensor([3, 3, 3]), 4)["perplexity"] == pytest.approx(1.0)


def test_data_init_puts_every_code_on_a_distinct_chunk_latent():
    torch.manual_seed(3)
    m = h.build(tiny_vq_config()).eval()
    k = m.latent_action_encoder.config.vq.codebook_size
    actions = torch.randn(8, 21, 10)
    tau = fixed_stride_waypoints(8)
    n = init_codebook_from_data(m, actions, tau, torch.Generator().manual_seed(0))
    assert n == 8 * 3
    enc = m.encode_macros_vq(*_flat_chunks(m, actions, tau))
    cb = m.latent_action_encoder.codebook.weight
    # Each code is one chunk's latent (up to the encoder's batch-size rounding), so it is that
    # chunk's nearest code.
    hits = [int(((enc["z_e"] - row) ** 2).sum(-1).min().item() < 1e-9) for row in cb]
    assert sum(hits) == k
    assert len({tuple(r.tolist()) for r in cb}) == k


def test_data_init_takes_the_encoder_without_dropout_and_leaves_it_training():
    torch.manual_seed(3)
    m = h.build(tiny_vq_config())
    m.train()
    actions = torch.randn(8, 21, 10)
    tau = fixed_stride_waypoints(8)
    init_codebook_from_data(m, actions, tau, torch.Generator().manual_seed(0))
    assert m.latent_action_encoder.training
    with torch.no_grad():
        z_e = m.eval().encode_macros_vq(*_flat_chunks(m, actions, tau))["z_e"]
    cb = m.latent_action_encoder.codebook.weight
    assert all(((z_e - row) ** 2).sum(-1).min().item() < 1e-9 for row in cb)


def test_data_init_refuses_a_batch_smaller_than_the_codebook():
    m = h.build(tiny_vq_config()).eval()
    with pytest.raises(ValueError, match="needs >= 16 chunks"):
        init_codebook_from_data(m, torch.randn(2, 21, 10), fixed_stride_waypoints(2), torch.Generator())


def _flat_chunks(m, actions, tau):
    chunks, lens = chunks_between(actions, tau, m.latent_action_encoder.config.max_seq_len)
    return chunks.flatten(0, 1), lens.flatten()
