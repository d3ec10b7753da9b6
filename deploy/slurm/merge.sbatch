#!/usr/bin/env bash
# Job 4 of deploy/slurm/submit.sh, after every chunk task succeeded: `davggt merge`.
set -euo pipefail
# shellcheck source=lib.sh
. "$DAVGGT_SLURM_DIR/lib.sh"
# shellcheck disable=SC2206
merge_args=(${MERGE_ARGS:-})
exec "$davggt_bin" merge "$DAVGGT_WORK" --out "$DAVGGT_OUT" --no-progress "${merge_args[@]}"
