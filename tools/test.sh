#!/usr/bin/env bash
# The README's test command: set-up (apt), configure, build with warnings as errors, run ctest;
# then the ASan + UBSan run (tools/sanitize.sh --asan-only), a bounded libFuzzer run of every
# parser (tools/fuzz.sh, COLON3R_FUZZ_SECONDS per target), the TSan run of the threaded data and
# transport code (tools/sanitize.sh --tsan-only) and, budget permitting, the libFuzzer run of the
# state-file and service-input targets. COLON3R_SANITIZERS=0 skips all three (a quick
# local loop; CI runs them); COLON3R_TSAN=0 skips only the TSan run.
set -euo pipefail
cd "$(dirname "$0")/.."
start=$(date +%s)
bash tools/setup.sh
if command -v ccache >/dev/null; then ccache -z >/dev/null || true; fi
bash tools/build.sh -DCOLON3R_WERROR=ON -DCOLON3R_BUILD_TESTS=ON -DCOLON3R_CUDA=AUTO
built=$(date +%s)
ctest --test-dir "${COLON3R_BUILD_DIR:-build}" --output-on-failure -j "$(nproc)" --timeout 900
tested=$(date +%s)
if [ "${COLON3R_SANITIZERS:-1}" != 0 ]; then
  bash tools/sanitize.sh --asan-only
  bash tools/fuzz.sh "${COLON3R_FUZZ_SECONDS:-20}" parsers
  # The TSan stage (a clang build of its own, about 15 min, and 4 min of tests) runs when the
  # 90-minute CI budget still has room for it: skipped, and said so, after COLON3R_TSAN_AFTER_S
  # (default 3600 s) of the run.
  used=$(( $(date +%s) - start ))
  if [ "${COLON3R_TSAN:-1}" = 0 ]; then
    :
  elif [ "$used" -gt "${COLON3R_TSAN_AFTER_S:-3600}" ]; then
    echo "test.sh: TSan stage skipped: ${used} s used, more than COLON3R_TSAN_AFTER_S=${COLON3R_TSAN_AFTER_S:-3600}"
  else
    bash tools/sanitize.sh --tsan-only
  fi
  # The two fuzz targets that link the model stack (state files, the services' JSON inputs) need
  # its clang build (about 15 min): last, and only while the budget has room for it (their seeds
  # and regression files are replayed by the ordinary ctest run above in any case).
  used=$(( $(date +%s) - start ))
  if [ "$used" -gt "${COLON3R_FUZZ_STACK_AFTER_S:-3600}" ]; then
    echo "test.sh: fuzzing of state_file / service_inputs skipped: ${used} s used, more than COLON3R_FUZZ_STACK_AFTER_S=${COLON3R_FUZZ_STACK_AFTER_S:-3600}"
  else
    bash tools/fuzz.sh "${COLON3R_FUZZ_SECONDS:-20}" stack
  fi
fi
end=$(date +%s)
echo "test.sh: set-up + build $((built - start)) s, tests $((tested - built)) s," \
  "sanitizers + fuzzing $((end - tested)) s, total $((end - start)) s"
