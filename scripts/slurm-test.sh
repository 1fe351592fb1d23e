#!/usr/bin/env bash
# `hilewm slurm` against a real Slurm: a single-node cluster on localhost (munge, slurmctld,
# slurmd, started here as root with their own key, config, ports and state under a temporary
# directory) runs a 4-shard sweep of a tiny random model. Mid-cell, one task is cancelled
# (scancel) and requeued, and another is requeued while it runs (what preemption does); both
# must abandon their cell in flight cleanly and resume from their results files. The merged
# report must then hold every cell of the grid exactly once, and no shard file a partial line.
# The run directory's name holds a blank, a `%` and a command substitution: sbatch must read
# the quoted #SBATCH --output / --chdir as one value each (the logs land in that directory),
# and nothing in a generated script may run as a command (no INJECTED file appears).
# Debian's slurmctld, slurmd, slurm-client and munge are installed when missing. The daemons
# this script started are stopped by process id on exit.
#
# Usage: scripts/slurm-test.sh [HILEWM_BINARY]   (default target/debug/hilewm; KEEP=1 keeps the
# temporary directory)
set -euo pipefail
cd "$(dirname "$0")/.."
HILEWM=$(realpath "${1:-${CARGO_TARGET_DIR:-target}/debug/hilewm}")
[ -x "$HILEWM" ] || { echo "slurm-test: no hilewm binary at $HILEWM (build it first: cargo build)" >&2; exit 1; }
if [ "$(id -u)" -ne 0 ]; then
  exec sudo -E bash "$0" "$HILEWM"
fi
t0=$(date +%s)
phase() { echo "slurm-test: [$(( $(date +%s) - t0 )) s] $*"; }
fail() { echo "slurm-test: FAILED: $*" >&2; exit 1; }

if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v sbatch >/dev/null || ! command -v munged >/dev/null; then
  phase "installing slurmctld slurmd slurm-client munge"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends slurmctld slurmd slurm-client munge >/dev/null
fi

