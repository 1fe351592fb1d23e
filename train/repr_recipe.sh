#!/usr/bin/env bash
# The paper's representation sweep on PushT (its appendix): four high levels beside the shipped
# reference (random sorted waypoints, d_l 32, weights/pusht/hilewm.safetensors), each trained
# exactly as the shipped one (train/pusht_recipe.sh's high stage: the same frozen LeWM, the
# exploration collection, batch 128, lr 3e-4, the same 2,000-step cosine schedule, seed 0) and
# changed only in what `train_high.py --variant` sets:
#   stride     waypoints every 5 steps (N = 4), d_l 32
#   stride-d8  the same with d_l 8
#   vq16, vq128  random sorted waypoints, g's latent replaced by the nearest of 16 / 128 codes
#              (codebook started on data latents, see train_high.py --vq-init)
# Stopping rule: the schedule's end (step 2,000), where the reference's held-out next-waypoint
# error had stopped falling (0.2593 at step 1,700, 0.2573 at 2,000). Each run resumes from its
# checkpoint and is skipped once done; the f16 file each writes (WORK/repr-V/ship/hilewm.safetensors,
# completed by the LeWM) is what `hilewm eval --weights` takes.
# usage: repr_recipe.sh HILEWM_BINARY WORK_DIR [VARIANT ...]   (default: all four)
# env: LEWM (default WORK/e5/lewm.safetensors), DATA (default WORK/data-explore), SHIP_DIR
# (the folder of the shipped low level the f16 files name, default weights/pusht), THREADS.
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
BIN=$(realpath "${1:?usage: repr_recipe.sh HILEWM_BINARY WORK_DIR [VARIANT ...]}")
WORK=${2:?usage: repr_recipe.sh HILEWM_BINARY WORK_DIR [VARIANT ...]}
shift 2
VARIANTS=("$@")
[ ${#VARIANTS[@]} -gt 0 ] || VARIANTS=(vq128 stride vq16 stride-d8)
LEWM=${LEWM:-$WORK/e5/lewm.safetensors}
DATA=${DATA:-$WORK/data-explore}
SHIP_DIR=${SHIP_DIR:-$HERE/../weights/pusht}
THREADS=${THREADS:-2}
PY=${PY:-python3}
for v in "${VARIANTS[@]}"; do
    dir=$WORK/repr-$v
    if [ -f "$dir/done" ]; then echo "== $v: done"; continue; fi
    mkdir -p "$dir"
    # The frozen LeWM's latents are the same for every variant: reuse a cache made for this LeWM.
    for src in "$WORK"/high-x/latents.pt "$WORK"/repr-*/latents.pt; do
        [ -f "$dir/latents.pt" ] || [ ! -f "$src" ] || ln -f "$src" "$dir/latents.pt"
    done
    if [ -f "$dir/ckpt.pt" ]; then
        echo "== $v: resuming $dir"
        "$PY" "$HERE/train_high.py" --run "$dir" --resume --threads "$THREADS"
    else
        echo "== $v: $dir"
        "$PY" "$HERE/train_high.py" --run "$dir" --variant "$v" --lewm "$LEWM" --data "$DATA" \
            --steps 2000 --batch 128 --lr 3e-4 --warmup 0.02 --high-depth 3 --phases 0 \
            --eval-every 100 --eval-clips 512 --ckpt-every 25 --export-every 100 --device cpu \
            --threads "$THREADS" --seed 0 --hilewm "$BIN"
    fi
    grep -q '"event": "done"' "$dir/log.jsonl" || { echo "== $v: not finished"; exit 1; }
    mkdir -p "$dir/ship"
    cp -f "$SHIP_DIR"/lewm.safetensors "$SHIP_DIR"/lewm.shard-*.safetensors "$dir/ship/"
    "$PY" "$HERE/ship_weights.py" --src "$dir/hilewm.safetensors" --out "$dir/ship/hilewm.safetensors" \
        --low-level "$dir/ship/lewm.safetensors" --hilewm "$BIN" --data "$DATA" --threads "$THREADS"
    touch "$dir/done"
done
