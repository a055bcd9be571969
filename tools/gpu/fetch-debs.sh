#!/usr/bin/env bash
# Run HERE (Debian 12): downloads the Debian packages the GPU machine lacks (GoogleTest, Cyclone
# DDS + iceoryx, protobuf compiler as a fallback) into .debs/ (git-ignored), to be carried there
# with the device tool (carry: [".debs"]). About 6 MiB.
set -euo pipefail
cd "$(dirname "$0")/../.."
PACKAGES=(
  googletest libgtest-dev libgmock-dev
  cyclonedds-dev cyclonedds-tools libddsc0debian libcycloneddsidl0
  libiceoryx-binding-c-dev libiceoryx-binding-c2 libiceoryx-posh-dev libiceoryx-posh2
  libiceoryx-hoofs-dev libiceoryx-hoofs2 libiceoryx-platform2
  protobuf-compiler libprotoc32 libprotobuf-dev libprotobuf32
)
mkdir -p .debs
cd .debs
apt-get download "${PACKAGES[@]}"
du -sh .
