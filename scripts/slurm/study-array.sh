#!/bin/bash
# A kdem study as a Slurm job array: one shard per array task, the analysis after
# all of them (docs/cluster.md, "As a job array"):
#   jid=$(sbatch --parsable scripts/slurm/study-array.sh)
#   sbatch --dependency=afterany:$jid --wrap "build-cuda/kdem study studies/seed-size.toml --analyse"
# and, for the tasks that ended early (preempted, out of time), the same script again:
#   sbatch --array=3,7 scripts/slurm/study-array.sh
# The shard count is fixed here (SHARDS), not taken from SLURM_ARRAY_TASK_COUNT: in
# that resubmission the task count is 2, and the shards must stay the first
# submission's. Keep --array=0-(SHARDS-1). Extra arguments go to `kdem study`.
#SBATCH --job-name=hopper-study
#SBATCH --array=0-15
#SBATCH --ntasks=1
#SBATCH --gpus-per-task=1
#SBATCH --cpus-per-task=8
#SBATCH --time=12:00:00
#SBATCH --signal=TERM@120        # SIGTERM two minutes before the time limit: checkpoints
set -euo pipefail
SHARDS=${KDEM_SHARDS:-16}
KDEM=${KDEM:-build-cuda/kdem}
STUDY=${KDEM_STUDY:-studies/seed-size.toml}
task=${SLURM_ARRAY_TASK_ID:?"study-array.sh: no SLURM_ARRAY_TASK_ID: submit it with sbatch as a job array"}
if ! [ "$task" -ge 0 ] 2>/dev/null || [ "$task" -ge "$SHARDS" ]; then
  echo "study-array.sh: array task $task, but the study is cut into $SHARDS shards (0..$((SHARDS - 1))):" \
       "submit --array=0-$((SHARDS - 1)), or set KDEM_SHARDS to the first submission's count" >&2
  exit 2
fi
export OMP_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1} OMP_PROC_BIND=true OMP_WAIT_POLICY=passive
exec srun "$KDEM" study "$STUDY" --shard "$task/$SHARDS" "$@"
