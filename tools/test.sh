#!/usr/bin/env bash
# The README's test command: set-up (apt), configure, build with warnings as errors, run ctest.
set -euo pipefail
cd "$(dirname "$0")/.."
start=$(date +%s)
bash tools/setup.sh
if command -v ccache >/dev/null; then ccache -z >/dev/null || true; fi
bash tools/build.sh -DCOLON3R_WERROR=ON -DCOLON3R_BUILD_TESTS=ON -DCOLON3R_CUDA=AUTO
built=$(date +%s)
ctest --test-dir "${COLON3R_BUILD_DIR:-build}" --output-on-failure -j "$(nproc)" --timeout 900
end=$(date +%s)
echo "test.sh: set-up + build $((built - start)) s, tests $((end - built)) s, total $((end - start)) s"
