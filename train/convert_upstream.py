#!/usr/bin/env python3
"""Convert upstream checkpoints to hilewm safetensors (keys unchanged, config in the metadata).

LeWM (the public releases: `weights.pt` + `config.json`, the resolved hydra model tree):
    python train/convert_upstream.py --weights weights.pt --config config.json \
        --stats-file pusht_data.safetensors --out lewm.safetensors [--dtype f16]
Hi-LeWM (a `HiJEPA` state_dict; no released config, so give a HiJEPA-layout JSON or a preset):
    python train/convert_upstream.py --weights hijepa.pt --config hijepa.json \
        --action-mean 0.0 0.0 --action-std 1.0 1.0 --out hilewm.safetensors

Action statistics are not in upstream configs: pass --action-mean/--action-std, or --stats-file
(a JSON {"mean": [...], "std": [...]}, or a hilewm dataset file / shard folder, whose non-NaN
action rows are used), unless the config already carries `action_stats`.
The state_dict is loaded into the PyTorch twin strictly (every missing, unexpected or mis-shaped
key is reported at once); `--hilewm BIN` also checks that `hilewm forward` on the written file
reproduces the twin.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hilewm_train.config import ActionStats, ConfigError, ModelConfig, preset  # noqa: E402
from hilewm_train.export import canonical_key, save_model  # noqa: E402
from hilewm_train.models import build  # noqa: E402


def read_state_dict(path: Path, strip_prefix: str | None) -> dict:
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file
        obj = load_file(str(path))
    else:
        obj = torch.load(path, map_location="cpu", weights_only=False)
    if isinstance(obj, torch.nn.Module):
        obj = obj.state_dict()
    if isinstance(obj, dict):
        for k in ("state_dict", "model", "model_state_dict"):
            if k in obj and isinstance(obj[k], dict) and not isinstance(obj[k], torch.Tensor):
                obj = obj[k]
                break
    if not isinstance(obj, dict) or not all(isinstance(v, torch.Tensor) for v in obj.values()):
        raise ValueError(f"{path}: not a state_dict (a mapping of names to tensors)")
    if strip_prefix:
        obj = {(k[len(strip_prefix):] if k.startswith(strip_prefix) else k): v for k, v in obj.items()}
    return obj


def read_stats(a, config: ModelConfig) -> ActionStats | None:
    if a.action_mean is not None or a.action_std is not None:
        if a.action_mean is None or a.action_std is None:
            raise ValueError("give both --action-mean and --action-std")
        return ActionStats(list(a.action_mean), list(a.action_std))
    if a.stats_file:
        p = Path(a.stats_file)
        if p.suffix == ".json":
            v = json.loads(p.read_text())
            return ActionStats(list(map(float, v["mean"])), list(map(float, v["std"])))
        from hilewm_train.data import PushTData, action_stats
        d = PushTData(p, pixels=False)
        mean, std = action_stats(d, d.episodes)
        return ActionStats(mean, std)
    return config.action_stats


def load_into_twin(config: ModelConfig, state: dict):
    model = build(config)
    want = model.state_dict()
    state = {canonical_key(k): v for k, v in state.items()}
    missing = [k for k in want if k not in state and not k.endswith("num_batches_tracked")]
    unexpected = [k for k in state if k not in want]
    shapes = [f"{k}: checkpoint {list(state[k].shape)} != config {list(want[k].shape)}"
              for k in want if k in state and state[k].shape != want[k].shape]
    problems = [f"missing {k}" for k in missing] + [f"unexpected {k}" for k in unexpected] + shapes
    if problems:
        raise ValueError(f"{len(problems)} problems:\n  " + "\n  ".join(problems))
    state = {k: (v.float() if v.is_floating_point() else v) for k, v in state.items()}
    model.load_state_dict(state, strict=False)
    return model.eval()


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--weights", required=True, help="weights.pt / state_dict (.pt, .ckpt or .safetensors)")
    p.add_argument("--config", help="config.json (upstream hydra tree or HiJEPA layout)")
    p.add_argument("--preset", help="instead of --config: lewm-pusht or hilewm-pusht")
    p.add_argument("--out", required=True)
    p.add_argument("--dtype", default="f32", choices=["f32", "f16", "bf16"])
    p.add_argument("--action-mean", type=float, nargs="+")
    p.add_argument("--action-std", type=float, nargs="+")
    p.add_argument("--stats-file")
    p.add_argument("--strip-prefix", help="drop this prefix from every key (e.g. 'module.' or 'model.')")
    p.add_argument("--hilewm", help="hilewm binary: verify the written file with `hilewm forward`")
    a = p.parse_args(argv)
    try:
        if (a.config is None) == (a.preset is None):
            raise ValueError("give exactly one of --config and --preset")
        config = preset(a.preset) if a.preset else ModelConfig.from_json(json.loads(Path(a.config).read_text()))
        stats = read_stats(a, config)
        if stats is None:
            raise ValueError("no action statistics: pass --action-mean/--action-std or --stats-file")
        config.action_stats = stats
        config.validate()
        model = load_into_twin(config, read_state_dict(Path(a.weights), a.strip_prefix))
    except (ValueError, ConfigError, OSError, KeyError) as e:
        raise SystemExit(f"convert_upstream: {e}")
    save_model(model, a.out, a.dtype, extra_metadata={"converted_from": Path(a.weights).name})
    n = sum(t.numel() for t in model.state_dict().values() if t.is_floating_point())
    print(f"{a.out}: {config.layout} model, {n} parameters, {a.dtype}")
    if a.hilewm:
        from hilewm_train.training import check_with_hilewm
        errs = check_with_hilewm(a.out, a.hilewm)
        print("hilewm forward vs twin, max rel err:", json.dumps(errs))
        if not errs["ok"]:
            raise SystemExit(1)


if __name__ == "__main__":
    main()
