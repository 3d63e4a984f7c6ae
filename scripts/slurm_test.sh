#!/usr/bin/env bash
# A real test on a real Slurm: installs Debian's slurm-wlm and munge (if missing), starts a
# single-node cluster on localhost (munged, slurmctld, slurmd; 2 CPUs; private configuration and
# state under $SLABTRACK_SLURM_STATE, default /var/tmp/slabtrack-slurm, ports 16817/16818), then:
#   1. `slabtrack slurm studies/smoke.json --shards 3` writes the array script; sbatch runs it
#      (3 tasks, 1 CPU each, so two run at once and the third waits);
#   2. `slabtrack status` must say complete; one shard's files are then deleted (a lost shard),
#      `status` must exit 3 and print the sbatch command for that shard, which is run as printed;
#   3. `slabtrack merge`, and a single-machine `slabtrack run` of the same study elsewhere;
#   4. scripts/check_parquet.py checks the merged table (6 rows, types, units) and that every
#      column except wall_time_s equals the single-machine table bit for bit (same schema and
#      field metadata; floats compared as bit patterns).
# Needs root (apt-get, daemons) on Debian 12. Idempotent: stops daemons it left running before,
# starts from a clean state, and stops its daemons on exit. About 15 s once the packages are
# installed, 30 s with the install (docs/guide/cluster.md, "The real-Slurm test").
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$(pwd)
t0=$(date +%s)
state=${SLABTRACK_SLURM_STATE:-/var/tmp/slabtrack-slurm}
ctld_port=${SLABTRACK_SLURM_PORT:-16817}
slurmd_port=$((ctld_port + 1))
say() { echo "== slurm_test [$(($(date +%s) - t0)) s] $*"; }

if [ "$(id -u)" -ne 0 ]; then
  echo "slurm_test: needs root (installs packages and starts the Slurm and munge daemons)" >&2
  exit 2
fi

if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v munged >/dev/null \
  || ! command -v sbatch >/dev/null; then
  say "installing slurm-wlm and munge"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends slurm-wlm munge >/dev/null
fi

# Stop the daemons this script started (now, or in a previous run that was killed), by the pids
# in their pid files (only if that pid still is the daemon): SIGTERM to all, then SIGKILL to any
# still running after 10 s.
stop_daemons() {
  local pids=() name pidfile pid
  for name in slurmd slurmctld munged; do
    pidfile="$state/$name.pid"
    [ "$name" = munged ] && pidfile="$state/munge/munged.pid"
    if [ -s "$pidfile" ]; then
      pid=$(cat "$pidfile")
      if [ "$(cat "/proc/$pid/comm" 2>/dev/null)" = "$name" ] && kill "$pid" 2>/dev/null; then
        pids+=("$pid")
      fi
      rm -f "$pidfile"
    fi
  done
  for _ in $(seq 100); do
    local alive=0
    for pid in "${pids[@]}"; do kill -0 "$pid" 2>/dev/null && alive=1; done
    [ "$alive" = 0 ] && return 0
    sleep 0.1
  done
  for pid in "${pids[@]}"; do kill -9 "$pid" 2>/dev/null || true; done
}
stop_daemons
rm -rf "$state"
mkdir -p "$state"/ctld "$state"/spool "$state"/munge "$state"/work
chmod 0755 "$state"

