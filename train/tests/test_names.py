"""The module tree's state_dict equals the Rust tensor list; parameter counts are the published ones."""
import pytest
import torch

import hilewm_train as h
from make_fixtures import tiny_cnn_config, tiny_lewm_config, tiny_vq_config
from rust_names import expected_tensors

CONFIGS = {"lewm-pusht": h.lewm_pusht, "hilewm-pusht": h.hilewm_pusht, "tiny": h.tiny,
           "tiny-lewm": tiny_lewm_config, "tiny-cnn": tiny_cnn_config, "tiny-vq": tiny_vq_config}


def _state(model):
    return {k: tuple(v.shape) for k, v in model.state_dict().items() if not k.endswith("num_batches_tracked")}


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_state_dict_matches_rust_names(name):
    c = CONFIGS[name]()
    model = h.build(c)
    want = expected_tensors(c)
    got = _state(model)
    assert len(got) == len(want)  # no duplicates on either side (order differs: HF order here)
    assert got == {n: s for n, s, _ in want}
    trainable = {n for n, _, t in want if t}
    assert {k for k, _ in model.named_parameters()} == trainable
    counters = [k for k in model.state_dict() if k.endswith("num_batches_tracked")]
    assert len(counters) == (2 if c.high is None else 3)


def _counts(model):
    per = {}
    for k, p in model.named_parameters():
        m = k.split(".")[0]
        per[m] = per.get(m, 0) + p.numel()
    return per


def test_published_lewm_counts():
    per = _counts(h.build(h.lewm_pusht()))
    assert per == {"encoder": 5_501_376, "projector": 792_768, "action_encoder": 156_206,
                   "predictor": 10_791_360, "pred_proj": 792_768}
    assert sum(per.values()) == 18_034_478


def test_published_hilewm_high_level_count():
    model = h.build(h.hilewm_pusht())
    assert sum(p.numel() for p in model.high_parameters()) == 12_491_936
    per = _counts(model)
    assert per["low_predictor"] == 10_791_360 and per["low_pred_proj"] == 792_768


def test_published_lewm_tensor_count():
    # docs/models.md: 303 tensors (state_dict incl. BatchNorm buffers and counters).
    assert len(h.build(h.lewm_pusht()).state_dict()) == 303
