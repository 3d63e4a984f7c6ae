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
test_name=slurm_test
state=${SLABTRACK_SLURM_STATE:-/var/tmp/slabtrack-slurm}
ctld_port=${SLABTRACK_SLURM_PORT:-16817}
cleanup() {
  if [ -n "${SLURM_CONF:-}" ]; then
    scancel --quiet --name=slabtrack-smoke 2>/dev/null || true
  fi
}
source "$(dirname "$0")/slurm_common.sh"

install_packages
fresh_state
start_munge

say "writing slurm.conf (1 node, 2 CPUs, no cgroups, no accounting)"
write_conf localhost <<EOF
NodeName=localhost NodeAddr=127.0.0.1 CPUs=2 RealMemory=2048 State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
EOF

say "starting slurmctld and slurmd"
start_slurmctld
slurmd -N localhost -f "$SLURM_CONF"
wait_idle 1
build_slabtrack

say "generating and submitting the array script"
"$bin" slurm studies/smoke.json --out "$work/sharded" --shards 3 --cpus-per-task 1 \
  --time 00:10:00 --mem 500M
script="$work/sharded/slurm/smoke.sbatch"
job=$(sbatch --parsable "$script")
job=${job%%;*}
say "job $job submitted; waiting"
wait_job "$job"
logs=$(ls "$work"/sharded/slurm/logs/"${job}"_*.out | wc -l)
[ "$logs" -eq 3 ] || fail "$logs task logs, expected 3"
for k in 0 1 2; do
  grep -q "shard $k/3: 2 runs" "$work/sharded/slurm/logs/${job}_$k.out" \
    || fail "task $k did not run shard $k/3"
done
"$bin" status "$work/sharded"

say "losing shard 2, then rerunning it as status says"
rm -r "$work/sharded/shards/2-of-3"
set +e
out=$("$bin" status "$work/sharded")
code=$?
set -e
echo "$out"
[ "$code" -eq 3 ] || fail "status exited $code with a missing shard, expected 3"
rerun=$(echo "$out" | grep -o "sbatch --array=2 $script" || true)
[ -n "$rerun" ] || fail "status did not print 'sbatch --array=2 $script'"
job2=$(${rerun/sbatch/sbatch --parsable})
job2=${job2%%;*}
wait_job "$job2"
"$bin" status "$work/sharded"

say "merging, and a single-machine run for comparison"
"$bin" merge "$work/sharded"
"$bin" run studies/smoke.json --out "$work/single" -j 2
python3 scripts/check_parquet.py "$work/sharded" --runs 6 --same-as "$work/single"
[ ! -e "$work/sharded/shards" ] || fail "shard files left after merge"

say "ok: 3-task array on a real Slurm, lost shard rerun, merged table equal to a single run"
