"""The committed fixtures are what the current definition computes (regenerate with
make_fixtures.py when this fails after an intended change)."""
import json
from pathlib import Path

import pytest
import torch
from safetensors import safe_open
from safetensors.torch import load_file

import hilewm_train as h
from hilewm_train.reference import forward_all, rel_err
from make_fixtures import FIXTURES

ROOT = Path(__file__).resolve().parents[2] / "tests" / "fixtures"


@pytest.mark.parametrize("name", sorted(FIXTURES))
def test_fixture_is_current(name):
    d = ROOT / name
    inputs = load_file(str(d / "inputs.safetensors"))
    expected = load_file(str(d / "expected.safetensors"))
    ref = forward_all(h.load_model(d / "model.safetensors", dtype=torch.float64), inputs)
    assert ref.keys() == expected.keys()
    for k in ref:
        assert ref[k].shape == expected[k].shape, k
        assert rel_err(ref[k], expected[k]) < 1e-6, k  # f32 storage of the f64 result
    f32 = forward_all(h.load_model(d / "model.safetensors"), inputs)
    for k in f32:
        assert rel_err(f32[k], expected[k]) < 1e-5, k


@pytest.mark.parametrize("name", sorted(FIXTURES))
def test_fixture_storage(name):
    _, _, dtype, vit_names, _ = FIXTURES[name]
    d = ROOT / name
    with safe_open(str(d / "model.safetensors"), framework="pt") as f:
        keys = list(f.keys())
        meta = f.metadata()
        dtypes = {f.get_slice(k).get_dtype() for k in keys}
    h.ModelConfig.from_json(json.loads(meta["config"]))
    want = {"f32": "F32", "f16": "F16", "bf16": "BF16"}[dtype]
    assert dtypes == {want, "I64"}
    if "channels" in json.loads(meta["config"])["encoder"]:
        assert "encoder.convs.0.weight" in keys
    elif vit_names == 5:
        assert "encoder.layers.0.attention.q_proj.weight" in keys
    else:
        assert "encoder.encoder.layer.0.attention.attention.query.weight" in keys
    total = sum(p.stat().st_size for p in d.iterdir())
    assert total < 1_000_000
