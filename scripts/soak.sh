#!/usr/bin/env bash
# Soak: `davggt reconstruct` over many frames, interrupted several times at random points
# (SIGINT, SIGTERM, SIGKILL) and restarted to the same --out, then run to completion; the
# result is compared file by file with an uninterrupted run, and the folders beside each
# output are listed (nothing but the output may be left there).
#
#   scripts/soak.sh WORK_DIR
#
# Variables (defaults in brackets):
#   DAVGGT_BIN       the binary [target/release/davggt]
#   FIXTURES         the fixture folder holding vggt-tiny/ [$DAVGGT_FIXTURES or ../shared/fixtures]
#   FRAMES           frames generated from assets/sample by varied crops [1000]
#   SIZE             --size [56]
#   INTERRUPTS       interrupted runs before the completing one [5]
#   SEED             seed of the crops, the signals and their moments [1]
#   FRAMES_BIN       the frame maker [target/release/examples/soak_frames], built by
#                    `cargo build --release --example soak_frames`
#   KILL_IN_EXPORT   1: one more run, SIGKILLed once its staging folder exists [1]
#   EXTRA            more reconstruct options (e.g. "--device cpu --chunk-size 50") [--device cpu]
# Everything is written under WORK_DIR: frames/, ref/out (uninterrupted), soak/out, logs/, and
# report.txt with the figures.
set -euo pipefail

work=${1:?usage: scripts/soak.sh WORK_DIR}
repo=$(cd "$(dirname "$0")/.." && pwd)
bin=${DAVGGT_BIN:-$repo/target/release/davggt}
fixtures=${FIXTURES:-${DAVGGT_FIXTURES:-$repo/../shared/fixtures}}
frames=${FRAMES:-1000}
size=${SIZE:-56}
interrupts=${INTERRUPTS:-5}
seed=${SEED:-1}
extra=${EXTRA:---device cpu}
RANDOM=$seed

mkdir -p "$work"/{frames,ref,soak,logs}
report=$work/report.txt
: >"$report"
say() { echo "$*" | tee -a "$report"; }

# 1. Frames: crops of 55–100% of each side at random offsets of the sample photos.
if [ "$(ls "$work/frames" | wc -l)" -ne "$frames" ]; then
  rm -f "$work"/frames/*
  "${FRAMES_BIN:-$repo/target/release/examples/soak_frames}" "$repo/assets/sample" "$work/frames" "$frames" "$seed"
fi
say "frames: $(ls "$work/frames" | wc -l) PNGs in $work/frames"

# shellcheck disable=SC2206
args=(reconstruct "$work/frames"
  --config "$fixtures/vggt-tiny/config.json"
  --weights "$fixtures/vggt-tiny/weights.safetensors"
  --size "$size" --no-progress $extra)

# 2. The uninterrupted run.
rm -rf "$work/ref/out"
t0=$(date +%s.%N)
"$bin" "${args[@]}" --out "$work/ref/out" >"$work/logs/ref.out" 2>"$work/logs/ref.err"
t_ref=$(echo "$(date +%s.%N) - $t0" | bc)
say "uninterrupted run: $t_ref s"

# 3. Interrupted runs, each stopped at a random moment within 5–95% of the uninterrupted run's span.
rm -rf "$work/soak/out" "$work"/soak/.out*
# Every signal in turn from a random first one, so five runs see each of them.
signals=(INT TERM KILL)
first=$((RANDOM % 3))
for k in $(seq 1 "$interrupts"); do
  sig=${signals[$(((k - 1 + first) % 3))]}
  pct=$((5 + RANDOM % 90))
  at=$(echo "scale=2; $t_ref * $pct / 100" | bc)
  "$bin" "${args[@]}" --out "$work/soak/out" >"$work/logs/soak$k.out" 2>"$work/logs/soak$k.err" &
  pid=$!
  sleep "$at"
  if kill -0 "$pid" 2>/dev/null; then
    kill -s "$sig" "$pid"
    sent="SIG$sig after ${at} s"
  else
    sent="none (it had finished before ${at} s)"
  fi
  rc=0
  wait "$pid" || rc=$?
  left=$(cd "$work/soak" && ls -A | tr '\n' ' ')
  last=$(grep -v '^$' "$work/logs/soak$k.err" | tail -n 1 | cut -c1-100 || true)
  say "interrupted run $k: signal $sent, exit $rc; beside the output: [${left}]; last line: ${last}"
done

# 3b. One SIGKILL aimed at the export (once a staging folder appears beside the output): what it
# leaves there must be reclaimed by the completing run.
if [ "${KILL_IN_EXPORT:-1}" = 1 ]; then
  "$bin" "${args[@]}" --out "$work/soak/out" >"$work/logs/export-kill.out" 2>"$work/logs/export-kill.err" &
  pid=$!
  t0=$(date +%s.%N)
  while kill -0 "$pid" 2>/dev/null && ! ls -A "$work/soak" | grep -q '^\.out\.'; do
    sleep 0.2
  done
  sleep 0.5
  kill -s KILL "$pid" 2>/dev/null || true
  rc=0
  wait "$pid" 2>/dev/null || rc=$?
  at=$(echo "$(date +%s.%N) - $t0" | bc)
  say "export run: SIGKILL after $at s (in the export), exit $rc; beside the output: [$(cd "$work/soak" && ls -A | tr '\n' ' ')]"
fi

# 4. The completing run.
t0=$(date +%s.%N)
rc=0
"$bin" "${args[@]}" --out "$work/soak/out" >"$work/logs/final.out" 2>"$work/logs/final.err" || rc=$?
t_fin=$(echo "$(date +%s.%N) - $t0" | bc)
say "completing run: exit $rc in $t_fin s"

# 5. The comparison.
say "files: $(cd "$work/ref/out" && find . -type f | wc -l) in the uninterrupted run, $(cd "$work/soak/out" && find . -type f | wc -l) in the interrupted one"
differ=$( (diff -rq "$work/ref/out" "$work/soak/out" || true) | sed "s|$work/||g")
if [ -z "$differ" ]; then
  say "byte for byte: identical"
else
  say "byte for byte: these differ:"
  say "$differ"
fi
# The summary without its wall-clock figures.
timeless() {
  python3 -c 'import json, sys
d = json.load(open(sys.argv[1]))
d.pop("seconds", None)
d.pop("total_seconds", None)
print(json.dumps(d, sort_keys=True))' "$1"
}
if [ -f "$work/ref/out/summary.json" ] && [ -f "$work/soak/out/summary.json" ]; then
  if [ "$(timeless "$work/ref/out/summary.json")" = "$(timeless "$work/soak/out/summary.json")" ]; then
    say "summary.json without seconds/total_seconds: identical"
  else
    say "summary.json without seconds/total_seconds: DIFFERENT"
  fi
fi
say "beside the uninterrupted output: [$(cd "$work/ref" && ls -A | tr '\n' ' ')]"
say "beside the interrupted output: [$(cd "$work/soak" && ls -A | tr '\n' ' ')]"
