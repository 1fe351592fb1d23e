#!/usr/bin/env bash
# Sourced by the runs.sh scripts: `run NAME ARGS...` runs one 50-episode eval cell (seed 42, one
# thread) into $DIR/NAME.jsonl, skipping a cell whose file already holds its result.
# $EVAL_ARGS: what every cell of the caller adds (e.g. --simulator); $VARIANT (default flat) and
# $EPISODES (default 50) its variant and episode count.
B=${HILEWM:-target/release/hilewm}
mkdir -p "$DIR"
run() {
  local name=$1; shift
  [ -s "$DIR/$name.jsonl" ] && grep -q '"records"' "$DIR/$name.jsonl" && { echo "== $name: done"; return; }
  echo "== $(date -u +%H:%M:%S) $name: $*"
  # shellcheck disable=SC2086
  RAYON_NUM_THREADS=1 $B eval $EVAL_ARGS --variant "${VARIANT:-flat}" --episodes "${EPISODES:-50}" --seeds 42 --threads 1 --out "$DIR/$name.jsonl" "$@" 2>&1 | tr '\r' '\n' | grep -E 'success|Error' | tail -2
}
