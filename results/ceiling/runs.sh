#!/usr/bin/env bash
# Ceiling cells on the shipped held-out trajectories (PushT's simulator as the world model).
DIR=${DIR:-results/ceiling/cells}
EVAL_ARGS=--simulator
. "$(dirname "$0")/../cell.sh"
M100="--set low.mppi.samples=100 --set low.mppi.iterations=5 --set low.mppi.topk=10"
run d25-mppi-100x5 --preset pusht-d25-mppi $M100
run d25-mppi-40x3 --preset pusht-d25-mppi --set low.mppi.samples=40 --set low.mppi.iterations=3 --set low.mppi.topk=5
run d25-icem-40x3 --preset pusht-d25-icem --set low.icem.samples=40 --set low.icem.iterations=3 --set low.icem.topk=5
run d25-cem-40x5 --preset pusht-d25 --set low.cem.samples=40 --set low.cem.iterations=5 --set low.cem.topk=5
run d50-mppi-100x5 --preset pusht-d50-mppi $M100
run d75-mppi-100x5 --preset pusht-d75-mppi $M100
run d25-icem-100x5 --preset pusht-d25-icem --set low.icem.samples=100 --set low.icem.iterations=5 --set low.icem.topk=10
run d25-cem-100x10 --preset pusht-d25 --set low.cem.samples=100 --set low.cem.iterations=10 --set low.cem.topk=10
run d50-icem-300x10 --preset pusht-d50-icem
run d75-icem-100x5 --preset pusht-d75-icem --set low.icem.samples=100 --set low.icem.iterations=5 --set low.icem.topk=10
run d50-cem-100x10 --preset pusht-d50 --set low.cem.samples=100 --set low.cem.iterations=10 --set low.cem.topk=10
run d75-cem-100x10 --preset pusht-d75 --set low.cem.samples=100 --set low.cem.iterations=10 --set low.cem.topk=10
# the paper's budget, with retire_solved (same success rate, less work)
run d25-cem-300x30 --preset pusht-d25 --set retire_solved=true
# The shipped LeWM's latent cost on the simulator's dynamics: its encoder's ceiling
DIR=results/ceiling/latent-cost
mkdir -p "$DIR"
EVAL_ARGS="--simulator --latent-cost --weights weights/pusht/lewm.safetensors"
run d25-mppi-100x5 --preset pusht-d25-mppi $M100
run d25-cem-300x30 --preset pusht-d25 --set retire_solved=true
echo "== $(date -u +%H:%M:%S) all done"
