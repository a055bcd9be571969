#!/usr/bin/env bash
# The README's main command. Until the full pipeline lands (train-source -> adapt -> eval), it
# builds everything and runs what already works end to end, leaving its files under runs/demo/:
# simulated data of each domain (with preview.png contact sheets) and a metrics example.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup.sh
bash tools/build.sh -DCOLON3R_BUILD_TESTS=OFF
BIN=${COLON3R_BUILD_DIR:-build}/bin/colon3r
OUT=runs/demo
mkdir -p "$OUT"
"$BIN" help
"$BIN" version
# The simulator's three domains, each in its real on-disk format, with a contact sheet.
for spec in "phantom c3vd" "synthetic simcol3d" "invivo video"; do
  set -- $spec
  echo
  echo "== colon3r simulate --domain $1 --format $2 --frames 8 --size 140x112 --preview"
  "$BIN" simulate --domain "$1" --format "$2" --frames 8 --seed 0 --size 140x112 \
    --out "$OUT/data/$1" --preview
  "$BIN" inspect "$OUT/data/$1" --format "$2"
done
if "$BIN" help example-window >/dev/null 2>&1; then
  "$BIN" example-window --out "$OUT/window"
  echo
  echo "== colon3r metrics --pred $OUT/window/pred.safetensors --gt $OUT/window/gt.safetensors"
  "$BIN" metrics --pred "$OUT/window/pred.safetensors" --gt "$OUT/window/gt.safetensors"
fi
