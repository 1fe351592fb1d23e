#!/usr/bin/env bash
# The whole PushT training in one call on a CUDA machine (the device tool lends one for ~15
# minutes of which one call may take 10): collect the frames with the carried hilewm binary,
# train LeWM for a wall-clock budget, train the high level on it, write the shipped f16 file
# with its checks, and leave what must come back under OUT (files of at most 15 MiB: the model
# is split into parts; reassemble with `cat hilewm.safetensors.part-* > hilewm.safetensors` and
# compare with the sha256 in summary.txt).
#
#   bash train/device_train.sh BIN OUT                      # on the device: BIN=target/release/hilewm OUT=$OUT
#   DEVICE=cpu EPISODES=30 CAL_STEPS=10 LEWM_S=20 HIGH_S=10 bash train/device_train.sh BIN /tmp/out  # smoke test
#
# Each budget is turned into a step count (so the cosine schedule ends inside it) from the
# seconds per step of a short calibration run of the same configuration.
set -euo pipefail
BIN=$(realpath "${1:?usage: device_train.sh HILEWM_BINARY OUT_DIR}")
OUT=${2:?usage: device_train.sh HILEWM_BINARY OUT_DIR}
DEVICE=${DEVICE:-cuda}
EPISODES=${EPISODES:-2200}     # the last 200 are held out, as in weights/pusht/README.md
HELDOUT=${HELDOUT:-200}
LEWM_S=${LEWM_S:-200}          # seconds of LeWM training steps
HIGH_S=${HIGH_S:-60}           # seconds of high-level training steps
CAL_STEPS=${CAL_STEPS:-40}
LR=${LR:-2e-4}
IMAGE=${IMAGE:-64}             # encoder: image size, patch, layers (width 192)
PATCH=${PATCH:-8}
ENC_LAYERS=${ENC_LAYERS:-4}
BATCH=${BATCH:-256}     # a small model leaves a GPU idle at 128; SIGReg sees more per batch
THREADS=${THREADS:-8}
WORK=${WORK:-/tmp/hilewm-train}
PY=${PYTHON:-python3}
HERE=$(cd "$(dirname "$0")" && pwd)
[ -x "$BIN" ] || { echo "device_train.sh: $BIN is not an executable hilewm binary" >&2; exit 2; }
[ "$HELDOUT" -lt "$EPISODES" ] || { echo "device_train.sh: HELDOUT=$HELDOUT must be below EPISODES=$EPISODES" >&2; exit 2; }
mkdir -p "$OUT" && rm -rf "$WORK" && mkdir -p "$WORK"
t0=$(date +%s)
stamp() { echo "[$(( $(date +%s) - t0 )) s] $*" | tee -a "$OUT/summary.txt"; }

# seconds per step of the last logged window of a run
s_per_step() { "$PY" -c 'import json,sys; print([r for r in map(json.loads, open(sys.argv[1])) if "s_per_step" in r][-1]["s_per_step"])' "$1"; }
steps_for() { "$PY" -c 'import sys; print(max(10, int(float(sys.argv[1]) / float(sys.argv[2]))))' "$1" "$2"; }

stamp "collect $EPISODES episodes at $IMAGE px"
"$BIN" collect --episodes "$EPISODES" --seed 1 --image-size "$IMAGE" --out "$WORK/data" | tee -a "$OUT/summary.txt"

# train SCRIPT NAME SECONDS EVALS ARGS...: a CAL_STEPS calibration run, then a run of as many
# steps as SECONDS allow at its pace, with EVALS held-out evaluations; its log goes to OUT.
train_for() {
    local script=$1 name=$2 seconds=$3 evals=$4 n
    shift 4
    stamp "$name calibration ($CAL_STEPS steps)"
    "$PY" "$HERE/$script" --run "$WORK/$name-cal" --steps 1000000 --max-steps-now "$CAL_STEPS" "$@" \
        --eval-every 1000000 --export-every 1000000 --ckpt-every 1000000 --bn-recal-batches 0 > "$WORK/$name-cal.log"
    n=$(steps_for "$seconds" "$(s_per_step "$WORK/$name-cal/log.jsonl")")
    stamp "$name: $n steps of batch $BATCH"
    mkdir -p "$WORK/$name"
    [ ! -f "$WORK/$name-cal/latents.pt" ] || cp "$WORK/$name-cal/latents.pt" "$WORK/$name/"  # encoded once
    "$PY" "$HERE/$script" --run "$WORK/$name" --steps "$n" "$@" --eval-every $(( (n + evals - 1) / evals )) \
        --export-every "$n" --ckpt-every 500 --hilewm "$BIN" > "$WORK/$name.log"
    cp "$WORK/$name/log.jsonl" "$OUT/$name-log.jsonl"
    grep '"eval"' "$WORK/$name/log.jsonl" | tail -1 | tee -a "$OUT/summary.txt"
}

train_for train_lewm.py lewm "$LEWM_S" 4 --data "$WORK/data" --heldout-episodes "$HELDOUT" --batch "$BATCH" \
    --lr "$LR" --warmup 0.02 --patch "$PATCH" --enc-layers "$ENC_LAYERS" --eval-clips 512 --device "$DEVICE" \
    --threads "$THREADS" --seed 0
train_for train_high.py high "$HIGH_S" 2 --lewm "$WORK/lewm/lewm.safetensors" --data "$WORK/data" \
    --heldout-episodes "$HELDOUT" --batch "$BATCH" --high-depth 3 --phases 0 2 --device "$DEVICE" \
    --threads "$THREADS" --seed 0

stamp "ship f16"
"$PY" "$HERE/ship_weights.py" --src "$WORK/high/hilewm.safetensors" --out "$WORK/hilewm.safetensors" \
    --hilewm "$BIN" --data "$WORK/data" --heldout-episodes "$HELDOUT" --threads "$THREADS" | tee "$OUT/ship.json"
split -b 15M -d "$WORK/hilewm.safetensors" "$OUT/hilewm.safetensors.part-"
stamp "sha256 $(sha256sum "$WORK/hilewm.safetensors" | cut -d' ' -f1)  hilewm.safetensors $(stat -c %s "$WORK/hilewm.safetensors") B"
stamp "done"
