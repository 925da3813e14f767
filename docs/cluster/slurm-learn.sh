#!/bin/bash
# A sweep of `footfall-sim learn` as a Slurm job array: task K of N learns part K of the seeds
# into shards/K, then a job that waits for every task joins them into merged/.
#
#   sbatch docs/cluster/slurm-learn.sh
#
# The merge runs as its own job, started once every task has ended well:
#
#   jobid=$(sbatch --parsable docs/cluster/slurm-learn.sh)
#   sbatch --dependency=afterok:$jobid --wrap \
#     "footfall-sim merge shards/* --out merged"
#
# N in --array=1-N and in --shard .../N must be the same number; every task gets the same
# options. A task that is started again (requeued, or by hand) goes on from its checkpoints.
#SBATCH --job-name=footfall-learn
#SBATCH --array=1-4
#SBATCH --cpus-per-task=2
#SBATCH --mem=2G
#SBATCH --time=01:00:00
#SBATCH --output=footfall-learn-%A_%a.log

set -euo pipefail

SHARDS=4
SEEDS=20

footfall-sim learn --seeds "$SEEDS" --trials 150 --no-plots --no-robustness \
  --shard "$SLURM_ARRAY_TASK_ID/$SHARDS" --out "shards/$SLURM_ARRAY_TASK_ID"
