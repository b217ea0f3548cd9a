#!/usr/bin/env bash
# The sharded main job on a real Slurm, exactly as docs/calibrate.md
# shows it (examples/slurm/*, which the doc quotes verbatim): a job array of
# `calibrate --shard K/8` and a dependent `report` merge, whose summary.csv, report.html
# and per-group FIT.json must equal the committed unsharded output in fits/ byte for byte.
#
# Self-installing (Debian's slurm-wlm and munge) and self-starting: munged, slurmctld and
# slurmd on localhost as one node, configured in a temporary directory, stopped at the
# end. Needs root (apt-get, daemons). Bounded: every wait has a timeout; the whole script
# takes about 20 s once the packages are installed.
#
# If Slurm cannot run (no root, no package, daemons that do not come up), the same job
# scripts run with the array indices set by hand (SLURM_ARRAY_TASK_ID=1..8), the merge
# after them, and the same comparison; the script says which of the two it did. Set
# PNEUHYD_SLURM=fallback to force the fallback.
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$(pwd)
say() { echo "slurm.sh: $*"; }

cargo build --release --quiet
export PATH="$repo/target/release:$PATH"

# The docs show the job scripts verbatim.
for f in examples/slurm/calibrate-array.sbatch examples/slurm/report.sbatch examples/slurm/submit.sh; do
    python3 - "$f" <<'EOF'
import sys
body = open(sys.argv[1]).read()
doc = open("docs/calibrate.md").read()
if body not in doc:
    sys.exit(f"docs/calibrate.md does not quote {sys.argv[1]} verbatim")
EOF
done

work=$(mktemp -d /tmp/pneuhyd-slurm.XXXXXX)
chmod 755 "$work"
cp -r datasets examples "$work/"
mkdir -p "$work/fits"
pids=()
started_munged=0
cleanup() {
    for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
    for p in "${pids[@]}"; do wait "$p" 2>/dev/null || true; done
    if [ "$started_munged" = 1 ] && [ -s /run/munge/munged.pid ]; then
        kill "$(cat /run/munge/munged.pid)" 2>/dev/null || true
    fi
    rm -rf "$work" || true
}
trap cleanup EXIT

start_slurm() {
    [ "${PNEUHYD_SLURM:-}" = fallback ] && { say "fallback forced"; return 1; }
    [ "$(id -u)" = 0 ] || { say "not root: cannot start the daemons"; return 1; }
    if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
        export DEBIAN_FRONTEND=noninteractive
        timeout 300 apt-get update -qq >/dev/null || return 1
        timeout 600 apt-get install -y -qq slurm-wlm munge >/dev/null || return 1
    fi
    local host cpus mem
    host=$(hostname -s)
    cpus=$(nproc)
    mem=$(awk '/MemTotal/ { print int($2 / 1024) - 512 }' /proc/meminfo)
    mkdir -p "$work/slurm/state" "$work/slurm/spool" /run/munge
    chown munge:munge /run/munge 2>/dev/null || true
    if [ ! -s /etc/munge/munge.key ]; then
        mungekey --create --keyfile=/etc/munge/munge.key 2>/dev/null ||
            dd if=/dev/urandom of=/etc/munge/munge.key bs=1 count=1024 status=none
        chown munge:munge /etc/munge/munge.key
        chmod 400 /etc/munge/munge.key
    fi
    if ! pgrep -x munged >/dev/null; then
        runuser -u munge -- /usr/sbin/munged || return 1
        started_munged=1
    fi
    export SLURM_CONF="$work/slurm/slurm.conf"
    cat >"$SLURM_CONF" <<EOF
ClusterName=pneuhyd-ci
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$work/slurm/state
SlurmdSpoolDir=$work/slurm/spool
SlurmctldPidFile=$work/slurm/slurmctld.pid
SlurmdPidFile=$work/slurm/slurmd.pid
SlurmctldLogFile=$work/slurm/slurmctld.log
SlurmdLogFile=$work/slurm/slurmd.log
SlurmctldPort=6817
SlurmdPort=6818
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
SchedulerType=sched/builtin
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
MpiDefault=none
NodeName=$host CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=ci Nodes=$host Default=YES MaxTime=30 State=UP
EOF
    slurmctld -D -f "$SLURM_CONF" >"$work/slurm/ctld.out" 2>&1 &
    pids+=($!)
    slurmd -D -f "$SLURM_CONF" >"$work/slurm/d.out" 2>&1 &
    pids+=($!)
    for _ in $(seq 60); do
        if sinfo -h -o '%t' 2>/dev/null | grep -qE '^(idle|mix|alloc)'; then
            say "one-node cluster up: $(sinfo -h -o '%N %c CPUs %t')"
            return 0
        fi
        sleep 1
    done
    say "the node did not come up; slurmctld log:"
    tail -5 "$work/slurm/slurmctld.log" 2>/dev/null || true
    tail -5 "$work/slurm/slurmd.log" 2>/dev/null || true
    return 1
}

