#!/usr/bin/env bash
# The paper's simulated experiments as a Slurm job array: each task runs one shard of the sweep
# (environment x seed jobs), and a last job merges the shards into the outputs one run would have
# written (results.csv, curves.csv, the plots, the seed-0 models, summary.md).
#
#   sbatch --array=1-18 scripts/slurm-experiment.sh             # 3 environments x 6 seeds: a job each
#   sbatch --dependency=afterok:JOBID --wrap \
#     "attune experiment merge --out docs/results/perfect shards/perfect/*"
#
# Settings (environment variables): SHARDS (the array's size, default 18), SEEDS (default 6),
# RATIONALITY (`perfect` or a Bradley-Terry beta, default perfect), OUT (default shards/perfect).
#SBATCH --job-name=attune-experiment
#SBATCH --cpus-per-task=2
#SBATCH --time=00:30:00
set -euo pipefail
shards=${SHARDS:-18}
out=${OUT:-shards/perfect}
i=${SLURM_ARRAY_TASK_ID:?run me as a job array: sbatch --array=1-$shards}
attune experiment --shard "$i/$shards" --seeds "${SEEDS:-6}" --rationality "${RATIONALITY:-perfect}" \
  --threads "${SLURM_CPUS_PER_TASK:-2}" --out "$out/$i"
