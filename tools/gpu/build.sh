#!/usr/bin/env bash
# Run ON THE GPU MACHINE (Ubuntu 24.04, LibTorch 2.x + CUDA inside its Python torch package, no
# Cyclone DDS / OpenCV / GoogleTest / package registry). Unpacks the carried Debian packages of .debs/
# (see tools/gpu/pack.sh) into .deps/root, configures with CUDA on against the Python
# torch's LibTorch, builds, and runs ctest. Timings go to stdout and, when $OUT is set, to
# $OUT/gpu-build.txt.
set -euo pipefail
cd "$(dirname "$0")/../.."
ROOT=$PWD/.deps/root
PROTO_ROOT=$PWD/.deps/protobuf
BUILD_DIR=${COLON3R_BUILD_DIR:-build-gpu}
t0=$(date +%s)

mkdir -p "$ROOT" "$PROTO_ROOT"
for f in .debs/*.deb; do
  case "$(basename "$f")" in
    *protobuf*|*protoc*) dpkg -x "$f" "$PROTO_ROOT" ;;
    *) dpkg -x "$f" "$ROOT" ;;
  esac
done
# Fallback runtime libraries: unpacked only when the machine lacks one of their sonames, so the
# system's (newer) copies stay in use where they exist.
SYSTEM_LIBS=$(ldconfig -p | awk '{print $1}')
used=()
for f in .debs/fallback/*.deb; do
  [ -e "$f" ] || continue
  stage=$(mktemp -d)
  dpkg -x "$f" "$stage"
  missing=0
  while IFS= read -r lib; do
    grep -qxF "$(basename "$lib")" <<<"$SYSTEM_LIBS" || missing=1
  done < <(find "$stage" -name 'lib*.so.*' \( -type f -o -type l \) | grep -E '\.so\.[0-9]+$')
  if [ "$missing" = 1 ]; then
    cp -a "$stage"/. "$ROOT"/
    used+=("$(basename "$f" | cut -d_ -f1)")
  fi
  rm -rf "$stage"
done
echo "gpu/build: fallback libraries unpacked: ${used[*]:-none}"
LIBDIR=$ROOT/usr/lib/x86_64-linux-gnu
# zlib1g-dev's libz.so points at Debian's exact libz.so.1.2.13: point it at the system's libz.
system_libz=$(ldconfig -p | awk '$1 == "libz.so.1" && /x86-64/ {print $NF; exit}')
if [ -n "$system_libz" ] && [ -L "$LIBDIR/libz.so" ] && [ ! -e "$LIBDIR/libz.so" ]; then
  ln -sf "$system_libz" "$LIBDIR/libz.so"
fi
# BLAS / LAPACK (needed by libopencv_core) live in alternatives folders when unpacked by hand.
export LD_LIBRARY_PATH=$LIBDIR:$LIBDIR/blas:$LIBDIR/lapack${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}
export PATH=$ROOT/usr/bin:$PATH
# Debian's multiarch headers (dds/features.h of cyclonedds-dev) are not under usr/include.
export CPATH=$ROOT/usr/include/x86_64-linux-gnu${CPATH:+:$CPATH}

PREFIX="$ROOT/usr"
if ! command -v protoc >/dev/null || ! [ -f /usr/include/google/protobuf/message.h ]; then
  echo "gpu/build: no system protobuf: using the carried Debian protobuf 3.21"
  PREFIX="$PREFIX;$PROTO_ROOT/usr"
  export PATH=$PROTO_ROOT/usr/bin:$PATH
  export LD_LIBRARY_PATH=$PROTO_ROOT/usr/lib/x86_64-linux-gnu:$LD_LIBRARY_PATH
fi

TORCH_PREFIX=$(python3 -c 'import torch; print(torch.utils.cmake_prefix_path)')
TORCH_VERSION=$(python3 -c 'import torch; print(torch.__version__)')
echo "gpu/build: torch $TORCH_VERSION at $TORCH_PREFIX; nvcc $(nvcc --version | tail -1)"
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader || true

t1=$(date +%s)
cmake -S . -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_PREFIX_PATH="$TORCH_PREFIX;$PREFIX" \
  -DCOLON3R_CUDA=ON -DCOLON3R_BUILD_TESTS=ON "$@"
t2=$(date +%s)
# COLON3R_GPU_TARGETS="colon3r model_test": only those targets (and what they need).
targets=()
for t in ${COLON3R_GPU_TARGETS:-}; do targets+=(--target "$t"); done
cmake --build "$BUILD_DIR" -j "$(nproc)" "${targets[@]}" -- -k 0  # every compile error at once
if [ -n "${COLON3R_GPU_BENCH:-}" ] && [ -n "${OUT:-}" ]; then
  "$BUILD_DIR/bin/colon3r" bench-predict $COLON3R_GPU_BENCH --json "$OUT/bench-predict.json" | tee "$OUT/bench-predict.md" || true
fi
t3=$(date +%s)
rc=0
if [ "${COLON3R_GPU_CTEST:-1}" != 0 ]; then  # COLON3R_GPU_CTEST=0: build only (probes follow)
  set +e
  ctest --test-dir "$BUILD_DIR" --output-on-failure -j "$(nproc)" --timeout 600
  rc=$?
  set -e
fi
t4=$(date +%s)
report="gpu/build: unpack $((t1 - t0)) s, configure $((t2 - t1)) s, build $((t3 - t2)) s on $(nproc) cores, ctest $((t4 - t3)) s (rc=$rc)"
echo "$report"
if [ -n "${OUT:-}" ]; then echo "$report" > "$OUT/gpu-build.txt"; fi
exit $rc
