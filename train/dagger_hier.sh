#!/usr/bin/env bash
# A DAgger round from hierarchical episodes (weights/pusht/README.md, "What did not work"): the shipped
# LeWM plans on the training split with the hierarchical low level (h_l 2, r_l 1, CEM 100 x 10),
# its executed episodes and the probes of each solve are recorded, and the rollout objective
# continues from the shipped LeWM on the exploration collection mixed half and half with them,
# so the predictor sees the short, fast moves that stage-wise planning asks of it.
#   h1-oracle      oracle subgoals, staged d = 50, seed 101 (episodes and probes)
#   h1-hilewmc     Hi-LeWM-C staged d = 50, seed 102 (episodes and probes)
#   h1-oracle-d25  oracle subgoals, staged d = 25, seed 103 (episodes and probes)
#   h1-flat-d25    flat d = 25, seed 104 (episodes, listed twice: keeps flat's regime in the mix)
# Each recording and the training resume or are skipped once done.
# usage: dagger_hier.sh HILEWM_BINARY WORK_DIR; env: DATA (the exploration collection, default
# WORK_DIR/../data-explore), PY (python with train/requirements.txt), THREADS (default 1).
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
BIN=$(realpath "${1:?usage: dagger_hier.sh HILEWM_BINARY WORK_DIR}")
R=${2:?usage: dagger_hier.sh HILEWM_BINARY WORK_DIR}
DATA=${DATA:-$R/../data-explore}
PY=${PY:-python3}
THREADS=${THREADS:-1}
LEWM=$HERE/../weights/pusht/lewm.safetensors
mkdir -p "$R"
C100=(--set low.cem.samples=100 --set low.cem.iterations=10 --set low.cem.topk=10 --set retire_solved=true)
# rec NAME VARIANT SEED PROBES(yes|no) ARGS...: one recorded 50-episode cell of the training split.
rec() {
    local name=$1 variant=$2 seed=$3 probes=$4
    shift 4
    [ -f "$R/$name.done" ] && return
    echo "== $(date -u +%H:%M:%S) $name"
    local extra=()
    [ "$probes" = yes ] && extra=(--record-probes "$R/$name-probes.safetensors" --probes 3)
    RAYON_NUM_THREADS=$THREADS "$BIN" eval --split train --variant "$variant" --episodes 50 --seeds "$seed" \
        --threads "$THREADS" --record-episodes "$R/$name-episodes.safetensors" "${extra[@]}" \
        --out "$R/$name.jsonl" "$@" "${C100[@]}"
    touch "$R/$name.done"
}
rec h1-oracle oracle 101 yes --preset pusht-d50-staged
rec h1-hilewmc hilewm-c 102 yes --preset pusht-d50-staged
rec h1-oracle-d25 oracle 103 yes --preset pusht-d25-staged
rec h1-flat-d25 flat 104 no --preset pusht-d25
if [ -f "$R/f1/ckpt.pt" ]; then
    "$PY" "$HERE/train_predictor.py" --run "$R/f1" --resume --threads "$THREADS"
else
    "$PY" "$HERE/train_predictor.py" --encoder "$LEWM" --init-from "$LEWM" --data "$DATA" --run "$R/f1" \
        --rollout 5 --batch 64 --lr 5e-5 --warmup 0.03 --steps 1200 \
        --extra-data "$R/h1-oracle-episodes.safetensors" "$R/h1-oracle-probes.safetensors" \
            "$R/h1-hilewmc-episodes.safetensors" "$R/h1-hilewmc-probes.safetensors" \
            "$R/h1-oracle-d25-episodes.safetensors" "$R/h1-oracle-d25-probes.safetensors" \
            "$R/h1-flat-d25-episodes.safetensors" "$R/h1-flat-d25-episodes.safetensors" \
        --extra-fraction 0.5 --ema 0.999 --threads "$THREADS" --seed 21 --eval-every 100 --ckpt-every 25 \
        --export-every 100 --hilewm "$BIN"
fi
grep -q '"event": "done"' "$R/f1/log.jsonl"
echo "== $(date -u +%H:%M:%S) trained: $R/f1/lewm.safetensors"
