#!/usr/bin/env bash
# The representation table (issue 38, item 5): each high level of train/repr_recipe.sh at d = 50
# and d = 75, 20 held-out episodes of seed 42 (the start states of results/hier-screen/ and of
# the simulator rows in results/ceiling/hier/, so the planner's ceiling sits beside each row),
# staged execution, low-level CEM 100 x 10 as in the hierarchy screen. Each variant runs its
# natural high-level planner on its own bank: the continuous ones empirical-macro CEM
# (Hi-LeWM-C, the best hierarchical row of the screen), the VQ ones the discrete solver over the
# bank's code sequences. The reference is the shipped high level; its d = 50 cell is the
# hierarchy screen's (the same command, hence the same cell key: the file here links to it).
# Every cell writes results/repr/NAME.jsonl, which `hilewm report --representation` reads (the
# command is in results/repr/README.md); the last block adds the simulator's ceiling cells at
# d = 75 to results/ceiling/hier/, beside the d = 50 ones.
# usage: bash results/repr/runs.sh [VARIANT ...]; REPR_WORK: train/repr_recipe.sh's WORK_DIR.
DIR=${DIR:-results/repr}
REPR_WORK=${REPR_WORK:-/work/runs}
. "$(dirname "$0")/../cell.sh"
# The report tells a variant by what its results header records of the high level, which a
# binary without `report --representation` does not write.
$B report --help 2>/dev/null | grep -q -- --representation || { echo "== $B predates report --representation: rebuild it (its results headers would not name the high level)"; exit 1; }
C100="--set low.cem.samples=100 --set low.cem.iterations=10 --set low.cem.topk=10 --set retire_solved=true"
DISCRETE="--set high.solver.kind=discrete --set high.solver.source=bank --set high.solver.samples=300 --set high.solver.iterations=10 --set high.solver.topk=30"
export EPISODES=20
# The continuous rows' high-level CEM per stage (pusht-d50-staged / pusht-d75-staged).
declare -A MATCHED=([50]="--set high.solver.samples=1500 --set high.solver.iterations=40" [75]="--set high.solver.samples=1200 --set high.solver.iterations=60")
VARIANTS=("$@")
[ ${#VARIANTS[@]} -gt 0 ] || VARIANTS=(reference vq128 stride vq16 stride-d8)
for v in "${VARIANTS[@]}"; do
  w=$REPR_WORK/repr-$v/ship/hilewm.safetensors
  [ "$v" = reference ] && w=weights/pusht/hilewm.safetensors
  [ -f "$w" ] || { echo "== $v: no $w (train it with train/repr_recipe.sh)"; continue; }
  for d in 50 75; do
    case $v in
      vq*) VARIANT=hilewm run d$d-$v-staged-discrete-bank --preset pusht-d$d-staged --weights "$w" $DISCRETE $C100 ;;
      *) VARIANT=hilewm-c run d$d-$v-staged-empirical --preset pusht-d$d-staged --weights "$w" $C100 ;;
    esac
  done
  # VQ ones online too (the high level replans every 5 steps; its discrete solver is cheap), the
  # paper's VQ advantage being at d = 75.
  case $v in vq*) for d in 75 50; do
    VARIANT=hilewm run d$d-$v-online-discrete-bank --preset pusht-d$d --weights "$w" $DISCRETE $C100
  done ;; esac
  # vq128's cells again at the continuous variants' high-level budget and bank (the preset's
  # samples x iterations, 65,536 bank chunks), to tell its predictor's share from the budget's.
  case $v in vq128) for d in 50 75; do
    VARIANT=hilewm run d$d-$v-staged-discrete-bank-matched --preset pusht-d$d-staged --weights "$w" $DISCRETE \
      ${MATCHED[$d]} --set high.solver.bank_size=65536 $C100
  done ;; esac
done
# The planner's ceiling at d = 75 on the same 20 starts, as results/ceiling/runs.sh has it at
# d = 50: the oracle of the staged schedule on the simulator, the same scored by the LeWM's
# latent cost, and the hierarchical low level alone (flat h_l 2, r_l 1, the same 2 d budget);
# retire_solved as in the rows above (it leaves every success as it is and saves the rest).
DIR=results/ceiling/hier
EVAL_ARGS=--simulator
VARIANT=oracle run d75-oracle-staged-cem-100x10-e20 --preset pusht-d75-staged $C100
run d75-low-alone-h2-r1-cem-100x10-e20 --preset pusht-d75 --set low.horizon=2 --set low.receding=1 $C100
EVAL_ARGS="--simulator --latent-cost --weights weights/pusht/lewm.safetensors"
VARIANT=oracle run d75-oracle-staged-cem-100x10-e20-latent-cost --preset pusht-d75-staged $C100
echo "== $(date -u +%H:%M:%S) all done"
