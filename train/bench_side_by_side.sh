#!/usr/bin/env bash
# Side by side on one machine: hilewm's 50-env flat solve (all envs batched through the CPU
# backend) against the reference planner (PyTorch fp32, envs one after another, the same
# thread count), both with the same CEM budget per env (300 samples, top-k 30, h 5, ITERS
# iterations). The reference's time grows linearly with the env count (it solves them one by
# one), so each round runs REF_ENVS of its envs and scales to 50.
#
# The two alternate for ROUNDS rounds, so both see the same minutes of a shared host whose
# speed swings by up to 2x from one minute to the next; every round's ratio is printed, then
# the ratio of the medians and the ratio of the sums.
#   train/bench_side_by_side.sh HILEWM_BIN [ITERS=10] [REF_ENVS=4] [OUT_DIR=runs/bench] [ROUNDS=1]
set -euo pipefail
bin=$(realpath "$1"); iters=${2:-10}; ref_envs=${3:-4}; out=$(realpath -m "${4:-runs/bench}"); rounds=${5:-1}
py=${PYTHON:-/work/venv/bin/python}
mkdir -p "$out"
cd "$(dirname "$0")/.."
for r in $(seq 1 "$rounds"); do
    "$bin" bench --envs 50 --threads 2 --iterations "$iters" --solves-only --out "$out/hilewm-$r.json" | tee "$out/hilewm-$r.txt"
    "$py" train/bench_reference.py --envs "$ref_envs" --threads 2 --iters "$iters" --json "$out/ref-$r.json" | tee "$out/ref-$r.txt"
done
"$py" - "$out" "$rounds" <<'PY'
import json, statistics, sys
out, rounds = sys.argv[1], int(sys.argv[2])
ours, ref50 = [], []
for r in range(1, rounds + 1):
    h = json.load(open(f"{out}/hilewm-{r}.json"))
    ours.append(next(f["value"] for f in h["figures"] if f["name"] == "flat-solve-E50"))
    ref50.append(json.load(open(f"{out}/ref-{r}.json"))["s_per_env_solve"] * 50)
    print(f"round {r}: hilewm 50-env solve {ours[-1]:.1f} s; reference {ref50[-1] / 50:.2f} s per env x 50 = {ref50[-1]:.1f} s; ratio {ref50[-1] / ours[-1]:.2f}x")
mo, mr = statistics.median(ours), statistics.median(ref50)
print(f"median: hilewm {mo:.1f} s, reference {mr:.1f} s, ratio {mr / mo:.2f}x; ratio of sums {sum(ref50) / sum(ours):.2f}x ({rounds} rounds)")
PY
