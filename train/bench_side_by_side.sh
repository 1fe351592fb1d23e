#!/usr/bin/env bash
# Side by side on one machine: hilewm's 50-env flat solve (all envs batched through the CPU
# backend) against the reference planner (PyTorch fp32, envs one after another, the same
# thread count), both with the same CEM budget per env. The reference's time grows linearly
# with the env count (it solves them one by one), so it runs REF_ENVS envs and is scaled to 50.
#   train/bench_side_by_side.sh HILEWM_BIN [ITERS=30] [REF_ENVS=5] [OUT_DIR=runs/bench]
set -euo pipefail
bin=$1; iters=${2:-30}; ref_envs=${3:-5}; out=${4:-runs/bench}
py=${PYTHON:-/work/venv/bin/python}
mkdir -p "$out"
cd "$(dirname "$0")/.."
"$bin" bench --envs 50 --threads 2 --iterations "$iters" --images 4 --out "$out/hilewm.json" | tee "$out/hilewm.txt"
"$py" train/bench_reference.py --envs "$ref_envs" --threads 2 --iters "$iters" --json "$out/ref.json" | tee "$out/ref.txt"
"$py" - "$out" <<'PY'
import json, sys
out = sys.argv[1]
h = json.load(open(f"{out}/hilewm.json"))
ours = next(f["value"] for f in h["figures"] if f["name"] == "flat-solve-E50")
r = json.load(open(f"{out}/ref.json"))
ref50 = r["s_per_env_solve"] * 50
print(f"hilewm 50-env solve {ours:.1f} s; reference {r['s_per_env_solve']:.2f} s per env x 50 = {ref50:.1f} s; ratio {ref50 / ours:.2f}x")
PY
