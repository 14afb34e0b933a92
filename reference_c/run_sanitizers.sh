#!/usr/bin/env bash
# Configure, build and run the C engine's CTest suite under AddressSanitizer + UBSan
# and under ThreadSanitizer (separate build trees under build/).
#
#   bash reference_c/run_sanitizers.sh            # both
#   bash reference_c/run_sanitizers.sh address    # one of them
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/.." && pwd)"
kinds=("$@")
[ ${#kinds[@]} -eq 0 ] && kinds=(address thread)
jobs="${REFSPH_JOBS:-2}"
for kind in "${kinds[@]}"; do
  build="$root/build/sanitize-$kind"
  echo "== refsph: $kind sanitizer build in $build"
  cmake -S "$here" -B "$build" -DREFSPH_SANITIZE="$kind" -DCMAKE_BUILD_TYPE=Debug >/dev/null
  cmake --build "$build" -j"$jobs"
  # halt_on_error: a report fails the test; ASan also checks for leaks at exit.
  ASAN_OPTIONS="detect_leaks=1:halt_on_error=1:abort_on_error=1" \
  UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1" \
  TSAN_OPTIONS="halt_on_error=1:second_deadlock_stack=1" \
    ctest --test-dir "$build" --output-on-failure -j"$jobs"
done
