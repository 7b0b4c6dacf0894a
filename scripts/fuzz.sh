#!/usr/bin/env bash
# Fuzzes every parser of outside input with libFuzzer (clang, AddressSanitizer and
# UndefinedBehaviorSanitizer): scripts/fuzz.sh [SECONDS] [TARGET...]
#   SECONDS  per target (default 60); TARGET: e.g. torch_pickle (default: all of fuzz/)
# Builds into ${BUILD_DIR:-build-sanitize} (the build of scripts/test.sh --sanitize).
# Each target starts from its seeds in fuzz/corpus/<target>/ and fuzz/regressions/<target>/
# (int_graph and checkpoint also from an export / checkpoint the target writes itself) and keeps what it learns
# in BUILD_DIR/fuzz/corpus/<target>/; a finding (crash, sanitizer report, leak, an
# exception other than spacequant's named error, > 1 GiB allocation, > 10 s input) is
# written to BUILD_DIR/fuzz/findings/<target>/ and the script exits non-zero.
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_PER_TARGET=${1:-60}
shift || true
BUILD_DIR=${BUILD_DIR:-build-sanitize}
command -v clang++ >/dev/null || { echo "fuzz.sh: clang++ is needed (apt-get install clang)" >&2; exit 2; }
targets=("$@")
[ ${#targets[@]} -gt 0 ] || mapfile -t targets < fuzz/targets.txt
if [ -z "${FUZZ_NO_BUILD:-}" ]; then  # FUZZ_NO_BUILD=1: run the targets already built
  cmake -S . -B "$BUILD_DIR" -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_COMPILER=clang++ -DSPACEQUANT_FUZZ=ON >/dev/null
  cmake --build "$BUILD_DIR" -j "${JOBS:-$(nproc)}" --target $(printf 'fuzz_%s ' "${targets[@]}")
fi
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:allocator_may_return_null=0}
export LSAN_OPTIONS=${LSAN_OPTIONS:-suppressions=$PWD/tests/sanitizer/lsan.supp:print_suppressions=0}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
status=0
summary=()
for t in "${targets[@]}"; do
  bin="$BUILD_DIR/fuzz/fuzz_$t"
  corpus="$BUILD_DIR/fuzz/corpus/$t" findings="$BUILD_DIR/fuzz/findings/$t"
  mkdir -p "$corpus" "$findings"
  cp -n fuzz/corpus/"$t"/* fuzz/regressions/"$t"/* "$corpus"/ 2>/dev/null || true
  if [ "$t" = int_graph ] || [ "$t" = checkpoint ]; then
    SQ_FUZZ_WRITE_SEED="$corpus/generated_seed" "$bin" -runs=0 "$corpus" >/dev/null 2>&1 || true
  fi
  log="$findings/fuzz.log"
  echo "== fuzz_$t: $SECONDS_PER_TARGET s"
  if "$bin" "$corpus" -max_total_time="$SECONDS_PER_TARGET" -timeout=10 -rss_limit_mb=2048 -malloc_limit_mb=1024 \
       -artifact_prefix="$findings/" -print_final_stats=1 >"$log" 2>&1; then
    result=ok
  else
    result="FINDING (see $findings)"
    status=1
  fi
  runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo "?")
  cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | grep -o '[0-9]*' || echo "?")
  summary+=("fuzz_$t: $result, $runs inputs, coverage $cov edges, corpus $(ls "$corpus" | wc -l) files")
  echo "${summary[-1]}"
done
echo
printf '%s\n' "${summary[@]}"
exit $status
