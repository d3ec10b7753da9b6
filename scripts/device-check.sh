#!/usr/bin/env bash
# davggt's figures on one GPU machine, in one go: for a bare Linux machine with an NVIDIA GPU and
# no network, given a release binary built elsewhere. Writes everything under OUT_DIR: one file
# per step and summary.txt (each step's exit code and seconds, then the figures).
#
#   scripts/device-check.sh OUT_DIR
#
# Environment (all optional):
#   DAVGGT_BIN          the binary (default: target/release/davggt)
#   DAVGGT_ADAPTER      the adapter to pick (default: nvidia; llvmpipe for the dry run)
#   DAVGGT_FIXTURES     fixtures folder holding vggt-tiny/ for `davggt selftest`
#                       (default: shared/fixtures, then ../shared/fixtures, then .fixtures)
#   CHECK_DEBS          folder of .deb packages (libvulkan1 …) unpacked into / when the machine
#                       has no Vulkan loader (default: .gl)
#   CHECK_FRAMES        frame counts of `bench model` (default: 1,8,32)
#   CHECK_BUDGET_S      seconds for the whole check (default: 480); a step that would start
#                       with less than its own limit left is skipped and says so
#   CHECK_PEAK_GFLOPS   the adapter's peak (e.g. 67000 for an H100 SXM's f32): the summary
#                       then gives every GFLOP/s figure as a share of it
#
# Dry run on a machine without a GPU (lavapipe), small enough for a 2-core VM:
#   DAVGGT_ADAPTER=llvmpipe CHECK_FRAMES=1 DAVGGT_BENCH_SIZE=56x84 scripts/device-check.sh /tmp/dc
set -u
out=${1:?usage: scripts/device-check.sh OUT_DIR}
mkdir -p "$out"
out=$(cd "$out" && pwd)
here=$(cd "$(dirname "$0")/.." && pwd)
bin=${DAVGGT_BIN:-$here/target/release/davggt}
budget=${CHECK_BUDGET_S:-480}
frames=${CHECK_FRAMES:-1,8,32}
export DAVGGT_ADAPTER=${DAVGGT_ADAPTER:-nvidia}
start=$(date +%s)
summary=$out/summary.txt
: >"$summary"

note() { echo "$*" | tee -a "$summary"; }

if [ ! -x "$bin" ]; then
    note "no davggt binary at $bin (set DAVGGT_BIN)"
    exit 2
fi

# The Vulkan loader: brought as .deb packages when the machine has none.
if ! ldconfig -p 2>/dev/null | grep -q libvulkan.so.1; then
    debs=${CHECK_DEBS:-$here/.gl}
    if compgen -G "$debs/*.deb" >/dev/null; then
        for f in "$debs"/*.deb; do dpkg -x "$f" / || note "could not unpack $f"; done
        ldconfig
    else
        note "no Vulkan loader on this machine and no packages in $debs"
    fi
fi
for icd in /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json; do
    if [ -f "$icd" ] && [ -z "${VK_DRIVER_FILES:-}" ]; then
        export VK_DRIVER_FILES=$icd
    fi
done
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-$(mktemp -d)}

fixtures=${DAVGGT_FIXTURES:-}
if [ -z "$fixtures" ]; then
    for d in "$here/shared/fixtures" "$here/../shared/fixtures" "$here/.fixtures"; do
        if [ -d "$d/vggt-tiny" ]; then fixtures=$d; break; fi
    done
fi

# step NAME LIMIT_S COMMAND…: runs COMMAND under a timeout, output in OUT_DIR/NAME.txt.
step() {
    local name=$1 limit=$2
    shift 2
    local left=$((budget - ($(date +%s) - start)))
    if [ "$left" -lt "$limit" ]; then
        note "$name: skipped ($left s of the budget left, the step may take $limit s)"
        return
    fi
    local t0 rc
    t0=$(date +%s.%N)
    timeout --kill-after=10 "$limit" "$@" >"$out/$name.txt" 2>&1
    rc=$?
    note "$(awk -v n="$name" -v rc="$rc" -v t0="$t0" -v t1="$(date +%s.%N)" \
        'BEGIN { printf "%-14s rc=%-3s %7.1f s", n, rc, t1 - t0 }')"
}

note "davggt device check, $(date -u +%FT%TZ), adapter wanted: $DAVGGT_ADAPTER"
step gpu 20 sh -c 'nvidia-smi || echo "no nvidia-smi"'
step info 60 "$bin" info
if [ -n "$fixtures" ]; then
    step selftest 120 "$bin" selftest --device gpu --fixture "$fixtures/vggt-tiny"
else
    note "selftest: skipped (no vggt-tiny fixture; set DAVGGT_FIXTURES)"
fi
step kernels 150 env DAVGGT_BENCH_QUICK=1 "$bin" bench kernels --device gpu
step model 240 env DAVGGT_BENCH_FRAMES="$frames" "$bin" bench model --device gpu
step model-f16 120 env DAVGGT_BENCH_FRAMES="${frames%%,*}" DAVGGT_BENCH_F16=1 \
    "$bin" bench model --device gpu

{
    echo
    echo "== adapter"
    grep -m3 -E "^(adapter|backend|default adapter)" "$out/info.txt" 2>/dev/null
    echo "== selftest"
    tail -n 30 "$out/selftest.txt" 2>/dev/null
    echo "== kernels"
    grep -E "GFLOP/s|GB/s" "$out/kernels.txt" 2>/dev/null
    echo "== model"
    grep -E "frame\(s\) of|^  (encoder|aggregator|camera head|depth head|point head|total)|frames/s" \
        "$out/model.txt" "$out/model-f16.txt" 2>/dev/null
} >>"$summary"
if [ -n "${CHECK_PEAK_GFLOPS:-}" ]; then
    {
        echo "== share of the adapter's peak ($CHECK_PEAK_GFLOPS GFLOP/s)"
        grep -hE "GFLOP/s" "$out/kernels.txt" 2>/dev/null | awk -v peak="$CHECK_PEAK_GFLOPS" '{
            for (i = 2; i <= NF; i++) if ($i == "GFLOP/s") printf "%6.2f%%  %s\n", 100 * $(i - 1) / peak, $0 }'
    } >>"$summary"
fi
note "done in $(($(date +%s) - start)) s; figures in $summary"
