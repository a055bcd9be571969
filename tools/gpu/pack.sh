#!/usr/bin/env bash
# Run HERE (Debian 12): packs what the GPU machine lacks, to be carried there with the device
# tool (carry: [".debs"]), git-ignored:
#  * .debs/: the Debian packages of GoogleTest, Cyclone DDS + iceoryx, OpenCV core + imgproc,
#    libpng / libtiff / libjpeg with headers, cpp-httplib, nanoflann, tinygltf, and protobuf as a
#    fallback (about 25 MiB);
#    .debs/fallback/: runtime libraries the GPU machine's Ubuntu usually has already (X11 client,
#    BLAS/LAPACK, TBB, compression); build.sh unpacks one only when ldconfig lacks its library.
# The test fixtures need no carrying: they are tracked in tests/fixtures/ (about 17 MiB) and
# travel with the working tree.
set -euo pipefail
cd "$(dirname "$0")/../.."
PACKAGES=(
  googletest libgtest-dev libgmock-dev
  cyclonedds-dev cyclonedds-tools libddsc0debian libcycloneddsidl0
  libxxhash-dev  # xxhash.h for colon3r::transport's chunk checksums (header-only)
  libiceoryx-binding-c-dev libiceoryx-binding-c2 libiceoryx-posh-dev libiceoryx-posh2
  libiceoryx-hoofs-dev libiceoryx-hoofs2 libiceoryx-platform2
  protobuf-compiler libprotoc32 libprotobuf-dev libprotobuf32
  # colon3r::data: cv::Mat + imgproc (not imgcodecs / videoio: ~230 MiB with GDAL and FFmpeg) and
  # the image codecs it calls itself; the runtime libraries match the headers, so always unpacked.
  libopencv-core406 libopencv-core-dev libopencv-imgproc406 libopencv-imgproc-dev
  libpng16-16 libpng-dev libtiff6 libtiff-dev libjpeg62-turbo libjpeg62-turbo-dev zlib1g-dev
  # The gate's dashboard: cpp-httplib, compiled with OpenSSL / zlib / brotli support, so its
  # header needs their headers (the runtime libraries are in FALLBACK: Ubuntu has them).
  libcpp-httplib-dev libcpp-httplib0.11 libssl-dev libbrotli-dev
  # The map: nanoflann k-d trees (header-only) and tinygltf for map.glb (Open3D's surface is not
  # carried: its closure is far beyond the 64 MiB, so maps there have no surface mesh).
  libnanoflann-dev libtinygltf-dev libtinygltf2d libstb0
)
FALLBACK=(
  libglx0 libglvnd0 libx11-6 libxcb1 libxau6 libxdmcp6 libbsd0 libmd0
  liblapack3 libblas3 libgfortran5 libtbb12 libtbbmalloc2
  libdeflate0 libjbig0 liblerc4 libwebp7 libzstd1 liblzma5
  libssl3 libbrotli1
)
rm -rf .debs
mkdir -p .debs/fallback
(cd .debs && apt-get download "${PACKAGES[@]}")
(cd .debs/fallback && apt-get download "${FALLBACK[@]}")
du -sh .debs
