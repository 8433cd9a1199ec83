#!/usr/bin/env bash
# The sanitizer build (issue 7): configures build-asan/ (or $M2C_ASAN_DIR) with
# -DM2C_SANITIZE=ON (-fsanitize=address,undefined), RelWithDebInfo, -march=native, -Werror,
# builds it and runs the tests under ctest with leak detection on and every UBSan report fatal
# (halt_on_error). Exit status is ctest's (or the build's).
#
#   tools/run_sanitized.sh            the whole suite: every test binary, fast AND slow tests
#   tools/run_sanitized.sh --fast     skip the tests labelled slow (ctest -LE slow)
#   tools/run_sanitized.sh -R Config  extra arguments go to ctest
#   tools/run_sanitized.sh --help
#
# Environment:
#   M2C_JOBS          build and ctest parallelism (default nproc)
#   M2C_ASAN_DIR      build directory (default build-asan)
#   M2C_ASAN_LAYERS   "io train ..." build and run only those layers' test binaries (their fast
#                     tests; add "slow" / "mpi" to the list to build every *_slow / *_mpi binary
#                     and run them too)
#   ASAN_OPTIONS, UBSAN_OPTIONS are appended to the defaults below.
#
# .ci/run calls this after `tools/run test` with M2C_ASAN_LAYERS="io autograd" (the part that
# fits the CI budget); M2C_CI_SANITIZE=full makes it the whole suite, 0 skips it.
# A clean clone builds from scratch (no ccache); the sanitizer runtimes (libasan8, liblsan0,
# libubsan1) come with g++ (libgcc-12-dev) from `tools/run setup`.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
dir="${M2C_ASAN_DIR:-$here/build-asan}"
jobs="${M2C_JOBS:-$(nproc)}"

fast=0
case "${1:-}" in
  -h|--help)
    sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed '$d' | sed 's/^# \{0,1\}//'
    exit 0
    ;;
  --fast)
    fast=1
    shift
    ;;
esac

start=$(date +%s)
if [ ! -f "$dir/build.ninja" ]; then
  cmake -S "$here" -B "$dir" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DM2C_NATIVE=ON \
    -DM2C_SANITIZE=ON -DM2C_WERROR=ON -DM2C_BUILD_BENCH=OFF >&2
fi

export ASAN_OPTIONS="detect_leaks=1:abort_on_error=1:${ASAN_OPTIONS:-}"
export UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1:${UBSAN_OPTIONS:-}"

ctest_args=(--test-dir "$dir" --output-on-failure -j "$jobs" --timeout 3000)
if [ "$fast" = 1 ]; then ctest_args+=(-LE slow); fi
if [ -n "${M2C_ASAN_LAYERS:-}" ]; then
  targets=()
  for l in $M2C_ASAN_LAYERS; do
    if [ "$l" = slow ] || [ "$l" = mpi ]; then
      for t in $(ninja -C "$dir" -t targets all | sed -n "s/^\(test_[a-z]*_$l\): .*/\1/p"); do
        targets+=("$t")
      done
    else
      targets+=("test_$l")
    fi
  done
  cmake --build "$dir" -j "$jobs" --target "${targets[@]}" >&2
  # Unbuilt binaries appear to ctest as *_NOT_BUILT tests without labels: the label filter
  # leaves them out.
  ctest_args+=(-L "^($(echo "$M2C_ASAN_LAYERS" | tr ' ' '|'))\$")
else
  cmake --build "$dir" -j "$jobs" >&2
fi
built=$(date +%s)
rc=0
ctest "${ctest_args[@]}" -LE '^mpi$' "$@" || rc=$?
# The mpi tests (their ranks are m2c processes under mpirun): Open MPI leaves about 120 KB of its
# own allocations at MPI_Finalize, in components it has already unloaded, so LeakSanitizer can
# neither name nor suppress them. Leak checking is off for these tests only; ASan's memory-error
# checks and UBSan stay on.
if ctest "${ctest_args[@]}" -N -L '^mpi$' "$@" | grep -q 'Total Tests: [1-9]'; then
  ASAN_OPTIONS="$ASAN_OPTIONS:detect_leaks=0" ctest "${ctest_args[@]}" -L '^mpi$' "$@" || rc=$?
fi
end=$(date +%s)
echo "[sanitized] build $((built - start)) s, tests $((end - built)) s, exit $rc" >&2
exit "$rc"
