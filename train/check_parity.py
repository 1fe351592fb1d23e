"""Published-size parity: `hilewm forward` against PyTorch, number for number.

Makes a seeded random model of a preset (default the published Hi-LeWM) and inputs for every
output of the `hilewm forward` contract, runs
`BINARY forward --weights W --inputs IN --out OUT [--backend B]`, and compares each output with
PyTorch in float64 (the truth) and float32 (what the reference code computes), as
max|a-b|/max|b|. Exits 1 when an output is missing or over `--tol` (1e-4, the fp32 parity tolerance).

    /work/venv/bin/python train/check_parity.py --hilewm target/release/hilewm [--backend cpu]
        [--preset hilewm-pusht|lewm-pusht|tiny] [--dtype f32|f16|bf16] [--vit-names 4|5]
        [--weights FILE] [--keep DIR]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

sys.path.insert(0, str(Path(__file__).resolve().parent))
import hilewm_train as hl  # noqa: E402
from hilewm_train.export import randomize_  # noqa: E402
from hilewm_train.reference import forward_all, random_inputs, rel_err  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hilewm", required=True, help="path to the hilewm binary")
    ap.add_argument("--backend", help="passed to `hilewm forward --backend`")
    ap.add_argument("--preset", default="hilewm-pusht", choices=sorted(hl.config.PRESETS))
    ap.add_argument("--weights", help="use this safetensors model instead of a random one")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--dtype", default="f32", choices=["f32", "f16", "bf16"], help="weight storage")
    ap.add_argument("--vit-names", type=int, default=4, choices=[4, 5])
    ap.add_argument("--tol", type=float, default=1e-4)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--keep", help="write model / inputs / outputs here instead of a temp dir")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    binary = Path(args.hilewm)
    if not binary.is_file():
        sys.exit(f"no hilewm binary at {binary}")

    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="hilewm-parity-"))
    work.mkdir(parents=True, exist_ok=True)
    w, inp_path, out_path = work / "model.safetensors", work / "inputs.safetensors", work / "out.safetensors"
    if args.weights:
        w = Path(args.weights)
    else:
        model = hl.build(hl.preset(args.preset))
        randomize_(model, args.seed)
        hl.save_model(model, w, dtype=args.dtype, vit_names=args.vit_names)
    config = hl.read_config(w)
    L = config.high.macro_encoder.max_seq_len if config.high else 1
    inputs = random_inputs(config, args.seed + 1, pixels_b=2, e=2, n=7, h_low=5, h_high=3,
                           chunk_lens=(1, L, max(1, L // 2), max(1, L - 3)), chunk_len=L)
    save_file({k: v.contiguous() for k, v in inputs.items()}, str(inp_path))

    ref = forward_all(hl.load_model(w, dtype=torch.float64), inputs)
    f32 = forward_all(hl.load_model(w, dtype=torch.float32), inputs)

    cmd = [str(binary), "forward", "--weights", str(w), "--inputs", str(inp_path), "--out", str(out_path)]
    if args.backend:
        cmd += ["--backend", args.backend]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        sys.exit(f"`{' '.join(cmd)}` failed ({r.returncode}):\n{r.stdout}{r.stderr}")
    got = load_file(str(out_path))

    rows, ok = {}, True
    for k in ref:
        if k not in got:
            rows[k] = "MISSING"
            ok = False
            continue
        if got[k].shape != ref[k].shape:
            rows[k] = f"shape {list(got[k].shape)} != {list(ref[k].shape)}"
            ok = False
            continue
        e64, e32 = rel_err(got[k], ref[k]), rel_err(got[k], f32[k])
        rows[k] = {"vs_torch_f64": e64, "vs_torch_f32": e32, "torch_f32_vs_f64": rel_err(f32[k], ref[k])}
        ok &= e64 <= args.tol
    report = {"weights": str(w), "preset": args.preset if not args.weights else None, "dtype": args.dtype,
              "vit_names": args.vit_names, "backend": args.backend, "binary_wall_s": wall, "tol": args.tol,
              "inputs": {k: list(v.shape) for k, v in inputs.items()}, "rel_err": rows,
              "extra_outputs": sorted(set(got) - set(ref)), "pass": ok}
    print(json.dumps(report, indent=1))
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
