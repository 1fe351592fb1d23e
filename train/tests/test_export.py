"""safetensors export / load round trips, both ViT naming schemes, storage dtypes, bad files."""
import pytest
import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

import hilewm_train as h
from hilewm_train.export import DTYPES, canonical_key, v5_key
from hilewm_train.reference import forward_all, random_inputs


@pytest.fixture(scope="module")
def tiny_model():
    m = h.build(h.tiny())
    h.randomize_(m, 7)
    return m.eval()


def test_round_trip_f32_is_exact(tiny_model, tmp_path):
    p = tmp_path / "m.safetensors"
    h.save_model(tiny_model, p)
    back = h.load_model(p)
    assert back.config == tiny_model.config
    a, b = tiny_model.state_dict(), back.state_dict()
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    inp = random_inputs(tiny_model.config, 3)
    oa, ob = forward_all(tiny_model, inp), forward_all(back, inp)
    for k in oa:
        assert torch.equal(oa[k], ob[k]), k


def test_metadata_holds_the_config(tiny_model, tmp_path):
    p = tmp_path / "m.safetensors"
    h.save_model(tiny_model, p)
    with safe_open(str(p), framework="pt") as f:
        meta = f.metadata()
    assert h.ModelConfig.from_json(meta["config"]) == tiny_model.config


@pytest.mark.parametrize("dtype", ["f16", "bf16"])
def test_narrow_storage_rounds_once(tiny_model, tmp_path, dtype):
    p = tmp_path / "m.safetensors"
    h.save_model(tiny_model, p, dtype=dtype)
    raw = load_file(str(p))
    assert all(v.dtype in (DTYPES[dtype], torch.int64) for v in raw.values())
    back = h.load_model(p)
    for k, v in tiny_model.state_dict().items():
        if v.is_floating_point():
            assert torch.equal(back.state_dict()[k], v.to(DTYPES[dtype]).float()), k


def test_transformers5_names(tiny_model, tmp_path):
    p = tmp_path / "m.safetensors"
    h.save_model(tiny_model, p, vit_names=5)
    keys = set(load_file(str(p)))
    assert "encoder.layers.0.attention.q_proj.weight" in keys
    assert "encoder.layers.0.mlp.fc2.bias" in keys
    assert "encoder.layers.0.layernorm_before.weight" in keys
    assert not any(k.startswith("encoder.encoder.layer.") for k in keys)
    back = h.load_model(p)
    for k, v in tiny_model.state_dict().items():
        assert torch.equal(back.state_dict()[k], v), k


def test_key_maps_are_inverse():
    for k in h.build(h.tiny()).state_dict():
        assert canonical_key(v5_key(k)) == k
    assert canonical_key("encoder.encoder.layers.3.attention.o_proj.weight") == \
        "encoder.encoder.layer.3.attention.output.dense.weight"
    assert canonical_key("encoder.layers.0.mlp.fc1.bias") == "encoder.encoder.layer.0.intermediate.dense.bias"


def test_bad_files_name_the_tensor(tiny_model, tmp_path):
    p = tmp_path / "m.safetensors"
    h.save_model(tiny_model, p)
    with safe_open(str(p), framework="pt") as f:
        meta = f.metadata()
    t = load_file(str(p))
    broken = dict(t)
    del broken["projector.net.1.running_var"]
    broken["macro_to_condition.weight"] = torch.zeros(3, 3)
    broken["bogus.weight"] = torch.zeros(1)
    broken["high_pred_proj.net.0.bias"] = torch.full_like(t["high_pred_proj.net.0.bias"], float("nan"))
    q = tmp_path / "bad.safetensors"
    save_file(broken, str(q), metadata=meta)
    with pytest.raises(ValueError) as e:
        h.load_model(q)
    msg = str(e.value)
    for needle in ["missing projector.net.1.running_var", "unexpected bogus.weight",
                   "macro_to_condition.weight: file [3, 3]", "high_pred_proj.net.0.bias is not finite"]:
        assert needle in msg


def test_config_json_beside_the_file(tiny_model, tmp_path):
    p = tmp_path / "weights.safetensors"
    save_file({k: v.contiguous() for k, v in tiny_model.state_dict().items()}, str(p))
    with pytest.raises(ValueError, match="no config"):
        h.read_config(p)
    (tmp_path / "config.json").write_text(tiny_model.config.to_json_string())
    assert h.load_model(p).config == tiny_model.config
