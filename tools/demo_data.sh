#!/usr/bin/env bash
# The simulated data of the main job (tools/demo.sh) and of the seed study (tools/study.sh), under
# runs/demo/data/ (idempotent: a sequence already written is kept):
#   train/{phantom (C3VD layout), synthetic (SimCol3D layout)}/seq1-3, train/invivo/seq1-4 (video)
#   heldout/{phantom,synthetic,invivo}/seq101, heldout/invivo/seq102    evaluation only
#   validation/invivo/seq201                                             the study's choices only
#   COLON3R_DEMO_SIZE (default 140x112), COLON3R_BUILD_DIR (default build)
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${COLON3R_BUILD_DIR:-build}/bin/colon3r
DATA=runs/demo/data
FRAMES=40
SIZE=${COLON3R_DEMO_SIZE:-140x112}
simulate() {  # domain format split name seed
  local dir="$DATA/$3/$1/$4"
  if [ ! -e "$dir/.done" ]; then
    "$BIN" simulate --domain "$1" --format "$2" --frames $FRAMES --seed "$5" --size $SIZE \
      --out "$dir" $([ "$5" = 1 ] && echo --preview)
    touch "$dir/.done"
  fi
}
for s in 1 2 3; do
  simulate phantom c3vd train "seq$s" $s
  simulate synthetic simcol3d train "seq$s" $s
done
for s in 1 2 3 4; do simulate invivo video train "seq$s" $s; done
simulate phantom c3vd heldout seq101 101
simulate synthetic simcol3d heldout seq101 101
simulate invivo video heldout seq101 101
simulate invivo video heldout seq102 102
simulate invivo video validation seq201 201
