#!/bin/bash
# A Slurm job array of `softpose bop` shards: task I of N refines shard I/N of the dataset. Each
# shard is a pure function of (dataset, shard, seed and flags), so the tasks need no coordinator;
# a task that is preempted or requeued resumes from its progress file (OUT.progress.jsonl).
#
#     sbatch --array=0-15 deploy/slurm-bop.sh /data/ycbv results        # 16 shards
#     softpose bop-merge results/shard-*.csv --out results/softpose_ycbv-test.csv
#
# Set SOFTPOSE to the binary (default: softpose on PATH) and SOFTPOSE_FLAGS for bop's flags
# (sampler, steps, --obj-id, --mesh, --camera, ...).
#SBATCH --job-name=softpose-bop
#SBATCH --cpus-per-task=4
#SBATCH --mem=8G
#SBATCH --time=04:00:00
#SBATCH --requeue
#SBATCH --output=%x-%A_%a.out
set -euo pipefail

dataset=${1:?usage: sbatch --array=0-N-1 slurm-bop.sh DATASET OUTDIR}
outdir=${2:?usage: sbatch --array=0-N-1 slurm-bop.sh DATASET OUTDIR}
count=${SLURM_ARRAY_TASK_COUNT:?run as a job array (sbatch --array=0-N-1)}
index=${SLURM_ARRAY_TASK_ID:?run as a job array (sbatch --array=0-N-1)}
# Task ids must run from 0 (--array=0-N-1) for shard I/N to cover every target.
if [ "${SLURM_ARRAY_TASK_MIN:-0}" != 0 ]; then
  echo "slurm-bop.sh: use --array=0-$((count - 1)), not starting at ${SLURM_ARRAY_TASK_MIN}" >&2
  exit 2
fi
mkdir -p "$outdir"
# SOFTPOSE_FLAGS is split on spaces on purpose (a list of flags).
# shellcheck disable=SC2086
exec "${SOFTPOSE:-softpose}" bop --dataset "$dataset" --shard "$index/$count" \
  --out "$outdir/shard-$(printf %04d "$index").csv" ${SOFTPOSE_FLAGS:-}
