#!/usr/bin/env bash
# The sanitizer build (issue 7): configures build-asan/ (or $M2C_ASAN_DIR) with
# -DM2C_SANITIZE=ON (-fsanitize=address,undefined), RelWithDebInfo, -march=native, -Werror,
# builds everything and runs the fast test set (ctest -LE slow) with leak detection on and UBSan
# fatal. Exit status is ctest's. For .ci/run:   tools/run_sanitized.sh
#   tools/run_sanitized.sh -L io     extra arguments go to ctest (e.g. one layer)
# Environment: M2C_JOBS (default nproc), M2C_ASAN_DIR, M2C_ASAN_LAYERS="base io audio" (build and
# test only those layers' test binaries, for a shorter CI budget).
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
dir="${M2C_ASAN_DIR:-$here/build-asan}"
jobs="${M2C_JOBS:-$(nproc)}"
start=$(date +%s)

if [ ! -f "$dir/build.ninja" ]; then
  cmake -S "$here" -B "$dir" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DM2C_NATIVE=ON \
    -DM2C_SANITIZE=ON -DM2C_WERROR=ON -DM2C_BUILD_BENCH=OFF >&2
fi

export ASAN_OPTIONS="detect_leaks=1:abort_on_error=1:${ASAN_OPTIONS:-}"
export UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1:${UBSAN_OPTIONS:-}"

ctest_args=(--test-dir "$dir" --output-on-failure -j "$jobs" --timeout 3000 -LE slow)
if [ -n "${M2C_ASAN_LAYERS:-}" ]; then
  targets=()
  for l in $M2C_ASAN_LAYERS; do targets+=("test_$l"); done
  cmake --build "$dir" -j "$jobs" --target "${targets[@]}" >&2
  ctest_args+=(-L "^($(echo "$M2C_ASAN_LAYERS" | tr ' ' '|'))\$")
else
  cmake --build "$dir" -j "$jobs" >&2
fi
built=$(date +%s)
rc=0
ctest "${ctest_args[@]}" "$@" || rc=$?
end=$(date +%s)
echo "[sanitized] build $((built - start)) s, tests $((end - built)) s, exit $rc" >&2
exit "$rc"
