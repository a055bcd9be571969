#!/usr/bin/env bash
# Run ON THE GPU MACHINE after tools/gpu/build.sh: the live path's latency with VGGT-1B (random
# weights: the numbers do not depend on them) on the GPU — a simulated in-vivo video played at its
# real frame rate, capture -> windows -> prediction (bf16 aggregator) -> map update — as the
# Markdown table of tools/bench/live_latency, and its JSON under $OUT.
set -euo pipefail
cd "$(dirname "$0")/../.."
BIN=${COLON3R_BUILD_DIR:-build-gpu}/bin
D=${OUT:-/tmp}/live
mkdir -p "$D"
"$BIN/colon3r" simulate --domain invivo --format video --frames ${COLON3R_LIVE_FRAMES:-48} --seed 101 \
  --size 518x392 --out "$D/seq101" >/dev/null
# "precision:window" runs: the official autocast path at 8 and 16 frames, the bf16 path at 8.
for run in ${COLON3R_LIVE_RUNS:-autocast:8 autocast:16 bf16-heads:8}; do
  precision=${run%%:*}; window=${run##*:}
  "$BIN/live_latency" --video "$D/seq101/video.avi" --preset vggt_1b --device cuda \
    --image-size 518 --window "$window" --stride $((window / 2)) --precision "$precision" \
    --json "$D/live-1b-$precision-w$window.json"
done
nvidia-smi --query-gpu=name,memory.used --format=csv,noheader || true
