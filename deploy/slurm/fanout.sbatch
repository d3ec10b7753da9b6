#!/usr/bin/env bash
# Job 2 of deploy/slurm/submit.sh, after the plan succeeded: submits the chunk array (chunks
# 1..K−1, CHUNKS_PER_TASK to a task) and the merge after it, and records their ids in
# WORK/slurm/jobs.txt.
set -euo pipefail
# shellcheck source=lib.sh
. "$DAVGGT_SLURM_DIR/lib.sh"
logs=$DAVGGT_SLURM_DIR/logs
k=$(chunk_count "$DAVGGT_WORK/plan.json")
per=${CHUNKS_PER_TASK:-1}
mapfile -t merge_res < <(model_job "${MERGE_GPUS:-0}" "${MERGE_TIME:-}")
jobs=$DAVGGT_SLURM_DIR/jobs.txt
if [ "$k" -eq 1 ]; then
  # One chunk: the plan ran it; nothing is left but the merge.
  merge=$(submit -J davggt-merge -o "$logs/merge-%j.out" "${merge_res[@]}" "$DAVGGT_SLURM_DIR/merge.sbatch")
  { cat "$jobs"; printf 'chunks 1\narray none\nmerge %s\n' "$merge"; } >"$jobs.tmp"
else
  tasks=$(((k - 1 + per - 1) / per))
  array=0-$((tasks - 1))
  if [ -n "${MAX_PARALLEL:-}" ]; then array+="%$MAX_PARALLEL"; fi
  mapfile -t chunk_res < <(model_job "${GPUS_PER_TASK:-1}" "${CHUNK_TIME:-}")
  chunks=$(submit -J davggt-chunks -o "$logs/chunks-%A_%a.out" --array="$array" "${chunk_res[@]}" \
    "$DAVGGT_SLURM_DIR/chunks.sbatch" "$k" "$per")
  merge=$(submit -J davggt-merge -o "$logs/merge-%j.out" --dependency="afterok:$chunks" \
    "${merge_res[@]}" "$DAVGGT_SLURM_DIR/merge.sbatch")
  {
    cat "$jobs"
    printf 'chunks %s\narray %s tasks=%s per_task=%s\nmerge %s\n' "$k" "$chunks" "$tasks" "$per" "$merge"
  } >"$jobs.tmp"
fi
mv -f "$jobs.tmp" "$jobs"
cat "$jobs"
