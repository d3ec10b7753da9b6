# Shared by submit.sh and the job scripts (sourced, not run). Every setting comes from the
# environment submit.sh was started in: sbatch hands it on to each job (--export=ALL), and the
# jobs submitted from inside a job hand it on again.

# shellcheck disable=SC2034 # used by the job scripts that source this file
davggt_bin=${DAVGGT:-davggt}

# The model options of `plan` and `run-chunk`: both must name the same model.
model_args=()
if [ -n "${WEIGHTS:-}" ]; then model_args+=(--weights "$WEIGHTS"); fi
if [ -n "${CONFIG:-}" ]; then model_args+=(--config "$CONFIG"); fi
# shellcheck disable=SC2206 # the *_ARGS variables are option lists, split on whitespace
model_args+=(${MODEL_ARGS:-} ${DEVICE_ARGS:-})

# sbatch with what every job of the pipeline shares. --kill-on-invalid-dep: a job whose
# dependency failed is removed instead of waiting in the queue forever.
submit() {
  local opts=(--parsable --export=ALL --kill-on-invalid-dep=yes)
  if [ -n "${PARTITION:-}" ]; then opts+=(--partition="$PARTITION"); fi
  if [ -n "${ACCOUNT:-}" ]; then opts+=(--account="$ACCOUNT"); fi
  # shellcheck disable=SC2206
  opts+=(${EXTRA_SBATCH_ARGS:-})
  local id
  id=$(sbatch "${opts[@]}" "$@")
  # --parsable prints `id` or `id;cluster`.
  echo "${id%%;*}"
}

# The resources of a job that runs the model: GPUS GPUs (none: the CPU backend or lavapipe),
# CPUS_PER_TASK cores, MEM memory, TIME its limit (each left to the site's defaults when empty).
model_job() {
  local gpus=$1 time=$2
  local opts=(--ntasks=1)
  if [ "${gpus:-0}" -gt 0 ]; then opts+=(--gres="gpu:$gpus"); fi
  if [ -n "${CPUS_PER_TASK:-}" ]; then opts+=(--cpus-per-task="$CPUS_PER_TASK"); fi
  if [ -n "${MEM:-}" ]; then opts+=(--mem="$MEM"); fi
  if [ -n "$time" ]; then opts+=(--time="$time"); fi
  printf '%s\n' "${opts[@]}"
}

# K, the plan's chunk count: the length of plan.json's `token_sha256` (one token file per
# chunk). Read with sed, so the nodes need nothing beyond coreutils; the hashes hold no `,` or
# `]`, and white space is removed first, so the pretty and the compact JSON read alike.
chunk_count() {
  local plan=$1 n
  [ -f "$plan" ] || { echo "error: $plan does not exist (did the plan job fail?)" >&2; return 1; }
  n=$(tr -d ' \t\r\n' <"$plan" | sed -n 's/.*"token_sha256":\[\([^]]*\)\].*/\1/p' | tr ',' '\n' | grep -c . || true)
  if [ "${n:-0}" -lt 1 ]; then
    echo "error: $plan names no chunk (no token_sha256 list)" >&2
    return 1
  fi
  echo "$n"
}
