"""The JSON config loader accepts what config.rs accepts and round-trips the presets."""
import json

import pytest

import hilewm_train as h
from hilewm_train.config import ConfigError
from make_fixtures import tiny_cnn_config, tiny_lewm_config


@pytest.mark.parametrize("make", [h.lewm_pusht, h.hilewm_pusht, h.tiny, tiny_lewm_config, tiny_cnn_config])
def test_json_round_trip(make):
    c = make()
    back = h.ModelConfig.from_json(json.loads(c.to_json_string()))
    assert back == c


def test_upstream_release_config_json():
    # The resolved hydra tree of a public LeWM release: ViT by size name, no hilewm keys.
    upstream = {
        "_target_": "stable_worldmodel.wm.lewm.LeWM",
        "encoder": {"_target_": "stable_pretraining.backbone.utils.vit_hf", "size": "tiny",
                    "patch_size": 14, "image_size": 224, "pretrained": False, "use_mask_token": False},
        "predictor": {"_target_": "module.ARPredictor", "num_frames": 3, "input_dim": 192, "hidden_dim": 192,
                      "output_dim": 192, "depth": 6, "heads": 16, "mlp_dim": 2048, "dim_head": 64,
                      "dropout": 0.1, "emb_dropout": 0.0},
        "action_encoder": {"_target_": "module.Embedder", "input_dim": 10, "emb_dim": 192},
        "projector": {"_target_": "module.MLP", "input_dim": 192, "output_dim": 192, "hidden_dim": 2048,
                      "norm_fn": {"_target_": "torch.nn.BatchNorm1d", "_partial_": True}},
        "pred_proj": {"_target_": "module.MLP", "input_dim": 192, "output_dim": 192, "hidden_dim": 2048,
                      "norm_fn": {"_target_": "torch.nn.BatchNorm1d", "_partial_": True}},
    }
    c = h.ModelConfig.from_json(upstream)
    assert c == h.lewm_pusht()
    assert c.frameskip == 5 and c.action_dim == 2 and c.action_stats is None


@pytest.mark.parametrize("edit, needle", [
    (lambda v: v.pop("projector"), "missing 'projector'"),
    (lambda v: v["encoder"].update(size="huge"), "encoder.size 'huge'"),
    (lambda v: v["low_predictor"].update(depth=-1), "'low_predictor.depth' must be a non-negative integer"),
    (lambda v: v["low_predictor"].update(output_dim=7), "low_predictor.output_dim = 7"),
    (lambda v: v["encoder"].update(image_size=30), "not a multiple of patch_size"),
    (lambda v: v["action_stats"].update(std=[1.0, 0.0]), "std must be > 0"),
    (lambda v: v["macro_to_condition"].update(in_features=9), "macro_to_condition.in_features 9"),
])
def test_bad_configs_name_the_problem(edit, needle):
    v = h.tiny().to_json()
    edit(v)
    with pytest.raises(ConfigError, match=needle.replace("(", r"\(").replace(")", r"\)").replace(".", r"\.")):
        h.ModelConfig.from_json(v)


@pytest.mark.parametrize("edit, needle", [
    (lambda e: e.update(kind="resnet"), "encoder.kind 'resnet'"),
    (lambda e: e.update(image_size=20), "not a multiple of 2^3"),
    (lambda e: e.update(kernel_sizes=[5, 3]), "3 channels and 2 kernel_sizes"),
    (lambda e: e.update(kernel_sizes=[5, 4, 3]), "kernel_sizes must be odd"),
    (lambda e: e.update(channels=[4, "6", 8]), "'encoder.channels' must be a list of non-negative integers"),
    (lambda e: e.pop("hidden_size"), "missing 'encoder.hidden_size'"),
])
def test_bad_cnn_configs_name_the_problem(edit, needle):
    v = tiny_cnn_config().to_json()
    edit(v["encoder"])
    with pytest.raises(ConfigError, match=needle.replace("(", r"\(").replace(")", r"\)").replace(".", r"\.").replace("^", r"\^")):
        h.ModelConfig.from_json(v)
