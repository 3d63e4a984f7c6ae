#!/usr/bin/env bash
# A node failure on a real two-node Slurm. Installs Debian's slurm-wlm and munge (if missing) and
# starts munged and slurmctld on this machine and two slurmd, nodes n1 and n2, each in its own
# network and UTS namespace (own hostname, own address 10.231.0.11/.12 on a bridge to the
# controller's 10.231.0.1; ports 16827/16828; private state under $SLABTRACK_SLURM_STATE, default
# /var/tmp/slabtrack-slurm-2nodes), one CPU each, sharing one results directory. Then:
#   1. a 36-run study (studies/smoke.json's model on a 150 m track) runs as a 4-task array of
#      9 runs (about 5 s) each;
#   2. once a task on n2 has flushed rows (a part file, every 2 s) but not finished, while other
#      tasks still run or wait, every process of n2 (its slurmd, the task's slurmstepd, shell
#      and slabtrack) is SIGKILLed: the shard is left incomplete, its lock (host n2) stays,
#      `status` exits 3;
#   3. slurmctld marks n2 DOWN and requeues the task (JobRequeue, Slurm's default); the requeued
#      task waits cred_expire (121 s by default) before it starts, on n1, by when the dead
#      task's 120 s lock lease has expired, and resumes the shard, keeping the flushed rows;
#   4. every task completed, the killed one with Restarts=1 on n1; `status` exits 0; `merge`;
#      scripts/check_parquet.py checks the merged table (12 rows) equals a single-machine
#      `slabtrack run` bit for bit (every column but wall_time_s; floats as bit patterns).
# Namespaces rather than Slurm's multiple-slurmd mode (which Debian's build has): there every
# slurmd shares the host's name and address, here a node is a host of its own, so its shard locks
# are another machine's and its address goes silent when it dies.
# Needs root on Debian 12 (apt-get, daemons, namespaces). Cleans up what an earlier killed run
# left, and stops its daemons and removes its namespaces and bridge on exit (also on SIGINT,
# SIGTERM, SIGHUP). About 3 minutes, most of it Slurm's requeue delay (docs/guide/cluster.md,
# "The real-Slurm test").
set -euo pipefail
test_name=slurm_two_nodes
state=${SLABTRACK_SLURM_STATE:-/var/tmp/slabtrack-slurm-2nodes}
ctld_port=${SLABTRACK_SLURM_PORT:-16827}
net=10.231.0
bridge=slabtrk0
nodes=(n1 n2)
shards=4
job=""

# Every process of namespace $1 SIGKILLed (only processes this test started live there).
kill_namespace() {
  local pids
  pids=$(ip netns pids "slabtrack-$1" 2>/dev/null || true)
  # shellcheck disable=SC2086 # one pid a word
  [ -z "$pids" ] || kill -9 $pids 2>/dev/null || true
}

# The namespaces and the bridge removed, with whatever still runs in them.
remove_network() {
  local node
  for node in "${nodes[@]}"; do
    if [ -e "/run/netns/slabtrack-$node" ]; then
      kill_namespace "$node"
      ip netns del "slabtrack-$node"
    fi
  done
  if ip link show "$bridge" >/dev/null 2>&1; then ip link del "$bridge"; fi
}

cleanup() {
  if [ -n "${SLURM_CONF:-}" ] && [ -n "$job" ]; then
    scancel --quiet "$job" 2>/dev/null || true
  fi
  stop_daemons
  remove_network
}
source "$(dirname "$0")/slurm_common.sh"

install_packages
remove_network
fresh_state
start_munge

say "network: bridge $bridge $net.1/24, namespaces slabtrack-n1 ($net.11) and slabtrack-n2 ($net.12)"
ip link add "$bridge" type bridge
ip addr add "$net.1/24" dev "$bridge"
ip link set "$bridge" up
for i in 1 2; do
  ns=slabtrack-n$i
  ip netns add "$ns"
  ip link add "slabtrk-n$i" type veth peer name eth0 netns "$ns"
  ip link set "slabtrk-n$i" master "$bridge" up
  ip -n "$ns" addr add "$net.1$i/24" dev eth0
  ip -n "$ns" link set eth0 up
  ip -n "$ns" link set lo up
done

say "writing slurm.conf (2 nodes of 1 CPU, n2 DOWN 10 s after it stops answering)"
write_conf "localhost($net.1)" <<EOF
SlurmdTimeout=10
SchedulerParameters=bf_interval=5
NodeName=n1 NodeAddr=$net.11 CPUs=1 RealMemory=1024 State=UNKNOWN
NodeName=n2 NodeAddr=$net.12 CPUs=1 RealMemory=1024 State=UNKNOWN
PartitionName=debug Nodes=n1,n2 Default=YES MaxTime=INFINITE State=UP
EOF

say "starting slurmctld, and slurmd in each namespace under its own hostname"
start_slurmctld
for node in "${nodes[@]}"; do
  nsenter --net="/run/netns/slabtrack-$node" -- unshare --uts -- \
    sh -c 'hostname "$1" && exec slurmd -N "$1" -f "$2"' sh "$node" "$SLURM_CONF"
done
wait_idle 2
build_slabtrack

