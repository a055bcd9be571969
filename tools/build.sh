#!/usr/bin/env bash
# Configures and builds the tree into build/ (or $COLON3R_BUILD_DIR). Extra args go to cmake.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR=${COLON3R_BUILD_DIR:-build}
JOBS=${COLON3R_JOBS:-$(nproc)}
cmake -S . -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo "$@"
cmake --build "$BUILD_DIR" -j "$JOBS"
