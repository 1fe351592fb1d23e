#!/usr/bin/env python3
"""Write a trained model as the shipped f16 file and check it: `hilewm forward` against the
twin on the stored weights, the pose probe, the file size.

    python train/ship_weights.py --src /work/runs/lewm/run/lewm.safetensors \
        --out weights/pusht/lewm.safetensors --hilewm /work/bin/hilewm --data /work/runs/data64
    python train/ship_weights.py --src /work/runs/high/run/hilewm.safetensors \
        --out weights/pusht/hilewm.safetensors --low-level weights/pusht/lewm.safetensors \
        --hilewm /work/bin/hilewm --data /work/runs/data64

With --low-level, a Hi-LeWM model is written split: the high level only, naming the shipped LeWM
file (path relative to the output's folder, and its sha256), which must hold the model's low
level as stored; every check then runs on the pair.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from hilewm_train.export import load_model, model_files, save_model  # noqa: E402
from hilewm_train.training import atomic_export, check_with_hilewm  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--src", required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--dtype", default="f16", choices=["f32", "f16", "bf16"])
    p.add_argument("--low-level", metavar="LEWM_FILE",
                   help="write a Hi-LeWM model's high level only, on this LeWM file as its low level")
    p.add_argument("--max-file-mib", type=float, help="no file over this size: the rest goes into shards beside it")
    p.add_argument("--hilewm", help="hilewm binary for the forward check")
    p.add_argument("--data", help="dataset with frames: also run the pose probe on the shipped file")
    p.add_argument("--heldout-episodes", type=int, default=200)
    p.add_argument("--threads", type=int, default=2)
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    model = load_model(a.src, torch.float32)
    from safetensors import safe_open
    with safe_open(a.src, framework="pt") as f:
        meta = {k: v for k, v in (f.metadata() or {}).items() if k != "config"}
    for k in ("shard_files", "shard_of", "low_level_file", "low_level_sha256"):
        meta.pop(k, None)
    if a.max_file_mib:
        save_model(model, a.out, a.dtype, extra_metadata=meta, low_level=a.low_level,
                   max_file_bytes=int(a.max_file_mib * 2**20))
    else:
        atomic_export(lambda t: save_model(model, t, a.dtype, extra_metadata=meta, low_level=a.low_level), Path(a.out))
    rec = {"out": a.out, "files": {str(f): f.stat().st_size for f in model_files(a.out)}, "dtype": a.dtype}
    if a.low_level:
        rec["low_level"] = {"file": a.low_level, "bytes": Path(a.low_level).stat().st_size}
    if a.hilewm:
        rec["hilewm_forward_rel_err"] = check_with_hilewm(a.out, a.hilewm)
    if a.data:
        import probe
        rec["probe"] = probe.main(["--weights", a.out, "--data", a.data, "--heldout-episodes",
                                   str(a.heldout_episodes), "--threads", str(a.threads)])
    print(json.dumps(rec))


if __name__ == "__main__":
    main()
