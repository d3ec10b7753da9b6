#!/usr/bin/env bash
# Job 1 of deploy/slurm/submit.sh: `davggt plan` over the photos given as arguments.
set -euo pipefail
# shellcheck source=lib.sh
. "$DAVGGT_SLURM_DIR/lib.sh"
plan_args=()
if [ -n "${CHUNK_SIZE:-}" ]; then plan_args+=(--chunk-size "$CHUNK_SIZE"); fi
# shellcheck disable=SC2206
plan_args+=(${PLAN_ARGS:-})
exec "$davggt_bin" plan "$@" --work "$DAVGGT_WORK" --no-progress "${model_args[@]}" "${plan_args[@]}"