W=$(mktemp -d "${TMPDIR:-/tmp}/hilewm-slurm-test.XXXXXX")
S=$W/slurm
chmod 711 "$W"
mkdir -p "$S/state" "$S/spool" "$S/munge"
chmod 711 "$S"
chmod 711 "$S/munge"
JOB=""
cleanup() {
  rc=$?
  if [ -n "$JOB" ] && squeue -h -j "$JOB" 2>/dev/null | grep -q .; then
    scancel "$JOB" 2>/dev/null || true
    for _ in $(seq 1 50); do squeue -h -j "$JOB" 2>/dev/null | grep -q . || break; sleep 0.2; done
  fi
  for f in "$S/slurmd.pid" "$S/slurmctld.pid" "$S/munge/munged.pid"; do
    [ -s "$f" ] || continue
    pid=$(cat "$f")
    kill "$pid" 2>/dev/null || continue
    for _ in $(seq 1 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
  done
  if [ "$rc" -ne 0 ]; then
    for f in "$S/slurmctld.log" "$S/slurmd.log" "${RUN:-$W/run}"/logs/*.log; do
      [ -f "$f" ] && { echo "--- $f (last 30 lines)"; tail -n 30 "$f"; }
    done
  fi
  [ "${KEEP:-0}" = 1 ] && echo "slurm-test: kept $W" || rm -rf "$W"
  exit "$rc"
}
trap cleanup EXIT

phase "starting munged, slurmctld, slurmd (state in $S)"
dd if=/dev/urandom of="$S/munge/munge.key" bs=1024 count=1 2>/dev/null
chmod 400 "$S/munge/munge.key"
munged --socket="$S/munge/munge.sock" --key-file="$S/munge/munge.key" --pid-file="$S/munge/munged.pid" \
  --log-file="$S/munge/munged.log" --seed-file="$S/munge/seed"
# CPUs=4 on any machine (config_overrides): the four shards run at once, one thread each.
# cred_expire also sets how long a requeued job waits before it may start again (default 120 s).
cat >"$S/slurm.conf" <<EOF
ClusterName=hilewmtest
SlurmctldHost=localhost(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$S/munge/munge.sock,cred_expire=10
SlurmctldPort=16817
SlurmdPort=16818
StateSaveLocation=$S/state
SlurmdSpoolDir=$S/spool
SlurmctldPidFile=$S/slurmctld.pid
SlurmdPidFile=$S/slurmd.pid
SlurmctldLogFile=$S/slurmctld.log
SlurmdLogFile=$S/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/builtin
JobCompType=jobcomp/none
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
MpiDefault=none
ReturnToService=2
SlurmdParameters=config_overrides
KillWait=30
MinJobAge=600
JobRequeue=1
NodeName=localhost NodeAddr=127.0.0.1 CPUs=4 RealMemory=2000 State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF=$S/slurm.conf
slurmctld -f "$SLURM_CONF"
slurmd -f "$SLURM_CONF" -N localhost
for _ in $(seq 1 100); do sinfo -h -o %T 2>/dev/null | grep -q idle && break; sleep 0.2; done
sinfo -h -o %T | grep -q idle || fail "the node did not come up idle: $(sinfo 2>&1)"
phase "cluster up: $(sinfo -h -o '%P %a %D %T')"

# A tiny model, a small dataset, and a grid of 8 cells (4 configurations x 2 seeds).
"$HILEWM" init-random --preset tiny --seed 3 --out "$W/tiny.safetensors" >/dev/null
"$HILEWM" collect --episodes 12 --seed 1 --out "$W/ds.safetensors" >/dev/null
small='["low.cem.samples=512", "low.cem.iterations=4", "low.cem.topk=8", "high.solver.samples=32", "high.solver.iterations=2", "high.solver.topk=4"]'
cat >"$W/grid.toml" <<EOF
name = "slurm-test"
seeds = [42, 123]
episodes = 4

[[cell]]
preset = "pusht-d25-flat-h5-r5"
variant = "flat"
set = ["low.cem.samples=512", "low.cem.iterations=4", "low.cem.topk=8", "low.receding=1"]

[[cell]]
presets = ["pusht-d25", "pusht-d25-staged"]
variant = "hilewm"
set = $small

[[cell]]
preset = "pusht-d50-staged"
variant = "hilewm-c"
set = $small
overrides = { high = { solver = { bank_size = 64 } } }
EOF
RUN=$W/'run 5 %x $(touch INJECTED)'
# The test hold of debug builds (src/eval/inflight.rs): every task stops at the first step of
# its second cell and writes shard-i.jsonl.held, so the requeue and the scancel below land
# mid-cell every time instead of racing a cell that may finish first. Touching
# shard-i.jsonl.release lets a task go on (and a requeued task then runs through).
export HILEWM_TEST_HOLD=1
out=$("$HILEWM" slurm "$W/grid.toml" --out "$RUN" --shards 4 --cpus 1 --requeue --submit -- \
  --weights "$W/tiny.safetensors" --flat-weights "$W/tiny.safetensors" --dataset "$W/ds.safetensors")
echo "$out"
JOB=$(echo "$out" | sed -n 's/^submitted job \([0-9]*\).*/\1/p')
[ -n "$JOB" ] || fail "no job id in the output of hilewm slurm"
phase "submitted array job $JOB"

lines() { if [ -f "$1" ]; then grep -c . "$1" || true; else echo 0; fi; }
state() { scontrol show job "${JOB}_$1" 2>/dev/null | grep -o 'JobState=[A-Z_]*' | head -n 1 | cut -d= -f2; }
# Prints a shard other than $1 that is held mid-cell by the test hold (one cell recorded, the
# next in flight), once there is one.
mid_cell_shard() {
  for _ in $(seq 1 1500); do
    for i in 0 1 2 3; do
      [ "$i" != "$1" ] && [ -s "$RUN/shard-$i.jsonl.held" ] && { echo "$i"; return 0; }
    done
    sleep 0.1
  done
  fail "no shard was held with a second cell in flight"
}
wait_state() {
  for _ in $(seq 1 600); do
    case " $2 " in *" $(state "$1") "*) return 0 ;; esac
    sleep 0.1
  done
  fail "task ${JOB}_$1 did not reach $2 (it is $(state "$1"))"
}

# Preemption: Slurm sends SIGTERM and requeues the task itself.
P=$(mid_cell_shard none)
scontrol requeue "${JOB}_$P"
phase "requeued running task ${JOB}_$P mid-cell: $(cat "$RUN/shard-$P.jsonl.held")"
# scancel: the task ends CANCELLED; then it is requeued by hand.
C=$(mid_cell_shard "$P")
inflight=$(cat "$RUN/shard-$C.jsonl.held")
scancel "${JOB}_$C"
wait_state "$C" CANCELLED
phase "cancelled task ${JOB}_$C mid-cell: $inflight"
[ ! -e "$RUN/shard-$C.jsonl.inflight" ] || fail "the cancelled task left its in-flight marker"
grep -q "SIGTERM: abandoned cell" "$RUN/logs/shard-$C.log" || fail "the cancelled task did not abandon its cell: $(cat "$RUN/logs/shard-$C.log")"
cp "$RUN/shard-$C.jsonl" "$W/shard-$C.before"
"$HILEWM" sweep-status "$RUN"
scontrol requeue "${JOB}_$C"
phase "requeued cancelled task ${JOB}_$C"
# Every task goes on from its hold (a requeued one may be held again after its first cell).
for i in 0 1 2 3; do touch "$RUN/shard-$i.jsonl.release"; done

for _ in $(seq 1 3000); do squeue -h -j "$JOB" 2>/dev/null | grep -q . || break; sleep 0.1; done
squeue -h -j "$JOB" | grep -q . && fail "the array job did not finish: $(squeue -j "$JOB")"
phase "array job finished"
scontrol -o show job "$JOB" | sed -E 's/.*ArrayTaskId=([0-9]+).*JobState=([A-Z_]+).*Restarts=([0-9]+).*ExitCode=([0-9:]+).*/  task \1: \2, restarts \3, exit code \4/'
bad=$(scontrol show job "$JOB" | grep -o 'JobState=[A-Z_]*' | grep -vc 'JobState=COMPLETED' || true)
[ "$bad" -eq 0 ] || fail "$bad array tasks did not end COMPLETED"
for s in "$P" "$C"; do
  grep -q "SIGTERM: abandoned cell" "$RUN/logs/shard-$s.log" || fail "shard $s: no cell was abandoned: $(cat "$RUN/logs/shard-$s.log")"
  grep -q "restart 1" "$RUN/logs/shard-$s.log" || fail "shard $s did not run again after its requeue"
done
cmp -s -n "$(stat -c %s "$W/shard-$C.before")" "$W/shard-$C.before" "$RUN/shard-$C.jsonl" || fail "shard $C's records before the cancel were changed"

status=$("$HILEWM" sweep-status "$RUN")
echo "$status"
echo "$status" | grep -Eq '^total +8 +8 +0 +0 ' || fail "sweep-status does not show 8 of 8 cells done"
echo "$status" | grep -q 'partial line' && fail "a results file ends in a partial line"
for f in "$RUN"/shard-*.jsonl; do
  dup=$(grep -o '"key":"[^"]*"' "$f" | sort | uniq -d)
  [ -z "$dup" ] || fail "$f repeats $dup"
done
"$HILEWM" report "$RUN"/*.jsonl --out-dir "$W/report" >/dev/null
keys=$(tail -n +2 "$W/report/cells.csv" | cut -d, -f1)
[ "$(echo "$keys" | wc -l)" -eq 8 ] || fail "the report has $(echo "$keys" | wc -l) cells, expected 8"
[ "$(echo "$keys" | sort -u | wc -l)" -eq 8 ] || fail "the report repeats a cell"
grep -q "appears in" "$W/report/report.md" && fail "the report found a cell in two files"
[ -z "$(find "$W" -name INJECTED; find "$PWD" / -maxdepth 1 -name INJECTED 2>/dev/null)" ] || fail "a generated script ran an injected command"
[ "$(ls "$RUN"/logs/shard-*.log | wc -l)" -eq 4 ] || fail "the logs are not in the quoted --output directory: $(ls -R "$W")"
phase "passed: 8 cells, each exactly once, after a scancel + requeue and a requeue of a running task"
