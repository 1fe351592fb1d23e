#!/usr/bin/env bash
# The shipped PushT models, from nothing, in one command (weights/pusht/README.md explains each
# stage and its figures). Every stage is resumable: run the same command again after an
# interruption and it continues from the last checkpoint; finished stages are skipped.
#
#   bash train/pusht_recipe.sh HILEWM_BINARY WORK_DIR [OUT_DIR]
#   DEVICE=cuda THREADS=8 bash train/pusht_recipe.sh target/release/hilewm /tmp/pusht weights/pusht
#
# Stages: collect the frames of a fast expert (train/expert-fast.json) -> the state-grounded conv
# encoder (train_encoder.py) -> the LeWM predictor on its frozen latents (train_predictor.py,
# teacher forced, then on the planner's own 5-block rollout) -> frames of the default expert with
# exploration segments (train/expert-explore.json), the model's action statistics moved to them
# (restat_actions.py) and the rollout objective continued on them -> the Hi-LeWM high level on
# the first LeWM (train_high.py), moved onto the calibrated one -> the f16 files in OUT_DIR (lewm.safetensors, and
# hilewm.safetensors holding the high level only, completed by lewm.safetensors), each checked
# with `hilewm forward`. The evaluation trajectories are the default expert's (no exploration).
set -euo pipefail
BIN=$(realpath "${1:?usage: pusht_recipe.sh HILEWM_BINARY WORK_DIR [OUT_DIR]}")
WORK=${2:?usage: pusht_recipe.sh HILEWM_BINARY WORK_DIR [OUT_DIR]}
OUT=${3:-$WORK/ship}
DEVICE=${DEVICE:-cpu}
THREADS=${THREADS:-2}
ENC_THREADS=${ENC_THREADS:-1}   # the conv encoder's small convolutions ran faster on 1 thread than 2 here
ENC_STEPS=${ENC_STEPS:-2500}
PRED_STEPS=${PRED_STEPS:-3000}
ROLL_STEPS=${ROLL_STEPS:-2000}
CAL_STEPS=${CAL_STEPS:-0}     # the shipped files: 0 (the moved statistics only); > 0 continues the rollout objective on the new data
HIGH_STEPS=${HIGH_STEPS:-250}
HIGH_DEPTH=${HIGH_DEPTH:-3}   # 6 (published) does not fit weights/'s 50 MiB beside the LeWM in f16
PY=${PYTHON:-python3}
HERE=$(cd "$(dirname "$0")" && pwd)
[ -x "$BIN" ] || { echo "pusht_recipe.sh: $BIN is not an executable hilewm binary" >&2; exit 2; }
mkdir -p "$WORK" "$OUT"

# run_stage DIR DONE_FILE SCRIPT ARGS...: skip when DONE_FILE exists, resume when DIR has a checkpoint
run_stage() {
    local dir=$1 done=$2 script=$3
    shift 3
    if [ -f "$done" ]; then echo "== $script: done ($done)"; return; fi
    if [ -f "$dir/ckpt.pt" ]; then
        echo "== $script: resuming $dir"
        "$PY" "$HERE/$script" --run "$dir" --resume --device "$DEVICE" --threads "$THREADS"
    else
        echo "== $script: $dir"
        "$PY" "$HERE/$script" --run "$dir" "$@"
    fi
}

if [ ! -f "$WORK/data/collect.json" ] || [ -n "$(ls "$WORK"/data/*.partial 2>/dev/null)" ]; then
    "$BIN" collect --episodes 2200 --seed 1 --image-size 64 --expert "$HERE/expert-fast.json" --out "$WORK/data"   # reuses finished shards
fi
THREADS=$ENC_THREADS run_stage "$WORK/encoder" "$WORK/encoder/encoder.pt" train_encoder.py \
    --data "$WORK/data" --steps "$ENC_STEPS" --batch 64 --lr 1e-3 --eval-every 500 --ckpt-every 100 \
    --log-every 50 --device "$DEVICE" --threads "$ENC_THREADS" --seed 0
run_stage "$WORK/predictor" "$WORK/predictor/done" train_predictor.py \
    --encoder "$WORK/encoder/encoder.pt" --data "$WORK/data" --steps "$PRED_STEPS" --batch 128 --lr 3e-4 \
    --eval-every 250 --eval-clips 512 --ckpt-every 50 --export-every 250 --log-every 25 \
    --device "$DEVICE" --threads "$THREADS" --seed 0 --hilewm "$BIN"
