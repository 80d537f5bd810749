#!/bin/bash
# A Slurm job array: one array task per shard, each with its own records
# file (safe on NFS/Lustre). Submit with the manifest and a records folder:
#   MANIFEST=$PWD/clips.csv OUT=$PWD/records sbatch --array=0-15 docs/scaling/slurm.sbatch
# --array=1-16 works too: the shard is the task's offset from the array's
# first index. A preempted or requeued task resumes where it stopped.
# docs/SCALING.md; tests/test_batch.cpp runs this file with the variables
# Slurm sets.
#SBATCH --job-name=shutterscope
#SBATCH --array=0-15
#SBATCH --cpus-per-task=4
#SBATCH --mem=8G
#SBATCH --time=04:00:00
#SBATCH --requeue
#SBATCH --output=shutterscope-%A_%a.log
set -euo pipefail
: "${MANIFEST:?set MANIFEST to the manifest (CSV or JSONL)}" "${OUT:?set OUT to a folder for the records}"
mkdir -p "$OUT"
shard=$((SLURM_ARRAY_TASK_ID - SLURM_ARRAY_TASK_MIN))/$SLURM_ARRAY_TASK_COUNT
# SHUTTERSCOPE_BATCH_ARGS: more batch options, e.g. "--weights /path/raft-small.h5 --timeout 3600".
exec shutterscope batch "$MANIFEST" --shard "$shard" -o "$OUT/records.$SLURM_ARRAY_TASK_ID.jsonl" --resume \
  --threads "${SLURM_CPUS_PER_TASK:-0}" ${SHUTTERSCOPE_BATCH_ARGS:-}
