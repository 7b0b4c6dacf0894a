#!/usr/bin/env bash
# The test command: installs what is missing, configures, builds, runs ctest.
# Extra arguments go to ctest (e.g. scripts/test.sh -L data).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup-deps.sh
scripts/build.sh
cd "${BUILD_DIR:-build}"
ctest --output-on-failure -j "${JOBS:-$(nproc)}" "$@"
