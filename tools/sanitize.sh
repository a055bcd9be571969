#!/usr/bin/env bash
# ASan + UBSan run of the unit tests of the libraries that parse outside input (core: configs,
# safetensors, state files; data: images, AVI, C3VD, SimCol3D, video folders; transport: DDS
# messages, snapshots) and of the fuzz replay, in a clang-14 build (${COLON3R_FUZZ_BUILD_DIR:-
# build-fuzz}, shared with tools/fuzz.sh). Why these: they hold every parser of issue 14, they do
# not need LibTorch kernels to be instrumented (LibTorch is Debian's, uninstrumented), and the
# three build in a few minutes on 2 cores; the model / training / pipeline binaries would double
# the CI time for code that reads no outside bytes. Any sanitizer report fails the test that
# triggered it (-fno-sanitize-recover=all; LeakSanitizer on).
#
# Then a TSan build (${COLON3R_TSAN_BUILD_DIR:-build-tsan}) runs the tests of the threaded code
# that has no LibTorch model inside: transport (waitsets, guard conditions, loans returned on
# other threads, the snapshot assembler, peer processes) and data (live capture thread, bounded
# frame queue, windower). The services' own binaries link the whole model stack; under TSan they
# would double the CI time, and their threading is the transport's. tools/tsan.supp names the
# uninstrumented libraries (Cyclone DDS, LibTorch) whose internal synchronisation TSan cannot see.
#
#   tools/sanitize.sh [--configure-only | --asan-only | --tsan-only]
set -euo pipefail
cd "$(dirname "$0")/.."
B=${COLON3R_FUZZ_BUILD_DIR:-build-fuzz}
T=${COLON3R_TSAN_BUILD_DIR:-build-tsan}
configure() {  # dir sanitizers extra-flags...
  local dir=$1 san=$2
  shift 2
  [ -f "$dir/build.ninja" ] && return 0
  mkdir -p "$dir"
  CC=clang-14 CXX=clang++-14 cmake -S . -B "$dir" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    -DCOLON3R_SANITIZE="$san" -DCOLON3R_BUILD_TESTS=ON -DCOLON3R_CUDA=OFF -DCOLON3R_WERROR=OFF \
    "$@" > "$dir/configure.log" 2>&1 || { cat "$dir/configure.log"; exit 1; }
}
if [ "${1:-}" != --tsan-only ]; then
  configure "$B" address,undefined -DCOLON3R_FUZZ=ON
  [ "${1:-}" = --configure-only ] && exit 0
  ninja -C "$B" core_test data_test transport_test fuzz_replay
  # OpenCV's GStreamer and gPhoto2 capture backends probe USB devices when a video is opened and
  # keep what they allocate (tools/lsan.supp); the tests need neither backend.
  OPENCV_VIDEOIO_PRIORITY_GSTREAMER=0 OPENCV_VIDEOIO_PRIORITY_GPHOTO2=0 \
  ASAN_OPTIONS=detect_leaks=1:strict_string_checks=1 LSAN_OPTIONS="suppressions=$PWD/tools/lsan.supp" \
  UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    ctest --test-dir "$B" --output-on-failure -j "$(nproc)" --timeout 900 -R '^(core|data|transport|fuzz)\.'
fi
if [ "${1:-}" != --asan-only ]; then
  configure "$T" thread
  ninja -C "$T" data_test transport_test
  OPENCV_VIDEOIO_PRIORITY_GSTREAMER=0 OPENCV_VIDEOIO_PRIORITY_GPHOTO2=0 \
  TSAN_OPTIONS="halt_on_error=1 second_deadlock_stack=1 suppressions=$PWD/tools/tsan.supp" \
    ctest --test-dir "$T" --output-on-failure -j "$(nproc)" --timeout 900 -R '^(data|transport)\.'
fi