say "the study: smoke's model on a 150 m track, 12 speeds x 3 defects = 36 runs"
study="$work/two-nodes.json"
python3 - "$repo/studies/smoke.json" "$study" <<'EOF'
import json, sys
s = json.load(open(sys.argv[1]))
s["name"] = "two-nodes"
s["description"] = "studies/smoke.json on a 150 m track with 200 rail and support modes (runs of about 0.3 s), 12 speeds"
base = s["base"]
base["track"]["length_m"] = 150
base["run"]["end_front_wheel_m"] = 145
base["run"]["window_front_wheel_m"] = [21.5, 145]
base["run"]["modes"].update(rail=200, support=200)
s["axes"][0] = {"path": "run.speed_kmh", "range": {"from": 160, "to": 380, "step": 20}}
json.dump(s, open(sys.argv[2], "w"), indent=2)
EOF
runs=36
"$bin" slurm "$study" --out "$work/sharded" --shards "$shards" --cpus-per-task 1 \
  --time 00:10:00 --mem 500M
script="$work/sharded/slurm/two-nodes.sbatch"
job=$(sbatch --parsable "$script")
job=${job%%;*}
say "job $job submitted (array 0-$((shards - 1)), one task per node at a time)"

# The slabtrack processes running in node $1's namespace.
slabtrack_on() {
  local pid
  for pid in $(ip netns pids "slabtrack-$1" 2>/dev/null || true); do
    [ "$(cat "/proc/$pid/comm" 2>/dev/null)" = slabtrack ] && echo "$pid"
  done
  return 0
}

# Whether shard $1 has flushed rows (a part file) but not completed (no compacted table).
flushed_not_done() {
  local d="$work/sharded/shards/$1-of-$shards"
  [ ! -e "$d/metrics.parquet" ] && compgen -G "$d/parts/part-*.parquet" >/dev/null
}

# Wait until a task on n2 has flushed rows but not finished, while other tasks of the array still
# run or wait, then kill n2.
victim=""
deadline=$(($(date +%s) + 120))
while [ -z "$victim" ]; do
  [ "$(date +%s)" -le "$deadline" ] || fail "no task on n2 was caught mid-run within 120 s"
  task=$(squeue -h -j "$job" -t R -w n2 -o '%K' 2>/dev/null | head -n 1 || true)
  others=$(squeue -h -j "$job" -o '%K %T %N' 2>/dev/null | grep -v "^$task " || true)
  if [ -n "$task" ] && [ -n "$others" ] && [ -n "$(slabtrack_on n2)" ] && flushed_not_done "$task"; then
    victim=$task
  else
    sleep 0.1
  fi
done
say "n2 runs task $victim (shard $victim/$shards) with rows flushed; the others: $(echo "$others" | tr '\n' ';') SIGKILL to every process of n2"
kill_namespace n2
for _ in $(seq 50); do [ -z "$(ip netns pids slabtrack-n2)" ] && break; sleep 0.1; done
[ -z "$(ip netns pids slabtrack-n2)" ] || fail "processes of n2 survived SIGKILL"
killed="$work/sharded/shards/$victim-of-$shards"
[ ! -e "$killed/metrics.parquet" ] || fail "shard $victim had completed before the kill"
echo "shard $victim after the kill: lock '$(cat "$killed/.lock" 2>/dev/null || true)', parts: $(ls "$killed/parts" | tr '\n' ' ')"
set +e
"$bin" status "$work/sharded"
code=$?
set -e
[ "$code" -eq 3 ] || fail "status exited $code after the kill, expected 3 (runs missing)"

say "waiting for slurmctld to mark n2 down and requeue task $victim"
deadline=$(($(date +%s) + 120))
until scontrol -o show job "${job}_$victim" | grep -q 'Restarts=1'; do
  [ "$(date +%s)" -le "$deadline" ] || fail "task $victim was not requeued within 120 s"
  sleep 1
done
sinfo -N -o '%N %t %E'
scontrol -o show job "${job}_$victim" | grep -o 'JobState=[A-Z]* Reason=[^ ]*\|EligibleTime=[^ ]*\|Restarts=[0-9]*' | tr '\n' ' '
echo

say "waiting for the array to finish (the requeued task starts after cred_expire)"
wait_job "$job"
line=$(scontrol -o show job "${job}_$victim")
echo "$line" | grep -q 'Restarts=1' || fail "task $victim: no restart recorded"
echo "$line" | grep -q 'BatchHost=n1 ' || fail "task $victim did not end on n1: $line"
for k in $(seq 0 $((shards - 1))); do
  grep -q "shard $k/$shards: 9 runs" "$work/sharded/slurm/logs/${job}_$k.out" \
    || fail "task $k did not run shard $k/$shards"
done
resumed=$(grep -o "shard $victim/$shards: 9 runs ([0-9]* run now, [0-9]* already finished)" \
  "$work/sharded/slurm/logs/${job}_$victim.out" || true)
echo "requeued task $victim: $resumed"
[[ "$resumed" =~ \(([0-9]+)\ run\ now,\ ([1-9][0-9]*)\ already ]] && [ $((BASH_REMATCH[1] + BASH_REMATCH[2])) -eq 9 ] \
  || fail "the requeued task did not resume shard $victim from the rows flushed before the kill"
"$bin" status "$work/sharded"

say "merging, and a single-machine run for comparison"
"$bin" merge "$work/sharded"
"$bin" run "$study" --out "$work/single" -j 2
python3 scripts/check_parquet.py "$work/sharded" --runs "$runs" --same-as "$work/single"
[ ! -e "$work/sharded/shards" ] || fail "shard files left after merge"

say "ok: node n2 killed mid-array, its task requeued by Slurm onto n1, merged table equal to a single run"
