#!/usr/bin/env bash
# The test command: installs what is missing, configures, builds, runs ctest.
# Extra arguments go to ctest (e.g. scripts/test.sh -L data).
#   scripts/test.sh --sanitize [ctest args]: the same suite built with AddressSanitizer and
#   UndefinedBehaviorSanitizer (clang when installed, with the fuzz targets; else gcc)
#   in ${BUILD_DIR:-build-sanitize}; any sanitizer report fails its test.
#   scripts/test.sh --under-load [ctest args]: the same suite with two CPU-bound processes
#   (LOAD_PROCS, default 2) running beside ctest the whole time, stopped by their pids at
#   the end: a verdict that changes under load is a defect (tests fix their threads).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup-deps.sh
UNDER_LOAD=0
if [ "${1:-}" = "--under-load" ]; then
  shift
  UNDER_LOAD=1
fi
if [ "${1:-}" = "--sanitize" ]; then
  shift
  export BUILD_DIR=${BUILD_DIR:-build-sanitize}
  if command -v clang++ >/dev/null; then
    export CMAKE_ARGS="-DCMAKE_CXX_COMPILER=clang++ -DSPACEQUANT_FUZZ=ON"
  else
    export CMAKE_ARGS="-DSPACEQUANT_SANITIZE=ON"
  fi
  # Leaks count too; libtorch's and OpenCV's process-lifetime singletons are listed in
  # tests/sanitizer/lsan.supp. A UB report aborts the process (exit non-zero).
  export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=1:detect_odr_violation=0}
  export LSAN_OPTIONS=${LSAN_OPTIONS:-suppressions=$PWD/tests/sanitizer/lsan.supp:print_suppressions=0}
  export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
fi
scripts/build.sh
cd "${BUILD_DIR:-build}"
if [ "$UNDER_LOAD" = 1 ]; then
  LOAD_PIDS=()
  stop_load() { kill "${LOAD_PIDS[@]}" 2>/dev/null || true; wait "${LOAD_PIDS[@]}" 2>/dev/null || true; }
  trap stop_load EXIT
  for _ in $(seq "${LOAD_PROCS:-2}"); do
    (while :; do :; done) &
    LOAD_PIDS+=($!)
  done
  echo "test.sh: ${#LOAD_PIDS[@]} CPU-bound processes beside ctest (pids ${LOAD_PIDS[*]})"
fi
ctest --output-on-failure -j "${JOBS:-$(nproc)}" "$@"
