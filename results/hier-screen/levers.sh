#!/usr/bin/env bash
# The levers tried on the gates that gates.sh leaves failing (issue 32), at the same screening
# budget (low-level CEM 100 x 10, top 10) and on the same held-out starts of seed 42:
#   the stride high level of train/repr_recipe.sh (its best variant) on the d = 50 gate starts,
#     Hi-LeWM-C and Hi-LeWM staged;
#   online execution (h_h 1, the high level replanned every 5 steps) at a screening high-level
#     budget (300 x 10), both high levels, and Hi-LeWM online beside them;
#   the LeWM after a DAgger round recorded from hierarchical episodes (train/dagger_hier.sh):
#     the oracle and flat at d = 50, flat d = 25 at the paper's CEM 300 x 30 (its gate).
# usage: bash results/hier-screen/levers.sh; REPR_WORK: train/repr_recipe.sh's WORK_DIR,
# DAGGER_WORK: train/dagger_hier.sh's.
DIR=${DIR:-results/hier-screen}
REPR_WORK=${REPR_WORK:-/work/runs}
DAGGER_WORK=${DAGGER_WORK:-/work/runs/dagger-h}
. "$(dirname "$0")/../cell.sh"
C100="--set low.cem.samples=100 --set low.cem.iterations=10 --set low.cem.topk=10 --set retire_solved=true"
H300="--set high.solver.samples=300 --set high.solver.iterations=10"
STRIDE=$REPR_WORK/repr-stride/ship/hilewm.safetensors
if [ -f "$STRIDE" ]; then
  EPISODES=50 VARIANT=hilewm-c run d50-hilewm-c-staged-stride-cem-100x10-e50 --preset pusht-d50-staged --weights "$STRIDE" $C100
  EPISODES=20 VARIANT=hilewm run d50-hilewm-staged-stride-cem-100x10 --preset pusht-d50-staged --weights "$STRIDE" $C100
  EPISODES=20 VARIANT=hilewm-c run d50-hilewm-c-online-h300x10-stride-cem-100x10 --preset pusht-d50 --weights "$STRIDE" $H300 $C100
else
  echo "== no $STRIDE (train it with train/repr_recipe.sh BIN $REPR_WORK stride)"
fi
EPISODES=20 VARIANT=hilewm-c run d50-hilewm-c-online-h300x10-cem-100x10 --preset pusht-d50 $H300 $C100
EPISODES=20 VARIANT=hilewm run d50-hilewm-online-h300x10-cem-100x10 --preset pusht-d50 $H300 $C100
F1=$DAGGER_WORK/f1/lewm.safetensors
if [ -f "$F1" ]; then
  DIR=$DIR/dagger-h1
  EPISODES=50 VARIANT=oracle run d50-oracle-staged-cem-100x10-e50 --preset pusht-d50-staged --weights "$F1" $C100
  EPISODES=50 run d50-flat-cem-100x10-e50 --preset pusht-d50 --weights "$F1" $C100
  EPISODES=50 run d25-flat-cem-300x30-e50 --preset pusht-d25 --weights "$F1" --set retire_solved=true
else
  echo "== no $F1 (train it with train/dagger_hier.sh)"
fi
echo "== $(date -u +%H:%M:%S) all done"
