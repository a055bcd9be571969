#!/usr/bin/env bash
# The README's main command. Until the full pipeline lands (simulate -> train-source -> adapt ->
# eval), it builds everything and runs what already works end to end under runs/demo/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh
bash tools/build.sh -DCOLON3R_BUILD_TESTS=OFF
BIN=${COLON3R_BUILD_DIR:-build}/bin/colon3r
OUT=runs/demo
mkdir -p "$OUT"
"$BIN" help
"$BIN" version
if "$BIN" help example-window >/dev/null 2>&1; then
  "$BIN" example-window --out "$OUT/window"
  echo
  echo "== colon3r metrics --pred $OUT/window/pred.safetensors --gt $OUT/window/gt.safetensors"
  "$BIN" metrics --pred "$OUT/window/pred.safetensors" --gt "$OUT/window/gt.safetensors"
fi
