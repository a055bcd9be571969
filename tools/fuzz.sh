#!/usr/bin/env bash
# The parsers' fuzz targets (tests/fuzz) under libFuzzer + ASan + UBSan, each for a bounded time,
# from the seeds our writers make plus the committed regression files; prints per target the
# executions, the coverage reached (libFuzzer's edge counter "cov" and feature counter "ft") and
# the findings. New crashing inputs land in $B/fuzz-artifacts/: reproduce one with
# `$B/bin/fuzz_<target> FILE`, fix the parser, and commit the file under
# tests/fuzz/regressions/<target>/ (the ordinary build replays it in ctest).
#
#   tools/fuzz.sh [SECONDS_PER_TARGET (default 60)] [TARGET... | parsers | stack]
#       (default: every target) parsers = the targets of outside files and messages, built with
#       core, data and transport only; stack = state_file and service_inputs, which link the model
#       stack (adaptation, the services' runtime) and so need its clang build (~15 min on 2 cores)
#
# Builds with clang-14 in ${COLON3R_FUZZ_BUILD_DIR:-build-fuzz} (the same tree the sanitizer run
# of tools/sanitize.sh uses). Exit status 1 when any target found a crash, leak or timeout.
set -euo pipefail
cd "$(dirname "$0")/.."
B=${COLON3R_FUZZ_BUILD_DIR:-build-fuzz}
SECONDS_PER_TARGET=${1:-60}
shift || true
TARGETS=("$@")
PARSERS=(safetensors image avi c3vd simcol3d config dds_messages)
STACK=(state_file service_inputs)
case "${TARGETS[*]:-}" in
  "") TARGETS=("${PARSERS[@]}" "${STACK[@]}") ;;
  parsers) TARGETS=("${PARSERS[@]}") ;;
  stack) TARGETS=("${STACK[@]}") ;;
esac
replays=()  # the replay binaries that write the requested targets' seeds (tests/fuzz/CMakeLists.txt)
for t in "${TARGETS[@]}"; do
  if printf '%s\n' "${STACK[@]}" | grep -qx "$t"; then r=fuzz_replay_stack; else r=fuzz_replay; fi
  printf '%s\n' "${replays[@]:-}" | grep -qx "$r" || replays+=("$r")
done

bash tools/sanitize.sh --configure-only
ninja -C "$B" "${replays[@]}" $(printf 'fuzz_%s ' "${TARGETS[@]}")
rm -rf "$B/fuzz-seeds" "$B/fuzz-artifacts"
mkdir -p "$B/fuzz-artifacts" "$B/fuzz-logs"
for r in "${replays[@]}"; do "$B/tests/$r" --write-seeds "$B/fuzz-seeds"; done
echo "| target | seconds | executions | exec/s | coverage (cov) | features (ft) | corpus | findings |"
echo "|---|---|---|---|---|---|---|---|"
found=0
for t in "${TARGETS[@]}"; do
  corpus="$B/fuzz-corpus/$t"
  mkdir -p "$corpus"
  log="$B/fuzz-logs/$t.log"
  dirs=("$corpus" "$B/fuzz-seeds/$t")
  [ -d "tests/fuzz/regressions/$t" ] && dirs+=("tests/fuzz/regressions/$t")
  set +e
  ASAN_OPTIONS=detect_leaks=1:allocator_may_return_null=1 UBSAN_OPTIONS=print_stacktrace=1 \
    COLON3R_LOG_LEVEL=off "$B/bin/fuzz_$t" -max_total_time="$SECONDS_PER_TARGET" \
    -print_final_stats=1 -rss_limit_mb=2048 -malloc_limit_mb=1024 -timeout=10 -max_len=65536 \
    -artifact_prefix="$B/fuzz-artifacts/$t-" "${dirs[@]}" > "$log" 2>&1
  set -e
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | awk '{print $2}' | tail -1 || true)
  rate=$(grep -o 'stat::average_exec_per_sec: *[0-9]*' "$log" | awk '{print $2}' | tail -1 || true)
  cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | awk '{print $2}' || true)
  ft=$(grep -o 'ft: [0-9]*' "$log" | tail -1 | awk '{print $2}' || true)
  n=$(grep -o 'corp: [0-9]*' "$log" | tail -1 | awk '{print $2}' || true)
  finds=$(find "$B/fuzz-artifacts" -name "$t-*" | wc -l)
  found=$((found + finds))
  echo "| $t | $SECONDS_PER_TARGET | ${execs:-?} | ${rate:-?} | ${cov:-?} | ${ft:-?} | ${n:-?} | $finds |"
done
if [ "$found" -gt 0 ]; then
  echo "fuzz: $found finding(s) in $B/fuzz-artifacts (logs in $B/fuzz-logs):" >&2
  ls "$B/fuzz-artifacts" >&2
  exit 1
fi
