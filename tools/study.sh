#!/usr/bin/env bash
# The seed study of the CPU configuration (Tables I and II over five seeds with intervals;
# README "Seed study"): simulates the demo data (tools/demo_data.sh) and runs
# `colon3r study --config configs/demo.pbtxt` into runs/study-cpu/, as two processes of one
# thread each over disjoint seeds (the 2-core budget; a study's results depend on its thread
# count, not on how its seeds were spread), then one pass that finds every run done and writes
# study.json, table1.md, table2.md, study.html and plots/.
#   COLON3R_STUDY_CONFIG (configs/demo.pbtxt), COLON3R_STUDY_OUT (runs/study-cpu),
#   COLON3R_STUDY_JOBS (2): processes side by side; COLON3R_SKIP_BUILD=1: use the existing build.
set -euo pipefail
cd "$(dirname "$0")/.."
CONFIG=${COLON3R_STUDY_CONFIG:-configs/demo.pbtxt}
OUT=${COLON3R_STUDY_OUT:-runs/study-cpu}
JOBS=${COLON3R_STUDY_JOBS:-2}
if [ -z "${COLON3R_SKIP_BUILD:-}" ]; then
  bash tools/setup.sh
  bash tools/build.sh -DCOLON3R_BUILD_TESTS=OFF
fi
BIN=${COLON3R_BUILD_DIR:-build}/bin/colon3r
bash tools/demo_data.sh
mkdir -p "$OUT"
t0=$(date +%s)
seeds=$(sed -n 's/^ *seeds: *\[\(.*\)\].*/\1/p' "$CONFIG" | tr -d ' ')
seeds=${COLON3R_STUDY_SEEDS:-${seeds:-0,1,2,3,4}}
IFS=, read -r -a all <<<"$seeds"
pids=()
for ((j = 0; j < JOBS; ++j)); do
  mine=()
  for ((i = j; i < ${#all[@]}; i += JOBS)); do mine+=("${all[$i]}"); done
  [ ${#mine[@]} -gt 0 ] || continue
  list=$(IFS=,; echo "${mine[*]}")
  "$BIN" study --config "$CONFIG" --seeds "$list" --threads 1 --out "$OUT" \
    > "$OUT/job$j.log" 2>&1 &
  pids+=($!)
  echo "study: job $j seeds $list (log $OUT/job$j.log)"
done
rc=0
for p in "${pids[@]}"; do wait "$p" || rc=1; done
if [ "$rc" != 0 ]; then
  echo "study: a job failed; see $OUT/job*.log (started again, the study resumes)" >&2
  exit 1
fi
"$BIN" study --config "$CONFIG" --seeds "$seeds" --threads 1 --out "$OUT" | tee "$OUT/summary.txt"
echo "study: $(( $(date +%s) - t0 )) s; $OUT/study.html"
