#!/usr/bin/env bash
# The README's main command: on a fresh machine it sets up, builds, simulates source (phantom in
# C3VD layout, synthetic in SimCol3D layout) and target (in-vivo video) colonoscopy, trains a tiny
# VGGT from scratch on the source (stage 1), continues source-only (the fine-tuned baseline) and
# adapts to the target with Colon3R (stage 2), evaluates both on held-out source and held-out
# target windows (the simulated target has ground truth, which the adaptation never sees), and
# prints one comparison table. Everything lands under runs/demo/.
#
#   bash tools/demo.sh                    # the 2-core CPU budget (configs/demo.pbtxt)
#   COLON3R_DEMO_CONFIG=configs/demo_gpu.pbtxt COLON3R_DEMO_SIZE=280x224 bash tools/demo.sh
#                                         # the longer GPU preset (a CUDA build)
#   COLON3R_SKIP_BUILD=1 COLON3R_DEMO_SEED=1 bash tools/demo.sh
#                                         # the same data, another model / sampling seed; its
#                                         # runs land under runs/demo-seed1/
set -euo pipefail
cd "$(dirname "$0")/.."
CONFIG=${COLON3R_DEMO_CONFIG:-configs/demo.pbtxt}
DATA=runs/demo/data
OUT=runs/demo
if [ -n "${COLON3R_DEMO_SEED:-}" ]; then
  OUT=runs/demo-seed$COLON3R_DEMO_SEED
  mkdir -p "$OUT"
  sed -e "s/^seed: .*/seed: $COLON3R_DEMO_SEED/" -e "s|dir: \"runs/demo\"|dir: \"$OUT\"|" \
    "$CONFIG" > "$OUT/config.pbtxt"
  if ! grep -qx "seed: $COLON3R_DEMO_SEED" "$OUT/config.pbtxt" ||
     ! grep -q "dir: \"$OUT\"" "$OUT/config.pbtxt"; then
    echo "demo: $CONFIG needs a top-level 'seed:' line and run { dir: \"runs/demo\" } for COLON3R_DEMO_SEED" >&2
    exit 2
  fi
  CONFIG=$OUT/config.pbtxt
fi
if [ -z "${COLON3R_SKIP_BUILD:-}" ]; then
  bash tools/setup.sh
  bash tools/build.sh -DCOLON3R_BUILD_TESTS=OFF
fi
BIN=${COLON3R_BUILD_DIR:-build}/bin/colon3r
t0=$(date +%s)
echo "== simulating source (phantom, synthetic) and target (invivo) data under $DATA"
bash tools/demo_data.sh
t1=$(date +%s)

echo "== stage 1: colon3r train-source --config $CONFIG"
"$BIN" train-source --config "$CONFIG"
# Stage 2 runs as DDS services (ingest, teacher, reliability, student, gate) supervised by
# `colon3r launch`, lockstep: the same result as `colon3r adapt`, bit for bit.
echo "== baseline: colon3r launch --config $CONFIG --adapt-mode source_only (ingest + student)"
"$BIN" launch --config "$CONFIG" --adapt-mode source_only
echo "== Colon3R: colon3r launch --config $CONFIG --adapt-mode colon3r (the five services + mapper)"
echo "   dashboard: http://127.0.0.1:8765/ while it runs (URL in $OUT/dashboard.url)"
"$BIN" launch --config "$CONFIG" --adapt-mode colon3r
t2=$(date +%s)

echo "== evaluation on held-out windows"
rows=()
for ckpt in theta0 source_only colon3r; do
  for set in "phantom c3vd" "synthetic simcol3d" "invivo video"; do
    read -r domain format <<<"$set"
    report="$OUT/reports/$ckpt/$domain"
    "$BIN" eval --checkpoint "$OUT/checkpoints/$ckpt.safetensors" \
      --data "$DATA/heldout/$domain" --format "$format" --out "$report" >/dev/null
    rows+=(--row "$ckpt/$domain=$report/metrics.json")
  done
done
echo "== maps of the held-out target sequences: colon3r reconstruct + colon3r eval-map"
for ckpt in source_only colon3r; do
  "$BIN" reconstruct --checkpoint "$OUT/checkpoints/$ckpt.safetensors" --config "$CONFIG" \
    --data "$DATA/heldout/invivo" --format video --out "$OUT/maps/$ckpt" >/dev/null
  "$BIN" eval-map --map "$OUT/maps/$ckpt" --data "$DATA/heldout/invivo" --format video \
    > "$OUT/maps/$ckpt/quality.md"
done
ln -sfn maps/colon3r/seq101 "$OUT/map"
t3=$(date +%s)
"$BIN" compare "${rows[@]}" | tee "$OUT/table.md"
for ckpt in source_only colon3r; do
  echo
  echo "map quality, $ckpt (held-out in-vivo sequences):"
  cat "$OUT/maps/$ckpt/quality.md"
done
echo
echo "simulate $((t1 - t0)) s, train $((t2 - t1)) s, eval $((t3 - t2)) s, total $((t3 - t0)) s"
echo "checkpoints: $OUT/checkpoints/{theta0,source_only,colon3r}.safetensors"
echo "gate log:    $OUT/logs/colon3r.jsonl (decisions: $OUT/logs/colon3r.gate.jsonl)"
echo "services:    $OUT/services.json, logs under $OUT/logs/services/"
echo "reports:     $OUT/reports/<checkpoint>/<domain>/report.html"
echo "map:         $OUT/map/ (map.ply, map.glb, map.png, trajectory.txt), every map under $OUT/maps/"
echo "live map:    $OUT/maps/live-<mode>/ (colon3r-mapper during stage 2)"