cd "$work"
if start_slurm; then
    mode=slurm
    jobs=$(bash examples/slurm/submit.sh)
    merge=$(echo "$jobs" | tail -1)
    say "submitted: array and merge job $merge"
    for _ in $(seq 300); do
        state=$(sacct -n -X -j "$merge" -o State 2>/dev/null | head -1 | tr -d ' ' || true)
        # Without accounting storage, ask the controller.
        [ -n "$state" ] || state=$(scontrol show job "$merge" 2>/dev/null | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p')
        case "$state" in
        COMPLETED) break ;;
        FAILED | CANCELLED* | TIMEOUT | NODE_FAIL | OUT_OF_MEMORY | DEADLINE)
            say "merge job $state"; cat fits/slurm-*.log || true; exit 1 ;;
        esac
        if [ -n "$(squeue -h -j "$merge" -o '%r' 2>/dev/null | grep DependencyNeverSatisfied)" ]; then
            say "a shard failed, the merge can never run"; cat fits/slurm-*.log || true; exit 1
        fi
        sleep 1
    done
    [ "$state" = COMPLETED ] || { say "timed out waiting for the merge ($state)"; exit 1; }
    shards=$(ls -d fits/shard-* | wc -l)
    logs=$(ls fits/slurm-*.log | wc -l)
    say "array of $shards shards and the merge ran under Slurm ($logs job logs)"
else
    mode=fallback
    say "Slurm cannot run here: the same job scripts with the array indices set by hand"
    for k in $(seq 1 8); do
        SLURM_ARRAY_TASK_ID=$k SLURM_CPUS_PER_TASK=1 bash examples/slurm/calibrate-array.sbatch
    done
    bash examples/slurm/report.sbatch
fi

# The merged outputs are the unsharded run's bytes.
cmp fits/summary.csv "$repo/fits/summary.csv"
cmp fits/report.html "$repo/fits/report.html"
n=0
for f in "$repo"/fits/groups/*/FIT.json; do
    g=$(basename "$(dirname "$f")")
    cmp fits/shard-*/groups/"$g"/FIT.json "$f"
    n=$((n + 1))
done
say "$mode: merged summary.csv and report.html and $n FIT.json equal the unsharded fits/ byte for byte"

# The population step after the sharded batch, on one machine (docs/fleet.md, "Shards"):
# from the shards' FIT.json it gives the population of the unsharded fits/ (every field
# but each rig's FIT.json path).
shard_dirs=$(ls -d fits/shard-* | paste -sd, -)
pneuhyd calibrate --population-from "$shard_dirs" --out fits/population-shards
pneuhyd calibrate --population-from "$repo/fits" --out fits/population-one
python3 - fits/population-shards/population.json fits/population-one/population.json <<'PY'
import json, sys
a, b = (json.load(open(p)) for p in sys.argv[1:3])
for p in (a, b):
    for r in p["rigs"].values():
        r.pop("source")
if a != b:
    sys.exit("slurm.sh: the shards' population differs from the unsharded one")
PY
say "$mode: the population of the $n shards' FIT.json equals the unsharded one"
