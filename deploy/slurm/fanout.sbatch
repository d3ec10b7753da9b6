#!/usr/bin/env bash
# Job 2 of deploy/slurm/submit.sh, after the plan succeeded: submits the chunk array (chunks
# 1..K−1, CHUNKS_PER_TASK to a task) and the merge after it, and adds their ids to
# WORK/slurm/jobs.txt (lines `KIND JOBID [details]`).
set -euo pipefail
# shellcheck source=lib.sh
. "$DAVGGT_SLURM_DIR/lib.sh"
logs=$DAVGGT_SLURM_DIR/logs
k=$(chunk_count "$DAVGGT_WORK/plan.json")
per=${CHUNKS_PER_TASK:-1}
mapfile -t merge_res < <(model_job "${MERGE_GPUS:-0}" "${MERGE_TIME:-}")
jobs=$DAVGGT_SLURM_DIR/jobs.txt
cp "$jobs" "$jobs.tmp"
if [ "$k" -eq 1 ]; then
  echo "one chunk, run by the plan: no chunk jobs"
  after=()
else
  tasks=$(((k - 1 + per - 1) / per))
  array=0-$((tasks - 1))
  if [ -n "${MAX_PARALLEL:-}" ]; then array+="%$MAX_PARALLEL"; fi
  mapfile -t chunk_res < <(model_job "${GPUS_PER_TASK:-1}" "${CHUNK_TIME:-}")
  chunks=$(submit -J davggt-chunks -o "$logs/chunks-%A_%a.out" --array="$array" "${chunk_res[@]}" \
    "$DAVGGT_SLURM_DIR/chunks.sbatch" "$k" "$per")
  printf 'chunks %s array=%s chunks=1-%s per_task=%s\n' "$chunks" "$array" $((k - 1)) "$per" >>"$jobs.tmp"
  after=(--dependency="afterok:$chunks")
fi
merge=$(submit -J davggt-merge -o "$logs/merge-%j.out" "${after[@]}" "${merge_res[@]}" \
  "$DAVGGT_SLURM_DIR/merge.sbatch")
printf 'merge %s\n' "$merge" >>"$jobs.tmp"
mv -f "$jobs.tmp" "$jobs"
cat "$jobs"
