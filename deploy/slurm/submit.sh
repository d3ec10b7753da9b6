#!/usr/bin/env bash
# davggt's staged reconstruction on Slurm: `plan` as one job, `run-chunk` as a job array, `merge`
# as a last job, chained by dependencies. Run it where `sbatch` works (a login node):
#
#   WEIGHTS=/shared/model.safetensors deploy/slurm/submit.sh WORK OUT IMAGES...
#
# WORK (the work directory) and OUT (the results directory) must be on a filesystem every node
# sees, as must the photos, the weights and the davggt binary, and the nodes must be allowed to
# submit jobs (the fan-out job does). It prints the first two jobs' ids and returns at once;
# WORK/slurm/jobs.txt lists every job (`KIND JOBID …`; the last two once the plan is done:
# `scancel $(cut -d' ' -f2 WORK/slurm/jobs.txt)` cancels the run), and their logs are
# WORK/slurm/logs/*.out. An array is limited to the site's MaxArraySize tasks (1001 by
# default): raise CHUNKS_PER_TASK for more chunks.
#
# The jobs:
#   1. davggt-plan   (GPUS_PER_TASK GPUs) `davggt plan IMAGES --work WORK`: partition, chunk 0,
#                    soft poses, refinement, every chunk's tokens; WORK/plan.json last.
#   2. davggt-fanout (1 core, after 1 succeeded) reads K from plan.json and submits 3 and 4: the
#                    chunk count is only known once the plan ran.
#   3. davggt-chunks (an array of ceil((K-1)/CHUNKS_PER_TASK) tasks, GPUS_PER_TASK GPUs each):
#                    task i runs `davggt run-chunk WORK --chunks A-B`, its CHUNKS_PER_TASK chunks.
#   4. davggt-merge  (after every task of 3 succeeded) `davggt merge WORK --out OUT`.
# A failed job removes the jobs waiting on it. Every stage is idempotent: submitting the same
# command again after a failure redoes only what is missing (the plan and every finished chunk
# are kept and skipped).
#
# Variables (empty: left out, or the default in brackets):
#   DAVGGT            the davggt binary [davggt on PATH]
#   WEIGHTS, CONFIG   --weights and --config of plan and run-chunk
#   CHUNK_SIZE        --chunk-size of the plan [davggt's default]
#   CHUNKS_PER_TASK   chunks run one after another by each array task [1]
#   MAX_PARALLEL      array tasks running at once (sbatch's --array=…%N) [no limit]
#   PARTITION, ACCOUNT  sbatch's --partition and --account for every job
#   GPUS_PER_TASK     GPUs (--gres=gpu:N) of the plan and of each array task [1]; 0 for none
#   MERGE_GPUS        GPUs of the merge job (it only draws preview.png on one) [0]
#   CPUS_PER_TASK, MEM  --cpus-per-task and --mem of the plan, chunk and merge jobs
#   PLAN_TIME, CHUNK_TIME, MERGE_TIME  --time of each job
#   MODEL_ARGS        more options of plan and run-chunk (e.g. --f16-weights)
#   DEVICE_ARGS       device options of plan and run-chunk (e.g. --device cpu)
#   PLAN_ARGS         more options of plan (e.g. --size 518 --seed 7)
#   CHUNK_ARGS        more options of run-chunk
#   MERGE_ARGS        options of merge (the export options, e.g. --colmap-binary)
#   EXTRA_SBATCH_ARGS more sbatch options for every job (e.g. --qos=gpu --requeue)
# The *_ARGS variables are split on white space.
set -euo pipefail

if [ $# -lt 3 ]; then
  echo "usage: $0 WORK OUT IMAGES..." >&2
  exit 2
fi
here=$(cd "$(dirname "$0")" && pwd)
fail() {
  echo "error: $*; nothing was submitted" >&2
  exit 2
}
# Everything that can be checked here is, so a mistake is named now, not in a job's log later.
for i in "${@:3}"; do [ -e "$i" ] || fail "the photo or folder $i does not exist"; done
for v in CHUNKS_PER_TASK MAX_PARALLEL GPUS_PER_TASK MERGE_GPUS; do
  val=${!v:-}
  [ -z "$val" ] || [[ $val =~ ^[0-9]+$ ]] || fail "$v=$val is not a whole number"
done
[ "${CHUNKS_PER_TASK:-1}" -ge 1 ] || fail "CHUNKS_PER_TASK must be at least 1"
[ "${MAX_PARALLEL:-1}" -ge 1 ] || fail "MAX_PARALLEL must be at least 1"
command -v "${DAVGGT:-davggt}" >/dev/null || fail "the davggt binary ${DAVGGT:-davggt} is not found (set DAVGGT)"
for t in sbatch scontrol; do command -v "$t" >/dev/null || fail "$t is not on PATH"; done
# Files named relatively are named absolutely for the jobs (a Hub reference is left as it is),
# symbolic links kept: a link may lead elsewhere on the login node than on the others.
export DAVGGT WEIGHTS CONFIG
if [[ ${DAVGGT:-} == */* ]]; then DAVGGT=$(realpath -ms "$DAVGGT"); fi
if [ -e "${WEIGHTS:-}" ]; then WEIGHTS=$(realpath -ms "$WEIGHTS"); fi
if [ -e "${CONFIG:-}" ]; then CONFIG=$(realpath -ms "$CONFIG"); fi
# Absolute paths: the jobs may start in another folder on another node.
export DAVGGT_WORK DAVGGT_OUT
DAVGGT_WORK=$(realpath -ms "$1")
DAVGGT_OUT=$(realpath -ms "$2")
shift 2
images=()
for i in "$@"; do images+=("$(realpath -ms "$i")"); done

# The scripts the jobs run, copied into WORK (which every node sees), so a job never runs a
# script edited after the submission.
export DAVGGT_SLURM_DIR=$DAVGGT_WORK/slurm
mkdir -p "$DAVGGT_SLURM_DIR/logs"
for f in lib.sh plan.sbatch fanout.sbatch chunks.sbatch merge.sbatch; do
  cp "$here/$f" "$DAVGGT_SLURM_DIR/.$f.tmp"
  mv -f "$DAVGGT_SLURM_DIR/.$f.tmp" "$DAVGGT_SLURM_DIR/$f"
done
# shellcheck source=lib.sh
. "$DAVGGT_SLURM_DIR/lib.sh"

logs=$DAVGGT_SLURM_DIR/logs
mapfile -t plan_res < <(model_job "${GPUS_PER_TASK:-1}" "${PLAN_TIME:-}")
plan=$(submit -J davggt-plan -o "$logs/plan-%j.out" "${plan_res[@]}" \
  "$DAVGGT_SLURM_DIR/plan.sbatch" "${images[@]}")
# Held until jobs.txt names it, so its own additions to the file cannot come first.
fanout=$(submit -J davggt-fanout -o "$logs/fanout-%j.out" --ntasks=1 --cpus-per-task=1 \
  --hold --dependency="afterok:$plan" "$DAVGGT_SLURM_DIR/fanout.sbatch")
jobs=$DAVGGT_SLURM_DIR/jobs.txt
printf 'plan %s\nfanout %s\n' "$plan" "$fanout" >"$jobs.tmp"
mv -f "$jobs.tmp" "$jobs"
scontrol release "$fanout"
echo "plan job $plan; fan-out job $fanout submits the chunk array and the merge once the plan is done"
echo "jobs: $DAVGGT_SLURM_DIR/jobs.txt, logs: $logs/"
