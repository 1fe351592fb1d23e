#!/usr/bin/env bash
# Success per model compute on the shipped LeWM, d = 25 and d = 50 (cheapest cells first).
DIR=${DIR:-results/solvers/cells}
EVAL_ARGS=
. "$(dirname "$0")/../cell.sh"
run d25-mppi-40x3 --preset pusht-d25-mppi --set low.mppi.samples=40 --set low.mppi.iterations=3 --set low.mppi.topk=5
run d25-icem-40x3 --preset pusht-d25-icem --set low.icem.samples=40 --set low.icem.iterations=3 --set low.icem.topk=5
run d25-cem-40x5 --preset pusht-d25 --set low.cem.samples=40 --set low.cem.iterations=5 --set low.cem.topk=5
run d25-mppi-100x5 --preset pusht-d25-mppi --set low.mppi.samples=100 --set low.mppi.iterations=5 --set low.mppi.topk=10
run d25-icem-100x5 --preset pusht-d25-icem --set low.icem.samples=100 --set low.icem.iterations=5 --set low.icem.topk=10
run d25-cem-100x10 --preset pusht-d25 --set low.cem.samples=100 --set low.cem.iterations=10 --set low.cem.topk=10
run d25-icem-300x10 --preset pusht-d25-icem
run d25-mppi-200x5 --preset pusht-d25-mppi --set low.mppi.samples=200 --set low.mppi.iterations=5 --set low.mppi.topk=20
M20="--set low.mppi.samples=20 --set low.mppi.iterations=3 --set low.mppi.topk=3"
M40="--set low.mppi.samples=40 --set low.mppi.iterations=3 --set low.mppi.topk=5"
M100="--set low.mppi.samples=100 --set low.mppi.iterations=5 --set low.mppi.topk=10"
run d50-cem-20x3 --preset pusht-d50 --set low.cem.samples=20 --set low.cem.iterations=3 --set low.cem.topk=3
run d50-mppi-20x3 --preset pusht-d50-mppi $M20
run d50-icem-40x3 --preset pusht-d50-icem --set low.icem.samples=40 --set low.icem.iterations=3 --set low.icem.topk=5
run d50-mppi-40x3 --preset pusht-d50-mppi $M40
run d50-cem-40x5 --preset pusht-d50 --set low.cem.samples=40 --set low.cem.iterations=5 --set low.cem.topk=5
run d50-icem-100x5 --preset pusht-d50-icem --set low.icem.samples=100 --set low.icem.iterations=5 --set low.icem.topk=10
run d50-mppi-100x5 --preset pusht-d50-mppi $M100
run d50-cem-100x5 --preset pusht-d50 --set low.cem.samples=100 --set low.cem.iterations=5 --set low.cem.topk=10
run d50-icem-300x10 --preset pusht-d50-icem
# the paper's budget, with retire_solved (an episode stops at its first success: same success rate, less work)
run d25-cem-300x30 --preset pusht-d25 --set retire_solved=true
echo "== $(date -u +%H:%M:%S) all done"
