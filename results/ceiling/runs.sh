#!/usr/bin/env bash
# The ceiling runs: flat CEM / iCEM / MPPI on the simulator model, seed 42, 10 episodes per cell.
B=${HILEWM:-target/debug/hilewm}
OUT=${OUT:-results/ceiling/ceiling.jsonl}
E=10
run() { echo "== $(date -u +%H:%M:%S) $*" >> ${LOG:-/dev/stderr}; $B eval --simulator --variant flat --episodes $E --seeds 42 --out $OUT "$@" >> ${LOG:-/dev/stderr} 2>&1; }
run --preset pusht-d25
run --preset pusht-d25-icem
run --preset pusht-d25-mppi
# Smaller budgets at d = 25 for success per compute.
run --preset pusht-d25 --set low.cem.samples=100 --set low.cem.iterations=10 --set low.cem.topk=10
run --preset pusht-d25-icem --set low.icem.samples=100 --set low.icem.iterations=5 --set low.icem.topk=10
run --preset pusht-d25-mppi --set low.mppi.samples=100 --set low.mppi.iterations=5 --set low.mppi.topk=10
run --preset pusht-d25 --set low.cem.samples=40 --set low.cem.iterations=5 --set low.cem.topk=5
run --preset pusht-d25-icem --set low.icem.samples=40 --set low.icem.iterations=3 --set low.icem.topk=5
run --preset pusht-d25-mppi --set low.mppi.samples=40 --set low.mppi.iterations=3 --set low.mppi.topk=5
run --preset pusht-d50-icem
run --preset pusht-d50-mppi
run --preset pusht-d75-icem
run --preset pusht-d75-mppi
run --preset pusht-d50
run --preset pusht-d75
echo "== $(date -u +%H:%M:%S) all done" >> ${LOG:-/dev/stderr}
