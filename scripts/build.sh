#!/usr/bin/env bash
# Configure and build (Release) into ${BUILD_DIR:-build}. Used by test.sh and demo.sh.
# CMAKE_ARGS: extra configure arguments (test.sh --sanitize sets them).
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR=${BUILD_DIR:-build}
JOBS=${JOBS:-$(nproc)}
# shellcheck disable=SC2086
cmake -S . -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE=Release ${CMAKE_ARGS:-} >/dev/null
cmake --build "$BUILD_DIR" -j "$JOBS" "$@"
