#!/usr/bin/env bash
# GPU check on a machine with a real GPU. Builds nothing: give it a prebuilt release binary.
# Runs `hilewm info`, then in f32 and in f16 (--precision; f16 needs the adapter's shader-f16,
# and its steps record the refusal where it is missing): the full-size parity check on a random
# published-size model (f32: GPU vs CPU; f16: vs the GPU in f32 and vs the CPU, per tensor), a
# per-kernel profile of one 50-env cost call, and `hilewm bench --backend gpu`. Every step has
# its own timeout so the whole check stays under 9 minutes. Results go to OUT.
#   scripts/gpu-check.sh [BIN=target/release/hilewm] [OUT=gpu-check]
set -euo pipefail
BIN=${1:-target/release/hilewm}
OUT=${2:-gpu-check}
[ -x "$BIN" ] || { echo "no executable $BIN (build it first: cargo build --release)" >&2; exit 2; }
mkdir -p "$OUT"
export NODEVICE_SELECT=1
step() { # name, timeout seconds, command...
  local name=$1 t=$2; shift 2
  echo "== $name (limit ${t}s): $*" | tee "$OUT/$name.txt"
  local start=$SECONDS rc=0
  timeout "$t" "$@" >>"$OUT/$name.txt" 2>&1 || rc=$?
  echo "== $name: exit $rc after $((SECONDS - start)) s" | tee -a "$OUT/$name.txt"
  tail -n 40 "$OUT/$name.txt"
  return 0
}
step info 30 "$BIN" info
step parity 120 "$BIN" parity --preset hilewm-pusht --envs 2 --samples 300 --horizon 5 --high-horizon 3 --images 4
step parity-f16 120 "$BIN" parity --precision f16 --preset hilewm-pusht --envs 2 --samples 300 --horizon 5 --high-horizon 3 --images 4
step profile 45 "$BIN" profile --preset lewm-pusht --envs 50 --samples 300 --horizon 5 --trace "$OUT/profile-trace.json"
step profile-f16 45 "$BIN" profile --precision f16 --preset lewm-pusht --envs 50 --samples 300 --horizon 5 --trace "$OUT/profile-trace-f16.json"
step bench 120 "$BIN" bench --backend gpu --preset hilewm-pusht --high-envs 50 --envs 1,50 --samples 300 --iterations 30 --horizon 5 --images 64 --out "$OUT/bench-gpu.json"
step bench-f16 120 "$BIN" bench --backend gpu --precision f16 --preset hilewm-pusht --high-envs 50 --envs 1,50 --samples 300 --iterations 30 --horizon 5 --images 64 --out "$OUT/bench-gpu-f16.json"
echo "results in $OUT/"
