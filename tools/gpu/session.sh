#!/usr/bin/env bash
# Run ON THE GPU MACHINE: everything pending in one device call, under a deadline. Builds the
# binaries the probes need (tools/gpu/build.sh, no ctest), then runs each step in turn with the
# time that is left (a step that overruns is killed, the next one still runs), so one call always
# brings back what it could measure. Logs and tables land under $OUT/<step>.
#   COLON3R_SESSION_STEPS  steps in order (default: "gtest predict heads reliability update": the
#       GPU tests, the forward with attention auto, then with the heads on three streams, the
#       reliability and the update with their operator census):
#       gtest = the GPU tests of model_test named by COLON3R_SESSION_GTEST (default
#       *Cuda*:*Fused*:*Concurrent*: bf16 paths, the NHWC resize kernel, graph replay, cuDNN / auto attention, the
#       concurrent heads, the fused kernel against the operator path), then of tensor_test (the
#       stream fork / join, the census) and of reliability_test (the CUDA reliability, the
#       one-pass pixel-term kernel);
#       probe = tools/gpu/services_probe.sh; paper = the GPU test of configs/paper.pbtxt (three
#       updates at 518 px, time and peak memory);
#       profile = Kineto traces of the 8-frame VGGT-1B forward (fused kernel on and off:
#       COLON3R_PROFILE_FUSED; "none" traces only the reliability) and of the reliability of one
#       8-frame 518 x 518 window (tools/bench/vggt_profile, built in this step, its build allowed
#       to fail alone) summarised per kernel family (tools/gpu/trace_summary.py);
#       any other = that part of tools/gpu/bench.sh (predict, heads, split, update, reliability,
#       ceiling).
#       Only the binaries the steps need are built (the services for probe, integration_test for
#       paper). When the gtest step fails, the later steps run without the fast path whose test
#       failed (COLON3R_FUSED_QK_NORM_ROPE=off, COLON3R_CONCURRENT_HEADS=off,
#       COLON3R_FUSED_RELIABILITY=off, COLON3R_CHANNELS_LAST_HEADS=off).
#   COLON3R_SESSION_S      seconds for the whole call (default 570: the device's 600 s less margin);
#       each step also has its own cap (gtest 90 s, probe 170 s, paper 240 s, others 200 s)
set -uo pipefail
cd "$(dirname "$0")/../.." || exit 1
t0=$(date +%s)
budget=${COLON3R_SESSION_S:-570}
# The device brings back at most 8 files from $OUT, and the reply only the last 12,000 characters
# of output: the steps write under a work folder, the whole output goes to $OUT/session.md as it
# is printed, and on exit the work folder travels as one archive, $OUT/session.tgz (checkpoints and
# files over 4 MiB left out).
FINAL=${OUT:-/tmp/colon3r-session}
OUT=$(mktemp -d /tmp/colon3r-session-work.XXXXXX)
mkdir -p "$FINAL"
exec > >(tee "$FINAL/session.md") 2>&1
pack() {
  find "$OUT" \( -name '*.safetensors' -o -size +4M \) -delete 2>/dev/null || true
  tar czf "$FINAL/session.tgz" -C "$OUT" . 2>/dev/null || true
}
trap pack EXIT
L=$PWD/.deps/root/usr/lib/x86_64-linux-gnu
STEPS=${COLON3R_SESSION_STEPS:-gtest predict heads reliability update}
# Only what the steps run is built (the whole tree took 378 s of a 600 s call on an H100 host).
targets="colon3r model_test tensor_test reliability_test adaptation_test"
case " $STEPS " in *" probe "*)
  targets="$targets colon3r-ingest colon3r-teacher colon3r-reliability colon3r-student colon3r-gate colon3r-mapper" ;;
esac
case " $STEPS " in *" paper "*) targets="$targets integration_test" ;; esac
COLON3R_GPU_CTEST=0 COLON3R_GPU_TARGETS="${COLON3R_GPU_TARGETS:-$targets}" \
  bash tools/gpu/build.sh > "$OUT/build.log" 2>&1 || { echo "gpu/session: build failed"; tail -40 "$OUT/build.log"; exit 1; }
