#!/usr/bin/env bash
# Job 3 of deploy/slurm/submit.sh, one array task: `davggt run-chunk` on chunks A..B, where task
# i of an array over K chunks, PER to a task, takes A = 1 + i·PER and B = min(A + PER − 1, K − 1).
# Arguments: K PER.
set -euo pipefail
# shellcheck source=lib.sh
. "$DAVGGT_SLURM_DIR/lib.sh"
k=$1 per=$2
first=$((1 + SLURM_ARRAY_TASK_ID * per))
last=$((first + per - 1))
if [ "$last" -gt $((k - 1)) ]; then last=$((k - 1)); fi
if [ "$first" -gt "$last" ]; then
  echo "error: array task $SLURM_ARRAY_TASK_ID has no chunk (K = $k, $per per task)" >&2
  exit 1
fi
# shellcheck disable=SC2206
chunk_args=(${CHUNK_ARGS:-})
exec "$davggt_bin" run-chunk "$DAVGGT_WORK" --chunks "$first-$last" "${model_args[@]}" "${chunk_args[@]}"
