#!/usr/bin/env bash
# Screening the hierarchy on the learned models (issue 32): d = 50, 20 held-out episodes of seed
# 42 (the start states of results/pusht/d50-s42.toml and of results/ceiling/hier/), low-level
# CEM 100 x 10 as in the ceiling cells, so each row sits beside its simulator row there.
# `new` is the high level retrained on the exploration collection (weights/pusht/README.md,
# section 6), `old` the one it replaced (git show 7fa0b52:weights/pusht/hilewm.safetensors, next
# to a copy of the shipped LeWM files, in $OLD_HIGH).
DIR=${DIR:-results/hier-screen}
OLD_HIGH=${OLD_HIGH:-/work/runs/old-high/hilewm.safetensors}
. "$(dirname "$0")/../cell.sh"
C100="--set low.cem.samples=100 --set low.cem.iterations=10 --set low.cem.topk=10 --set retire_solved=true"
export EPISODES=20
VARIANT=oracle run d50-oracle-staged-cem-100x10 --preset pusht-d50-staged $C100
VARIANT=hilewm-c run d50-hilewm-c-staged-new-cem-100x10 --preset pusht-d50-staged $C100
VARIANT=hilewm-c run d50-hilewm-c-staged-old-cem-100x10 --preset pusht-d50-staged --weights "$OLD_HIGH" $C100
run d50-flat-cem-100x10 --preset pusht-d50 $C100
VARIANT=hilewm-c run d50-hilewm-c-new-cem-100x10 --preset pusht-d50 $C100
VARIANT=hilewm run d50-hilewm-staged-new-cem-100x10 --preset pusht-d50-staged $C100
echo "== $(date -u +%H:%M:%S) all done"
