#!/usr/bin/env bash
# Usage: kill_one_rank.sh LOG COMMAND...  (run in the study's folder)
# Starts COMMAND (an mpirun of `kdem study` writing into S/) with its output in
# LOG, waits until a first replica has finished (S/replicas/*/replica.json),
# SIGKILLs the last of the launcher's ranks, and prints "job exit N" with the
# launcher's exit status. The launcher may exit before its other ranks have ended
# (they stop at a checkpoint or are killed), so this returns only once none of them
# runs, as a job scheduler waits for a job's processes (StudyMpi.KilledRank...).
set -u
log=$1
shift
env "$@" > "$log" 2>&1 &  # env: COMMAND may begin with VAR=value words
job=$!
for _ in $(seq 1 60000); do
  ls S/replicas/*/replica.json > /dev/null 2>&1 && break
  sleep 0.002
done
# $job is COMMAND's first process (mpirun, or the timeout around it); the ranks
# are its children's children.
ranks=$(pgrep -P "$(pgrep -P $job)")
kill -9 $(echo $ranks | tr ' ' '\n' | tail -1)
wait $job
echo "job exit $?"
for p in $ranks; do
  for _ in $(seq 1 3000); do
    grep -qs '^State:.*[RSD]' /proc/$p/status || break
    sleep 0.01
  done
done
