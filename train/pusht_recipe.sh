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
# (restat_actions.py) -> four rounds of DAgger: the LeWM plans the training split (`hilewm eval
# --record-episodes / --record-probes`) and the rollout objective continues on the exploration
# data mixed with every recording so far (about 3 hours of planning and 4 of training on 2
# cores) -> the Hi-LeWM high level on the last LeWM and the exploration collection (train_high.py) ->
# the f16 files in OUT_DIR (lewm.safetensors, and hilewm.safetensors holding the high level only,
# completed by lewm.safetensors), each checked with `hilewm forward`. The evaluation trajectories
# are the default expert's (no exploration).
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
HIGH_STEPS=${HIGH_STEPS:-2000}   # the shipped run: a 3,000-step schedule cut to 2,000 at step 200
HIGH_DEPTH=${HIGH_DEPTH:-3}   # 6 (published) does not fit weights/'s 50 MiB beside the LeWM in f16
PY=${PYTHON:-python3}
HERE=$(cd "$(dirname "$0")" && pwd)
[ -x "$BIN" ] || { echo "pusht_recipe.sh: $BIN is not an executable hilewm binary" >&2; exit 2; }
mkdir -p "$WORK" "$OUT"

# run_stage DIR DONE_FILE SCRIPT ARGS...: skip when DONE_FILE exists, resume when DIR has a checkpoint
# (NOW=N: stop at step N of the schedule, on a resume too)
run_stage() {
    local dir=$1 done=$2 script=$3
    shift 3
    if [ -f "$done" ]; then echo "== $script: done ($done)"; return; fi
    if [ -f "$dir/ckpt.pt" ]; then
        echo "== $script: resuming $dir"
        "$PY" "$HERE/$script" --run "$dir" --resume --device "$DEVICE" --threads "$THREADS" ${NOW:+--max-steps-now "$NOW"}
    else
        echo "== $script: $dir"
        "$PY" "$HERE/$script" --run "$dir" "$@" ${NOW:+--max-steps-now "$NOW"}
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
    --export-every 250 --log-every 25 --device "$DEVICE" --threads "$THREADS" --hilewm "$BIN")
run_stage "$WORK/rollout" "$WORK/rollout/done" train_predictor.py \
    --encoder "$WORK/encoder/encoder.pt" --init-from "$WORK/predictor/lewm.safetensors" --data "$WORK/data" \
    --steps "$ROLL_STEPS" "${ROLLOUT[@]}" --seed 0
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
        --steps "$CAL_STEPS" "${ROLLOUT[@]}" --seed 0
    grep -q '"event": "done"' "$WORK/calibrated/log.jsonl" && touch "$WORK/calibrated/done"
else
    cp "$WORK/calibrated/start.safetensors" "$WORK/calibrated/lewm.safetensors"
fi
# --- DAgger: the LeWM plans the training split, and trains on what it did and what it believed ---
# The calibrated LeWM's f16 file: the model round 1 plans with, and the frozen encoder of every
# later stage (the latents they train on are its).
BASE=$WORK/calibrated/f16/lewm.safetensors
[ -f "$BASE" ] || "$PY" "$HERE/ship_weights.py" --src "$WORK/calibrated/lewm.safetensors" --out "$BASE" --max-file-mib 19 \
    --hilewm "$BIN" --data "$WORK/data-explore" --threads "$THREADS"
