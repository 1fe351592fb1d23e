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
# The hierarchy's ceiling at d = 50 (CEM 100 x 10 screening budget, 20 episodes: the start states
# of the model's d = 50 rows in results/pusht/d50-s42.toml): flat h 5 / r 5, the oracle staged
# (h_h 2 stages of 25 steps toward the dataset's own states, then the goal; h_l 2, r_l 1), and
# the hierarchical low level alone (flat with h_l 2, r_l 1 and the same 2 d budget).
DIR=results/ceiling/hier
mkdir -p "$DIR"
EVAL_ARGS=--simulator
C100="--set low.cem.samples=100 --set low.cem.iterations=10 --set low.cem.topk=10"
EPISODES=20 run d50-flat-cem-100x10-e20 --preset pusht-d50 $C100
EPISODES=20 VARIANT=oracle run d50-oracle-staged-cem-100x10-e20 --preset pusht-d50-staged $C100
EPISODES=20 run d50-low-alone-h2-r1-cem-100x10-e20 --preset pusht-d50 --set low.horizon=2 --set low.receding=1 $C100
# The same oracle cell scored by the shipped LeWM's latent cost (its encoder's ceiling)
EVAL_ARGS="--simulator --latent-cost --weights weights/pusht/lewm.safetensors"
EPISODES=20 VARIANT=oracle run d50-oracle-staged-cem-100x10-e20-latent-cost --preset pusht-d50-staged $C100
# d = 25 on the 50 starts of the model's d = 25 rows (results/pusht/best-s42.jsonl; flat CEM 100 x
# 10 on them is cells/d25-cem-100x10): the oracle staged (2 stages of 13 steps) and the low level alone
EVAL_ARGS=--simulator
VARIANT=oracle run d25-oracle-staged-cem-100x10 --preset pusht-d25-staged $C100
run d25-low-alone-h2-r1-cem-100x10 --preset pusht-d25 --set low.horizon=2 --set low.receding=1 $C100
echo "== $(date -u +%H:%M:%S) all done"
