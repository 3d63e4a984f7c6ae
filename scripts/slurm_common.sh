# Set-up shared by the real-Slurm tests — scripts/slurm_test.sh (one node) and
# scripts/slurm_two_nodes.sh (two nodes, one killed mid-array). Sourced by them, not run.
# Before sourcing, the test sets `test_name` (its messages), `state` (its private directory of
# configuration, keys, sockets, logs and results) and `ctld_port` (slurmctld's port; slurmd's is
# the next one). It provides messages, the package install, munged, slurm.conf, the daemons'
# start and stop by their pid files, waits for nodes and jobs, and the logs shown on failure.
# Needs root on Debian 12.

cd "$(dirname "${BASH_SOURCE[0]}")/.."
repo=$(pwd)
t0=$(date +%s)
slurmd_port=$((ctld_port + 1))
bin="$repo/target/release/slabtrack"
work="$state/work"

say() { echo "== $test_name [$(($(date +%s) - t0)) s] $*"; }
fail() {
  echo "$test_name: $*"
  exit 1
}

if [ "$(id -u)" -ne 0 ]; then
  echo "$test_name: needs root (installs packages and starts the Slurm and munge daemons)" >&2
  exit 2
fi

# Installs Debian's slurm-wlm and munge unless their commands are there.
install_packages() {
  if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null \
    || ! command -v munged >/dev/null || ! command -v sbatch >/dev/null; then
    say "installing slurm-wlm and munge"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends slurm-wlm munge >/dev/null
  fi
}

# Stops the daemons this test started (now, or in an earlier run that was killed), by the pids in
# their pid files under $state (only if that pid still is the daemon named by the file): SIGTERM
# to all, then SIGKILL to any still running after 10 s.
stop_daemons() {
  local pids=() pidfile pid name
  for pidfile in "$state"/slurmd-*.pid "$state"/slurmctld.pid "$state"/munge/munged.pid; do
    [ -s "$pidfile" ] || continue
    name=$(basename "$pidfile" .pid)
    name=${name%%-*}
    pid=$(cat "$pidfile")
    if [ "$(cat "/proc/$pid/comm" 2>/dev/null)" = "$name" ] && kill "$pid" 2>/dev/null; then
      pids+=("$pid")
    fi
    rm -f "$pidfile"
  done
  for _ in $(seq 100); do
    local alive=0
    for pid in "${pids[@]}"; do kill -0 "$pid" 2>/dev/null && alive=1; done
    [ "$alive" = 0 ] && return 0
    sleep 0.1
  done
  for pid in "${pids[@]}"; do kill -9 "$pid" 2>/dev/null || true; done
}

# A clean $state: what an earlier run left is stopped and removed.
fresh_state() {
  stop_daemons
  rm -rf "$state"
  mkdir -p "$state"/ctld "$state"/spool "$state"/munge "$work"
  chmod 0755 "$state"
}

# Starts munged with a fresh private key and its socket in $state/munge, and checks it answers.
start_munge() {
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
}

# Writes $state/slurm.conf and exports SLURM_CONF: SlurmctldHost=$1, no cgroups
# (proctrack/linuxproc, task/none), no accounting, per-node pid, log and spool files
# ($state/slurmd-<node>.*), then the test's own lines (nodes, partition, timeouts) from stdin.
write_conf() {
  {
    cat <<EOF
ClusterName=slabtrack-test
SlurmctldHost=$1
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$state/munge/munge.socket
CredType=cred/munge
StateSaveLocation=$state/ctld
SlurmdSpoolDir=$state/spool/%n
SlurmctldPidFile=$state/slurmctld.pid
SlurmdPidFile=$state/slurmd-%n.pid
SlurmctldLogFile=$state/slurmctld.log
SlurmdLogFile=$state/slurmd-%n.log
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
EOF
    cat
  } >"$state/slurm.conf"
  export SLURM_CONF="$state/slurm.conf"
}

start_slurmctld() {
  slurmctld -c -f "$SLURM_CONF"
}

# Waits (60 s at most) until sinfo lists N nodes, all idle.
wait_idle() {
  local want=$1 states=""
  for _ in $(seq 120); do
    states=$(sinfo -h -N -o '%t' 2>/dev/null | sort | uniq -c | tr -s ' \n' ' ' || true)
    [ "$states" = " $want idle " ] && break
    sleep 0.5
  done
  if [ "$states" != " $want idle " ]; then
    sinfo -N -l || true
    fail "the $want node(s) did not become idle (sinfo: '${states}')"
  fi
  sinfo -N -o '%N %t %c %m'
}

build_slabtrack() {
  say "building slabtrack (release)"
  cargo build --release --quiet
}

# The states of JOB's tasks, counted (`3 JobState=COMPLETED`).
job_states() {
  scontrol -o show job "$1" | grep -o 'JobState=[A-Z_]*' | sort | uniq -c | tr -s ' \n' ' '
}

# Waits until squeue no longer lists JOB (600 s at most), then checks every task completed.
wait_job() {
  local job=$1 deadline=$(($(date +%s) + 600))
  while [ -n "$(squeue -h -j "$job" -o %i 2>/dev/null)" ]; do
    if [ "$(date +%s)" -gt "$deadline" ]; then
      squeue -j "$job" || true
      fail "job $job still queued or running after 600 s"
    fi
    sleep 1
  done
  local states
  states=$(job_states "$job")
  echo "job $job:$states"
  if scontrol -o show job "$job" | grep -o 'JobState=[A-Z_]*' | grep -qv 'JobState=COMPLETED'; then
    scontrol show job "$job" || true
    fail "not every task of job $job completed"
  fi
}

# The daemons' logs and the task logs, shown when a test fails.
show_logs() {
  local f
  echo "---- slurmctld.log (tail)"
  tail -n 30 "$state/slurmctld.log" 2>/dev/null || true
  for f in "$state"/slurmd-*.log; do
    if [ -e "$f" ]; then echo "---- $(basename "$f") (tail)"; tail -n 30 "$f"; fi
  done
  for f in "$work"/sharded/slurm/logs/*.out; do
    if [ -e "$f" ]; then echo "---- $f"; cat "$f"; fi
  done
}

# The EXIT trap: on failure the logs, then the test's own clean-up (`cleanup`, which must be
# defined: jobs, namespaces) and the daemons stopped. SIGINT, SIGTERM and SIGHUP exit through it.
on_exit() {
  local status=$?
  trap - EXIT INT TERM HUP
  set +e # clean up whatever fails on the way
  if [ "$status" -ne 0 ]; then
    echo "$test_name: FAILED (exit $status) after $(($(date +%s) - t0)) s"
    show_logs
  fi
  cleanup
  stop_daemons
  exit "$status"
}
trap on_exit EXIT
trap 'exit 130' INT
trap 'exit 143' TERM
trap 'exit 129' HUP