grep -q '"event": "done"' "$WORK/predictor/log.jsonl" && touch "$WORK/predictor/done"
# the rollout stage reuses the teacher-forced stage's latent cache (same encoder, same data)
mkdir -p "$WORK/rollout"
[ -f "$WORK/rollout/latents.npy" ] || ln -f "$WORK/predictor/latents.npy" "$WORK/predictor/latents.json" "$WORK/rollout/"
# the planner's own 5-block rollout objective, for stages 3b and 3c
ROLLOUT=(--rollout 5 --batch 64 --lr 1e-4 --warmup 0.03 --eval-every 250 --eval-clips 512 --ckpt-every 50
    --export-every 250 --log-every 25 --device "$DEVICE" --threads "$THREADS" --seed 0 --hilewm "$BIN")
run_stage "$WORK/rollout" "$WORK/rollout/done" train_predictor.py \
    --encoder "$WORK/encoder/encoder.pt" --init-from "$WORK/predictor/lewm.safetensors" --data "$WORK/data" \
    --steps "$ROLL_STEPS" "${ROLLOUT[@]}"
grep -q '"event": "done"' "$WORK/rollout/log.jsonl" && touch "$WORK/rollout/done"
# The default expert's data, with exploration segments; the model continues on it, its action
# statistics first moved to the new data (an exact change of the action encoder's input layer).
if [ ! -f "$WORK/data-explore/collect.json" ] || [ -n "$(ls "$WORK"/data-explore/*.partial 2>/dev/null)" ]; then
    "$BIN" collect --episodes 2200 --seed 1 --image-size 64 --expert "$HERE/expert-explore.json" --out "$WORK/data-explore"
fi
mkdir -p "$WORK/calibrated"
[ -f "$WORK/calibrated/start.safetensors" ] || "$PY" "$HERE/restat_actions.py" --src "$WORK/rollout/lewm.safetensors" \
    --data "$WORK/data-explore" --out "$WORK/calibrated/start.safetensors"
if [ "$CAL_STEPS" -gt 0 ]; then
    run_stage "$WORK/calibrated" "$WORK/calibrated/done" train_predictor.py \
        --encoder "$WORK/calibrated/start.safetensors" --init-from "$WORK/calibrated/start.safetensors" --data "$WORK/data-explore" \
        --steps "$CAL_STEPS" "${ROLLOUT[@]}"
    grep -q '"event": "done"' "$WORK/calibrated/log.jsonl" && touch "$WORK/calibrated/done"
else
    cp "$WORK/calibrated/start.safetensors" "$WORK/calibrated/lewm.safetensors"
fi
"$PY" "$HERE/ship_weights.py" --src "$WORK/calibrated/lewm.safetensors" --out "$OUT/lewm.safetensors" --max-file-mib 19 \
    --hilewm "$BIN" --data "$WORK/data-explore" --threads "$THREADS"
# The high level learns on the first LeWM's latents (the encoder is frozen throughout, so they are
# the calibrated LeWM's too); it then takes the calibrated LeWM's statistics and low level.
run_stage "$WORK/high" "$WORK/high/done" train_high.py \
    --lewm "$WORK/rollout/lewm.safetensors" --data "$WORK/data" --waypoints random_sorted \
    --steps "$HIGH_STEPS" --batch 128 --lr 3e-4 --warmup 0.02 --high-depth "$HIGH_DEPTH" --phases 0 \
    --eval-every 100 --eval-clips 512 --ckpt-every 25 --export-every 100 --device "$DEVICE" \
    --threads "$THREADS" --seed 0 --hilewm "$BIN"
grep -q '"event": "done"' "$WORK/high/log.jsonl" && touch "$WORK/high/done"
"$PY" "$HERE/restat_actions.py" --src "$WORK/high/hilewm.safetensors" --low-level "$WORK/calibrated/lewm.safetensors" \
    --out "$WORK/high/hilewm-calibrated.safetensors"
"$PY" "$HERE/ship_weights.py" --src "$WORK/high/hilewm-calibrated.safetensors" --out "$OUT/hilewm.safetensors" \
    --low-level "$OUT/lewm.safetensors" --hilewm "$BIN" --data "$WORK/data-explore" --threads "$THREADS"
ls -l "$OUT"
