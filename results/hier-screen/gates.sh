#!/usr/bin/env bash
# The issue's gates at the screening budget (issue 32): the cells each gate compares, on the
# learned models and on PushT's simulator, the low level's CEM 100 x 10 (top 10) throughout.
#   oracle staged >= flat + 10 points at d = 50: 50 held-out episodes of seed 42 each (their own
#     50 starts: a cell's starts depend on its episode count, so these are not runs.sh's 20);
#   the best Hi-LeWM-C row >= flat at d = 50: Hi-LeWM-C staged (the screen's best) on those 50;
#   the best hierarchical row above flat at d = 75: flat and the oracle on the 20 starts of the
#     representation table (results/repr/, whose Hi-LeWM-C rows they sit beside);
#   Hi-LeWM-C above Hi-LeWM at d = 50: runs.sh's Hi-LeWM staged cell.
DIR=${DIR:-results/hier-screen}
. "$(dirname "$0")/../cell.sh"
C100="--set low.cem.samples=100 --set low.cem.iterations=10 --set low.cem.topk=10 --set retire_solved=true"
EPISODES=50 run d50-flat-cem-100x10-e50 --preset pusht-d50 $C100
EPISODES=50 VARIANT=oracle run d50-oracle-staged-cem-100x10-e50 --preset pusht-d50-staged $C100
EPISODES=20 run d75-flat-cem-100x10 --preset pusht-d75 $C100
EPISODES=20 VARIANT=oracle run d75-oracle-staged-cem-100x10 --preset pusht-d75-staged $C100
EVAL_ARGS=--simulator EPISODES=50 run d50-flat-cem-100x10-e50-simulator --preset pusht-d50 $C100
EVAL_ARGS=--simulator EPISODES=50 VARIANT=oracle run d50-oracle-staged-cem-100x10-e50-simulator --preset pusht-d50-staged $C100
EPISODES=50 VARIANT=hilewm-c run d50-hilewm-c-staged-cem-100x10-e50 --preset pusht-d50-staged $C100
EPISODES=20 VARIANT=hilewm run d50-hilewm-staged-new-cem-100x10 --preset pusht-d50-staged $C100
echo "== $(date -u +%H:%M:%S) all done"
