#!/usr/bin/env bash
# The oracle as the reference runs it (issue 32, item 4), at the screening budget first: the
# dataset's own states as staged waypoints, h_l in {2, 3, 5} (r_l 1), budgets d and 2 d, on the
# learned models and on PushT's simulator (its ceiling), d = 50, the 20 start states of runs.sh.
DIR=${DIR:-results/hier-screen}
. "$(dirname "$0")/../cell.sh"
C100="--set low.cem.samples=100 --set low.cem.iterations=10 --set low.cem.topk=10 --set retire_solved=true"
export EPISODES=20 VARIANT=oracle
for h in 2 3 5; do
  for b in 50 100; do
    [ "$h$b" = 2100 ] || run d50-oracle-staged-h$h-b$b-cem-100x10 --preset pusht-d50-staged --set low.horizon=$h --set budget=$b $C100
    EVAL_ARGS=--simulator run d50-oracle-staged-h$h-b$b-cem-100x10-simulator --preset pusht-d50-staged --set low.horizon=$h --set budget=$b $C100
  done
done
echo "== $(date -u +%H:%M:%S) all done"
