"""safetensors export / load round trips, both ViT naming schemes, storage dtypes, bad files."""
import pytest
import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

import hilewm_train as h
from hilewm_train.export import (DTYPES, HIGH_LEVEL, LOW_LEVEL_FILE, LOW_LEVEL_SHA256, canonical_key, file_sha256,
                                   v5_key)
from hilewm_train.reference import forward_all, random_inputs


@pytest.fixture(scope="module")
def tiny_model():
    m = h.build(h.tiny())
    h.randomize_(m, 7)
    return m.eval()


def test_round_trip_f32_is_exact(tiny_model, tmp_path):
    p = tmp_path / "m.safetensors"
    h.save_model(tiny_model, p)
    assert_same_model(tiny_model, h.load_model(p))


def assert_same_model(a, b):
    """Same config, same state to the bit, same outputs to the bit."""
    assert b.config == a.config
    sa, sb = a.state_dict(), b.state_dict()
    assert sa.keys() == sb.keys()
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k
    inp = random_inputs(a.config, 3)
    oa, ob = forward_all(a, inp), forward_all(b, inp)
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


# ----- split Hi-LeWM files: the high level only, naming the LeWM file that is its low level -----

def _lewm_of(hi):
    """The LeWM that is `hi`'s low level."""
    lewm = h.build(hi.config.lewm_only())
    for name in ("encoder", "projector", "action_encoder"):
        getattr(lewm, name).load_state_dict(getattr(hi, name).state_dict())
    lewm.predictor.load_state_dict(hi.low_predictor.state_dict())
    lewm.pred_proj.load_state_dict(hi.low_pred_proj.state_dict())
    return lewm.eval()


def _write_pair(hi, d, dtype="f32"):
    low, out = d / "lewm.safetensors", d / "hi" / "hilewm.safetensors"
    h.save_model(_lewm_of(hi), low, dtype=dtype)
    h.save_model(hi, out, dtype=dtype, low_level=low)
    return low, out


def _set_metadata(path, **kv):
    with safe_open(str(path), framework="pt") as f:
        meta = f.metadata()
    save_file(load_file(str(path)), str(path), metadata={**meta, **kv})


@pytest.mark.parametrize("dtype", ["f32", "f16"])
def test_split_pair_loads_as_the_whole_file(tiny_model, tmp_path, dtype):
    low, out = _write_pair(tiny_model, tmp_path, dtype)
    with safe_open(str(out), framework="pt") as f:
        meta, keys = f.metadata(), list(f.keys())
    assert meta[LOW_LEVEL_FILE] == "../lewm.safetensors"
    assert meta[LOW_LEVEL_SHA256] == file_sha256(low)
    assert keys and all(k.startswith(HIGH_LEVEL) for k in keys)
    h.save_model(tiny_model, tmp_path / "whole.safetensors", dtype=dtype)
    assert_same_model(h.load_model(tmp_path / "whole.safetensors"), h.load_model(out))


def test_split_pair_with_a_changed_missing_or_foreign_lewm_is_a_clear_error(tiny_model, tmp_path):
    low, out = _write_pair(tiny_model, tmp_path)
    recorded = file_sha256(low)
    t = load_file(str(low))
    t["projector.net.0.bias"] = t["projector.net.0.bias"] + 1
    with safe_open(str(low), framework="pt") as f:
        save_file(t, str(low), metadata=f.metadata())
    with pytest.raises(ValueError) as e:
        h.load_model(out)
    for needle in [str(out), str(low.name), recorded, file_sha256(low)]:
        assert needle in str(e.value)
    low.unlink()
    with pytest.raises(ValueError, match="does not exist"):
        h.load_model(out)
    other = tiny_model.config.lewm_only()
    other.history = 1
    foreign = h.build(other)
    h.save_model(foreign, low)
    _set_metadata(out, low_level_sha256=file_sha256(low))
    with pytest.raises(ValueError, match="is not the low level of .*differs in history_size"):
        h.load_model(out)
    _set_metadata(out, low_level_file="")
    with pytest.raises(ValueError, match="does not exist"):
        h.load_model(out)


def test_split_writer_checks_the_lewm_holds_the_low_level(tiny_model, tmp_path):
    low = tmp_path / "lewm.safetensors"
    other = _lewm_of(tiny_model)
    h.randomize_(other, 8)
    h.save_model(other, low)
    with pytest.raises(ValueError, match="does not hold the model's low level"):
        h.save_model(tiny_model, tmp_path / "hilewm.safetensors", low_level=low)
    with pytest.raises(ValueError, match="only a Hi-LeWM model"):
        h.save_model(other, tmp_path / "x.safetensors", low_level=low)


def test_split_pair_reports_tensors_in_the_wrong_file(tiny_model, tmp_path):
    low, out = _write_pair(tiny_model, tmp_path)
    with safe_open(str(out), framework="pt") as f:
        meta = f.metadata()
    t = load_file(str(out))
    t["encoder.layernorm.bias"] = torch.zeros(32)
    del t["macro_to_condition.bias"]
    save_file(t, str(out), metadata={**meta, LOW_LEVEL_SHA256: file_sha256(low)})
    with pytest.raises(ValueError) as e:
        h.load_model(out)
    assert "unexpected encoder.layernorm.bias in" in str(e.value)
    assert "missing macro_to_condition.bias" in str(e.value)


# ----- sharded files: no file over a size limit -----

def test_sharded_file_loads_as_the_whole_file_and_checks_its_shards(tiny_model, tmp_path):
    from hilewm_train.export import SHARD_FILES, SHARD_OF, model_files

    whole = tmp_path / "whole.safetensors"
    h.save_model(tiny_model, whole)
    limit = whole.stat().st_size // 3 + (1 << 16)
    p = tmp_path / "m.safetensors"
    h.save_model(tiny_model, p, max_file_bytes=limit)
    files = model_files(p)
    assert len(files) >= 3 and files[1].name == "m.shard-1.safetensors"
    assert all(f.stat().st_size <= limit for f in files)
    assert_same_model(h.load_model(whole), h.load_model(p))
    # a split Hi-LeWM file on a sharded LeWM
    low, out = tmp_path / "lewm.safetensors", tmp_path / "hilewm.safetensors"
    h.save_model(_lewm_of(tiny_model), low, max_file_bytes=limit)
    h.save_model(tiny_model, out, low_level=low)
    assert_same_model(h.load_model(whole), h.load_model(out))
    # a shard alone, a changed shard, a missing shard
    with pytest.raises(ValueError, match="is a shard of m.safetensors"):
        h.load_model(files[1], config=tiny_model.config)
    t = load_file(str(files[1]))
    k = next(iter(t))
    t[k] = t[k] + 1
    save_file(t, str(files[1]), metadata={SHARD_OF: "m.safetensors"})
    with pytest.raises(ValueError, match="m.shard-1.safetensors has sha256 .* not the recorded"):
        h.load_model(p)
    files[1].unlink()
    with pytest.raises(ValueError, match="m.shard-1.safetensors does not exist"):
        h.load_model(p)
    with safe_open(str(p), framework="pt") as f:
        assert SHARD_FILES in f.metadata()
    with pytest.raises(ValueError, match="alone exceeds max_file_bytes"):
        h.save_model(tiny_model, tmp_path / "x.safetensors", max_file_bytes=1 << 16)