mkdir -p "$WORK/dagger"
# record NAME WEIGHTS SEEDS OUTPUTS EVAL_FLAGS...: 50 training-split episodes per seed, once.
# OUTPUTS: episodes (the executed episodes), probes:K (each solve's plan and the best candidate of
# K of its iterations) or both:K; the files are dagger/NAME.safetensors and dagger/NAME-probes.safetensors.
record() {
    local name=$1 weights=$2 seeds=$3 outputs=$4 ep=$WORK/dagger/$1.safetensors pr=$WORK/dagger/$1-probes.safetensors
    shift 4
    local want=()
    case $outputs in
        episodes) [ -f "$ep" ] || want=(--record-episodes "$ep") ;;
        probes:*) [ -f "$pr" ] || want=(--record-probes "$pr" --probes "${outputs#probes:}") ;;
        both:*) [ -f "$ep" ] && [ -f "$pr" ] || want=(--record-episodes "$ep" --record-probes "$pr" --probes "${outputs#both:}") ;;
    esac
    [ ${#want[@]} -eq 0 ] && { echo "== record $name: done"; return; }
    echo "== record $name: $weights, seeds $seeds"
    "$BIN" eval --weights "$weights" --split train --variant flat "$@" --episodes 50 --seeds "$seeds" \
        --threads "$THREADS" "${want[@]}"
}
MPPI=(--preset pusht-d25-mppi --set low.mppi.samples=100 --set low.mppi.iterations=5 --set low.mppi.topk=10)
CEM100=(--preset pusht-d25 --set low.cem.samples=100 --set low.cem.iterations=10 --set low.cem.topk=10)
CEM300=(--preset pusht-d25 --set retire_solved=true)   # the paper's CEM 300 x 30, the gate's solver
# dagger_stage NAME INIT SEED STEPS "OPTIONS" RECORDINGS...: the rollout objective from INIT on the
# exploration data, with the named recordings (dagger/R.safetensors; a name listed twice weighs
# twice) as --extra-data. OPTIONS as each shipped stage ran (--bf16, --extra-fraction, --ema);
# NOW=N in the environment stops the schedule at step N.
dagger_stage() {
    local name=$1 init=$2 seed=$3 steps=$4 opts=$5
    shift 5
    local extra=()
    for f in "$@"; do extra+=("$WORK/dagger/$f.safetensors"); done
    mkdir -p "$WORK/$name"
    # the exploration data's latents are s1a's (the same frozen encoder throughout)
    [ -f "$WORK/$name/latents.npy" ] || [ ! -f "$WORK/s1a/latents.npy" ] || ln -f "$WORK/s1a/latents.npy" "$WORK/s1a/latents.json" "$WORK/$name/"
    # shellcheck disable=SC2086
    run_stage "$WORK/$name" "$WORK/$name/done" train_predictor.py --encoder "$BASE" --init-from "$init" \
        --data "$WORK/data-explore" ${extra:+--extra-data "${extra[@]}"} --extra-heldout-episodes 20 \
        --steps "$steps" "${ROLLOUT[@]}" --seed "$seed" $opts
    touch "$WORK/$name/done"   # run_stage returned: the stage ran to its end (or to NOW)
}
# S1: the rollout objective continued on the exploration data, then a second schedule stopped at a third
dagger_stage s1a "$BASE" 0 1500 ""
NOW=1000 dagger_stage s1 "$WORK/s1a/lewm.safetensors" 1 3000 ""
# Round 1: the calibrated LeWM with MPPI 100 x 5 -> D1
record p1 "$BASE" 1,2,3,4,5,6,7,8 episodes "${MPPI[@]}"
dagger_stage d1 "$WORK/s1/lewm.safetensors" 2 900 "--extra-fraction 0.5" p1
# Round 2: D1 with MPPI 100 x 5 and CEM 100 x 10 -> D2
record p2m "$WORK/d1/lewm.safetensors" 9,10,11,12,13,14 episodes "${MPPI[@]}"
record p2c "$WORK/d1/lewm.safetensors" 15,16,17,18 episodes "${CEM100[@]}"
dagger_stage d2 "$WORK/d1/lewm.safetensors" 3 2500 "--bf16 --extra-fraction 0.5" p1 p2m p2c
# Round 3: D2 with CEM 100 x 10, MPPI 100 x 5 and CEM 300 x 30 (episodes, and its probe plans) -> E1, E3
record p3c "$WORK/d2/lewm.safetensors" 19,20,21,22 episodes "${CEM100[@]}"
record p3m "$WORK/d2/lewm.safetensors" 23,24,25 episodes "${MPPI[@]}"
record p4 "$WORK/d2/lewm.safetensors" 26,27 episodes "${CEM300[@]}"
record p4b "$WORK/d2/lewm.safetensors" 28 episodes "${CEM300[@]}"
record q1 "$WORK/d2/lewm.safetensors" 29,30,31 probes:6 "${CEM300[@]}"
dagger_stage e1 "$WORK/d2/lewm.safetensors" 7 1500 "--bf16 --extra-fraction 0.6" p2c p3c q1-probes q1-probes q1-probes q1-probes q1-probes
dagger_stage e3 "$WORK/e1/lewm.safetensors" 9 4000 "--bf16 --extra-fraction 0.5" p1 p2m p2c p3c p3m p4 p4b q1-probes q1-probes q1-probes
# Round 4: E3 with CEM 300 x 30 (episodes and probe plans) -> E5, the shipped LeWM (its moving average)
record r6 "$WORK/e3/lewm.safetensors" 32,33 both:3 "${CEM300[@]}"
dagger_stage e5 "$WORK/e3/lewm.safetensors" 11 5000 "--bf16 --extra-fraction 0.5 --ema 0.999" \
    p1 p2m p2c p3c p3m p4 p4b q1-probes q1-probes q1-probes r6 r6 r6-probes r6-probes
"$PY" "$HERE/ship_weights.py" --src "$WORK/e5/lewm.safetensors" --out "$OUT/lewm.safetensors" --max-file-mib 19 \
    --hilewm "$BIN" --data "$WORK/data-explore" --threads "$THREADS"
# The high level learns where it is used: on the shipped LeWM (E5, which already carries the
# exploration data's action statistics) and the exploration collection the bank and the goals'
# expert share (weights/pusht/README.md, section 6, "Retraining where it is used").
run_stage "$WORK/high-x" "$WORK/high-x/done" train_high.py \
    --lewm "$WORK/e5/lewm.safetensors" --data "$WORK/data-explore" --waypoints random_sorted \
    --steps "$HIGH_STEPS" --batch 128 --lr 3e-4 --warmup 0.02 --high-depth "$HIGH_DEPTH" --phases 0 \
    --eval-every 100 --eval-clips 512 --ckpt-every 25 --export-every 100 --device "$DEVICE" \
    --threads "$THREADS" --seed 0 --hilewm "$BIN"
grep -q '"event": "done"' "$WORK/high-x/log.jsonl" && touch "$WORK/high-x/done"
"$PY" "$HERE/ship_weights.py" --src "$WORK/high-x/hilewm.safetensors" --out "$OUT/hilewm.safetensors" \
    --low-level "$OUT/lewm.safetensors" --hilewm "$BIN" --data "$WORK/data-explore" --threads "$THREADS"
ls -l "$OUT"