tail -1 "$OUT/build.log"
export LD_LIBRARY_PATH=$L:$L/blas:$L/lapack:$PWD/.deps/protobuf/usr/lib/x86_64-linux-gnu${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}
export PATH=$PWD/.deps/root/usr/bin:$PATH
for step in $STEPS; do
  left=$(( budget - ($(date +%s) - t0) ))
  if [ "$left" -lt 20 ]; then echo "gpu/session: $step not run (no time left)"; continue; fi
  # Each step's cap, so that a slow one leaves the later ones their turn.
  case "$step" in
    gtest) cap=150 ;; probe) cap=170 ;; paper) cap=240 ;; *) cap=200 ;;
  esac
  [ "$left" -gt "$cap" ] && left=$cap
  mkdir -p "$OUT/$step"
  s=$(date +%s)
  if [ "$step" = gtest ]; then
    B=${COLON3R_BUILD_DIR:-build-gpu}/tests
    # model_test's GPU tests, the training graphs' (alone: a crash there must not take the
    # others), then tensor_test's (the stream fork / join, the operator census, the trace) and
    # reliability_test's, each run whatever the one before gave; rc is the first failure's.
    rc_all=0
    gt() {  # binary, filter: appends to the step's table and log; a binary not built is skipped
      [ -x "$B/$2" ] || { echo "gpu/session: $2 not built (COLON3R_GPU_TARGETS): skipped" >> "$OUT/$step/table.md"; return 0; }
      timeout -k 5 "$1" "$B/$2" --gtest_filter="$3" --gtest_brief=1 \
        >> "$OUT/$step/table.md" 2>> "$OUT/$step/stderr.log" || { r=$?; [ "$rc_all" = 0 ] && rc_all=$r; }
    }
    : > "$OUT/$step/table.md"
    gt "$left" model_test "${COLON3R_SESSION_GTEST:-*Cuda*:*Fused*:*Concurrent*}:-*TrainingGraph*"
    gt 60 model_test '*TrainingGraph*'
    gt 60 tensor_test 'RunConcurrently.*:ForkedWork.*:OpCensus.*:KinetoTrace.*:DeferredReads.*:UploadAsync.*'
    gt 60 reliability_test '*Cuda*:*Fused*'
    gt 90 adaptation_test '*Cuda*'
    (exit "$rc_all")
  elif [ "$step" = profile ]; then
    B=${COLON3R_BUILD_DIR:-build-gpu}
    {
      timeout -k 5 "$left" cmake --build "$B" --target vggt_profile > "$OUT/$step/build.log" 2>&1 &&
        { for f in $(case "${COLON3R_FUSED_QK_NORM_ROPE:-on}" in off|0) echo off ;; *) echo "${COLON3R_PROFILE_FUSED:-on off}" ;; esac); do
          [ "$f" = none ] && continue
          timeout -k 5 "$left" "$B/bin/vggt_profile" --frames 8 --fused "$f" --out "/tmp/trace-$f.json" &&
            echo "### 8 frames, bf16-heads, fused q/k norm + RoPE $f" && echo &&
            python3 tools/gpu/trace_summary.py "/tmp/trace-$f.json" 2 --top 20 && echo
        done; true; } &&
        timeout -k 5 "$left" "$B/bin/vggt_profile" --workload reliability --frames 8 --size 518 \
          --repeat 3 --out /tmp/trace-reliability.json &&
          echo "### reliability of one 8-frame 518 x 518 window (56 pairs), per run" && echo &&
          python3 tools/gpu/trace_summary.py /tmp/trace-reliability.json 3 --top 25
    } > "$OUT/$step/table.md" 2> "$OUT/$step/stderr.log"
    tail -20 "$OUT/$step/build.log" >> "$OUT/$step/stderr.log"
  elif [ "$step" = probe ]; then
    OUT="$OUT/$step" timeout -k 5 "$left" bash tools/gpu/services_probe.sh > "$OUT/$step/table.md" 2> "$OUT/$step/stderr.log"
  elif [ "$step" = paper ]; then
    timeout -k 5 "$left" "${COLON3R_BUILD_DIR:-build-gpu}/tests/integration_test" \
      --gtest_filter='PaperConfigGpu.*' > "$OUT/$step/table.md" 2> "$OUT/$step/stderr.log"
  else
    OUT="$OUT/$step" COLON3R_BENCH_PARTS=$step timeout -k 5 "$left" bash tools/gpu/bench.sh > "$OUT/$step/table.md" 2> "$OUT/$step/stderr.log"
  fi
  rc=$?
  echo "gpu/session: $step rc=$rc in $(( $(date +%s) - s )) s"
  # A fast path failing its tests must not take the later measurements with it: they run without
  # it (every process of a run inherits the switch): the fused kernel off when a fused test
  # failed, the heads one after the other when a stream test failed, both when unsure.
  if [ "$step" = gtest ] && [ "$rc" != 0 ]; then
    failed=$(grep '^\[  FAILED  \]' "$OUT/$step/table.md" || true)
    if [ -z "$failed" ] || echo "$failed" | grep -q 'FusedQkNormRope'; then export COLON3R_FUSED_QK_NORM_ROPE=off; fi
    if [ -z "$failed" ] || echo "$failed" | grep -q 'ConcurrentHeads\|RunConcurrently'; then export COLON3R_CONCURRENT_HEADS=off; fi
    if [ -z "$failed" ] || echo "$failed" | grep -q 'FusedPixelTerms'; then export COLON3R_FUSED_RELIABILITY=off; fi
    if [ -z "$failed" ] || echo "$failed" | grep -q 'ChannelsLast'; then export COLON3R_CHANNELS_LAST_HEADS=off; fi
    if [ -z "$failed" ] || echo "$failed" | grep -q 'CudaUpsample'; then export COLON3R_FAST_UPSAMPLE=off; fi
    if [ -z "$failed" ] || echo "$failed" | grep -q 'FoldedLayerScale'; then export COLON3R_FOLD_LAYER_SCALE=off; fi
    if [ -z "$failed" ] || echo "$failed" | grep -q 'CudaEpilogue'; then export COLON3R_FUSED_HEAD_EPILOGUE=off; fi
    # (bf16-heads' bound test is about run.precision, which no switch turns off: its failure is
    # reported, not fallen back from.)
    if [ -z "$failed" ] || echo "$failed" | grep -q 'ConcurrentTrainingHeads\|RunConcurrently'; then export COLON3R_CONCURRENT_TRAINING_HEADS=off; fi
    if [ -z "$failed" ] || echo "$failed" | grep -v 'Bf16Heads\|ConcurrentTrainingHeads' | grep -q 'TrainingGraph'; then export COLON3R_CUDA_GRAPH_TRAINING=off; fi
    if [ -z "$failed" ] || echo "$failed" | grep -q 'SourceGraph\|CudaGraphTrainingSteps'; then export COLON3R_CUDA_GRAPH_SOURCE_LOSSES=off; fi
    if [ -z "$failed" ] || echo "$failed" | grep -q 'TeacherScorer'; then export COLON3R_CUDA_GRAPH_RELIABILITY=off; fi
    if [ -z "$failed" ] || echo "$failed" | grep -q 'Overlapped\|ForkedWork'; then export COLON3R_OVERLAP_TEACHER=off; fi
    echo "gpu/session: gtest failed: the later steps run with COLON3R_FUSED_QK_NORM_ROPE=${COLON3R_FUSED_QK_NORM_ROPE:-on} COLON3R_CONCURRENT_HEADS=${COLON3R_CONCURRENT_HEADS:-on} COLON3R_FUSED_RELIABILITY=${COLON3R_FUSED_RELIABILITY:-on} COLON3R_CHANNELS_LAST_HEADS=${COLON3R_CHANNELS_LAST_HEADS:-on} COLON3R_CUDA_GRAPH_TRAINING=${COLON3R_CUDA_GRAPH_TRAINING:-on} COLON3R_CUDA_GRAPH_SOURCE_LOSSES=${COLON3R_CUDA_GRAPH_SOURCE_LOSSES:-on} COLON3R_CUDA_GRAPH_RELIABILITY=${COLON3R_CUDA_GRAPH_RELIABILITY:-on} COLON3R_OVERLAP_TEACHER=${COLON3R_OVERLAP_TEACHER:-on} COLON3R_CONCURRENT_TRAINING_HEADS=${COLON3R_CONCURRENT_TRAINING_HEADS:-on} COLON3R_FAST_UPSAMPLE=${COLON3R_FAST_UPSAMPLE:-on} COLON3R_FOLD_LAYER_SCALE=${COLON3R_FOLD_LAYER_SCALE:-on} COLON3R_FUSED_HEAD_EPILOGUE=${COLON3R_FUSED_HEAD_EPILOGUE:-on}"
  fi
  cat "$OUT/$step/table.md"; tail -5 "$OUT/$step/stderr.log"
done
echo "gpu/session: total $(( $(date +%s) - t0 )) s"
