#!/usr/bin/env bash
# Installs every Debian package Colon3R builds, tests or runs with. Idempotent: safe to re-run.
set -euo pipefail

PACKAGES=(
  build-essential cmake ninja-build ccache pkg-config git
  libtorch-dev            # LibTorch 1.13 (CPU)
  libgloo-dev             # headers of the Gloo collectives inside LibTorch (data-parallel student)
  libeigen3-dev           # small fixed-size geometry
  libprotobuf-dev protobuf-compiler  # configuration schemas
  libspdlog-dev libfmt-dev           # logging
  nlohmann-json3-dev      # safetensors headers, JSON reports
  libgtest-dev libgmock-dev          # tests
  cyclonedds-dev cyclonedds-tools    # DDS transport (idlc, ddsperf)
  openssl                 # tests: deploy/security/make_test_pki.sh (the DDS Security test PKI)
  tcpdump                 # tests: capture lo to check that secure DDS frames are not in clear
  libxxhash-dev           # XXH3-64 checksums of weight-snapshot chunks (header-only use)
  libopencv-dev           # cv::Mat + imgproc; videoio for video containers other than MJPG AVI
  libpng-dev libtiff-dev libjpeg-dev # image files (colon3r::data reads and writes them itself)
  libnanoflann-dev        # k-d trees of the map metrics (chamfer, coverage; header-only)
  libtinygltf-dev         # glTF 2.0 writer of the map (maintained, what Open3D uses itself)
  libopen3d-dev           # the map's surface: scalable TSDF fusion + marching cubes
  libcpp-httplib-dev      # the gate's dashboard server (/metrics, /api/state, the page)
  python3-open3d          # tests: an independent reader of the PLY / glTF files
  prometheus              # tests: `promtool check metrics` on /metrics
  chromium                # tests: the dashboard page in headless Chromium, with a screenshot
  clang-14 libclang-rt-14-dev llvm-14  # tests: libFuzzer, ASan / UBSan / TSan runtimes, symbolizer
                                       # (tools/fuzz.sh, tools/sanitize.sh)
)

SUDO=""
if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi

missing=()
for p in "${PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "setup: all ${#PACKAGES[@]} packages already installed"
  exit 0
fi
echo "setup: installing ${#missing[@]} packages: ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -q
$SUDO apt-get install -y -q --no-install-recommends "${PACKAGES[@]}"
