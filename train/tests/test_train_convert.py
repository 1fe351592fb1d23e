"""convert_upstream.py: upstream state_dicts + config.json -> hilewm safetensors, keys unchanged."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import convert_upstream  # noqa: E402
from hilewm_train import config as C  # noqa: E402
from hilewm_train.export import load_model, randomize_, v5_key  # noqa: E402
from hilewm_train.models import build  # noqa: E402


def upstream_tree(cfg):
    """The config as a release's config.json has it: no action_stats, no hilewm-only keys."""
    v = cfg.to_json()
    for k in ("action_stats", "frameskip", "action_dim"):
        v.pop(k, None)
    return v


@pytest.mark.parametrize("layout", ["lewm", "hilewm"])
@pytest.mark.parametrize("names", [4, 5])
def test_convert_round_trip(tmp_path, layout, names):
    cfg = C.tiny() if layout == "hilewm" else C.tiny().lewm_only()
    cfg.action_stats = None
    model = build(cfg)
    randomize_(model, 3)
    sd = {(v5_key(k) if names == 5 else k): v for k, v in model.state_dict().items()}
    torch.save(sd, tmp_path / "weights.pt")
    (tmp_path / "config.json").write_text(json.dumps(upstream_tree(cfg)))
    out = tmp_path / "out.safetensors"
    convert_upstream.main(["--weights", str(tmp_path / "weights.pt"), "--config", str(tmp_path / "config.json"),
                           "--action-mean", "0.1", "-0.2", "--action-std", "0.3", "0.4", "--out", str(out)])
    m = load_model(out)
    assert m.config.layout == layout
    assert m.config.action_stats.mean == [0.1, -0.2] and m.config.action_stats.std == [0.3, 0.4]
    got = m.state_dict()
    for k, v in model.state_dict().items():
        assert torch.equal(got[k], v), k


def test_convert_reports_every_problem(tmp_path):
    cfg = C.tiny().lewm_only()
    sd = build(cfg).state_dict()
    sd.pop("predictor.pos_embedding")
    sd["extra.weight"] = torch.zeros(2)
    sd["pred_proj.net.0.weight"] = torch.zeros(3, 3)
    torch.save({"state_dict": sd}, tmp_path / "w.pt")
    (tmp_path / "config.json").write_text(json.dumps(upstream_tree(cfg)))
    with pytest.raises(SystemExit) as e:
        convert_upstream.main(["--weights", str(tmp_path / "w.pt"), "--config", str(tmp_path / "config.json"),
                               "--action-mean", "0", "0", "--action-std", "1", "1", "--out", str(tmp_path / "o.safetensors")])
    msg = str(e.value)
    assert "3 problems" in msg and "missing predictor.pos_embedding" in msg
    assert "unexpected extra.weight" in msg and "pred_proj.net.0.weight" in msg


def test_convert_needs_stats(tmp_path):
    cfg = C.tiny().lewm_only()
    torch.save(build(cfg).state_dict(), tmp_path / "w.pt")
    (tmp_path / "config.json").write_text(json.dumps(upstream_tree(cfg)))
    with pytest.raises(SystemExit, match="no action statistics"):
        convert_upstream.main(["--weights", str(tmp_path / "w.pt"), "--config", str(tmp_path / "config.json"),
                               "--out", str(tmp_path / "o.safetensors")])
    (tmp_path / "stats.json").write_text(json.dumps({"mean": [1.0, 2.0], "std": [3.0, 4.0]}))
    convert_upstream.main(["--weights", str(tmp_path / "w.pt"), "--config", str(tmp_path / "config.json"),
                           "--stats-file", str(tmp_path / "stats.json"), "--out", str(tmp_path / "o.safetensors")])
    assert load_model(tmp_path / "o.safetensors").config.action_stats.std == [3.0, 4.0]
