"""restat_actions.py: new action statistics folded into the action encoder, outputs unchanged."""
import copy

import numpy as np
import pytest
import torch

import hilewm_train as h
from hilewm_train.config import ActionStats
from hilewm_train.data import normalize_actions
import restat_actions


def _model():
    cfg = h.tiny().lewm_only()
    cfg.action_stats = ActionStats([0.01, -0.02], [0.27, 0.25])
    m = h.build(cfg)
    h.randomize_(m, 5)
    return m.double().eval()


@torch.no_grad()
def test_same_raw_actions_same_embedding():
    m = _model()
    raw = np.random.default_rng(0).normal(0, 0.2, (4, 3, 5, 2))  # [B, T, frameskip, A]

    def embed(model):
        st = model.config.action_stats
        x = normalize_actions(raw, st.mean, st.std).reshape(4, 3, 10)
        return model.action_encoder(torch.from_numpy(x).double())

    before = embed(m)
    restat_actions.restat(m, [0.003, 0.001], [0.13, 0.12])
    assert m.config.action_stats.std == [0.13, 0.12]
    # normalize_actions works in f32, so agreement is to f32 rounding of the inputs.
    assert torch.allclose(embed(m), before, rtol=0, atol=1e-5)


def test_bad_statistics_are_refused():
    m = _model()
    for mean, std in [([0.0], [0.1]), ([0.0, 0.0], [0.1, 0.0]), ([0.0, 0.0], [0.1, -1.0])]:
        with pytest.raises(SystemExit):
            restat_actions.restat(m, mean, std)


@torch.no_grad()
def test_hilewm_macro_encoder_and_graft():
    cfg = h.tiny()
    cfg.action_stats = ActionStats([0.01, -0.02], [0.27, 0.25])
    hi = h.build(cfg)
    h.randomize_(hi, 6)
    hi = hi.double().eval()
    raw = np.random.default_rng(1).normal(0, 0.2, (3, 4, 5, 2))
    lens = torch.tensor([4, 2, 3])

    def macro(model):
        st = model.config.action_stats
        x = normalize_actions(raw, st.mean, st.std).reshape(3, 4, 10)
        return model.encode_macros(torch.from_numpy(x).double(), lens)

    before = macro(hi)
    # A LeWM with the same encoder, other statistics and another low level.
    lewm = h.build(cfg.lewm_only())
    h.randomize_(lewm, 7)
    lewm = lewm.double().eval()
    lewm.encoder.load_state_dict(hi.encoder.state_dict())
    lewm.projector.load_state_dict(hi.projector.state_dict())
    restat_actions.restat(lewm, [0.003, 0.001], [0.13, 0.12])
    restat_actions.restat(hi, [0.003, 0.001], [0.13, 0.12])
    assert torch.allclose(macro(hi), before, rtol=0, atol=1e-5)
    restat_actions.graft_low_level(hi, lewm)
    for mine, theirs in zip(hi.low_predictor.state_dict().values(), lewm.predictor.state_dict().values()):
        assert torch.equal(mine, theirs)
    other = h.build(cfg.lewm_only())
    h.randomize_(other, 8)
    with pytest.raises(SystemExit):
        restat_actions.graft_low_level(hi, other.double())
    # Same config and statistics, one encoder weight changed: named in the refusal.
    moved = copy.deepcopy(lewm)
    name, w = next(iter(moved.encoder.state_dict().items()))
    w.view(-1)[0] += 1.0
    with pytest.raises(SystemExit, match=f"another encoder than the source's \\(encoder.{name} differs"):
        restat_actions.graft_low_level(hi, moved)