show_logs() {
  echo "---- slurmctld.log (tail)"; tail -n 30 "$state/slurmctld.log" 2>/dev/null || true
  echo "---- slurmd.log (tail)"; tail -n 30 "$state/slurmd.log" 2>/dev/null || true
  for f in "$state"/work/sharded/slurm/logs/*.out; do
    [ -e "$f" ] && { echo "---- $f"; cat "$f"; }
  done
}
on_exit() {
  status=$?
  if [ "$status" -ne 0 ]; then
    echo "slurm_test: FAILED (exit $status) after $(($(date +%s) - t0)) s"
    show_logs
  fi
  if [ -n "${SLURM_CONF:-}" ]; then
    scancel --quiet --name=slabtrack-smoke 2>/dev/null || true
  fi
  stop_daemons
  exit "$status"
}
trap on_exit EXIT

say "starting munged (private key and socket in $state/munge)"
head -c 1024 /dev/urandom >"$state/munge/munge.key"
chown -R munge:munge "$state/munge"
chmod 0711 "$state/munge"
chmod 0400 "$state/munge/munge.key"
runuser -u munge -- munged \
  --socket="$state/munge/munge.socket" --key-file="$state/munge/munge.key" \
  --pid-file="$state/munge/munged.pid" --log-file="$state/munge/munged.log" \
  --seed-file="$state/munge/munged.seed"
for _ in $(seq 50); do [ -S "$state/munge/munge.socket" ] && break; sleep 0.1; done
munge --socket="$state/munge/munge.socket" -n | unmunge --socket="$state/munge/munge.socket" >/dev/null

say "writing slurm.conf (1 node, 2 CPUs, no cgroups, no accounting)"
mem_mb=2048
cat >"$state/slurm.conf" <<EOF
ClusterName=slabtrack-test
SlurmctldHost=localhost
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$state/munge/munge.socket
CredType=cred/munge
StateSaveLocation=$state/ctld
SlurmdSpoolDir=$state/spool
SlurmctldPidFile=$state/slurmctld.pid
SlurmdPidFile=$state/slurmd.pid
SlurmctldLogFile=$state/slurmctld.log
SlurmdLogFile=$state/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
ReturnToService=2
MinJobAge=600
NodeName=localhost NodeAddr=127.0.0.1 CPUs=2 RealMemory=$mem_mb State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF="$state/slurm.conf"

say "starting slurmctld and slurmd"
slurmctld -c -f "$SLURM_CONF"
slurmd -N localhost -f "$SLURM_CONF"
idle=""
for _ in $(seq 120); do
  idle=$(sinfo -h -N -o '%t' 2>/dev/null || true)
  [ "$idle" = idle ] && break
  sleep 0.5
done
if [ "$idle" != idle ]; then
  echo "slurm_test: the node did not become idle (sinfo: '${idle}')"
  sinfo -N -l || true
  exit 1
fi
sinfo -N -o '%N %t %c %m'

say "building slabtrack (release)"
cargo build --release --quiet
bin="$repo/target/release/slabtrack"
work="$state/work"

wait_job() { # JOBID: wait until squeue no longer lists it, then check every task completed
  local job=$1 deadline=$(($(date +%s) + 600))
  while [ -n "$(squeue -h -j "$job" -o %i 2>/dev/null)" ]; do
    if [ "$(date +%s)" -gt "$deadline" ]; then
      echo "slurm_test: job $job still queued or running after 600 s"
      squeue -j "$job" || true
      return 1
    fi
    sleep 1
  done
  local states
  states=$(scontrol -o show job "$job" | grep -o 'JobState=[A-Z]*' | sort | uniq -c)
  echo "job $job: $(echo "$states" | tr -s ' \n' ' ')"
  if echo "$states" | grep -qv 'JobState=COMPLETED'; then
    echo "slurm_test: not every task of job $job completed"
    scontrol show job "$job" || true
    return 1
  fi
}

say "generating and submitting the array script"
"$bin" slurm studies/smoke.json --out "$work/sharded" --shards 3 --cpus-per-task 1 \
  --time 00:10:00 --mem 500M
script="$work/sharded/slurm/smoke.sbatch"
job=$(sbatch --parsable "$script")
job=${job%%;*}
say "job $job submitted; waiting"
wait_job "$job"
logs=$(ls "$work"/sharded/slurm/logs/"${job}"_*.out | wc -l)
[ "$logs" -eq 3 ] || { echo "slurm_test: $logs task logs, expected 3"; exit 1; }
for k in 0 1 2; do
  grep -q "shard $k/3: 2 runs" "$work/sharded/slurm/logs/${job}_$k.out" \
    || { echo "slurm_test: task $k did not run shard $k/3"; exit 1; }
done
"$bin" status "$work/sharded"

say "losing shard 2, then rerunning it as status says"
rm -r "$work/sharded/shards/2-of-3"
set +e
out=$("$bin" status "$work/sharded")
code=$?
set -e
echo "$out"
[ "$code" -eq 3 ] || { echo "slurm_test: status exited $code with a missing shard, expected 3"; exit 1; }
rerun=$(echo "$out" | grep -o "sbatch --array=2 $script" || true)
[ -n "$rerun" ] || { echo "slurm_test: status did not print 'sbatch --array=2 $script'"; exit 1; }
job2=$(${rerun/sbatch/sbatch --parsable})
job2=${job2%%;*}
wait_job "$job2"
"$bin" status "$work/sharded"

say "merging, and a single-machine run for comparison"
"$bin" merge "$work/sharded"
"$bin" run studies/smoke.json --out "$work/single" -j 2
python3 scripts/check_parquet.py "$work/sharded" --runs 6 --same-as "$work/single"
[ ! -e "$work/sharded/shards" ] || { echo "slurm_test: shard files left after merge"; exit 1; }

say "ok: 3-task array on a real Slurm, lost shard rerun, merged table equal to a single run"
