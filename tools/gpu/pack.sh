#!/usr/bin/env bash
# Run HERE (Debian 12): packs what the GPU machine lacks, to be carried there with the device
# tool (carry: [".debs", ".deps/shared"]), both git-ignored:
#  * .debs/: the Debian packages of GoogleTest, Cyclone DDS + iceoryx, and protobuf as a fallback
#    (about 6 MiB);
#  * .deps/shared/fixtures: a copy of ../shared/fixtures for the tests (about 17 MiB), since
#    ../shared does not travel.
set -euo pipefail
cd "$(dirname "$0")/../.."
PACKAGES=(
  googletest libgtest-dev libgmock-dev
  cyclonedds-dev cyclonedds-tools libddsc0debian libcycloneddsidl0
  libiceoryx-binding-c-dev libiceoryx-binding-c2 libiceoryx-posh-dev libiceoryx-posh2
  libiceoryx-hoofs-dev libiceoryx-hoofs2 libiceoryx-platform2
  protobuf-compiler libprotoc32 libprotobuf-dev libprotobuf32
)
mkdir -p .debs .deps/shared
rm -rf .deps/shared/fixtures
cp -r ../shared/fixtures .deps/shared/
(cd .debs && apt-get download "${PACKAGES[@]}")
du -sh .debs .deps/shared
