// Shared bits of the libFuzzer targets (tests/fuzz/fuzz_*.cpp, built by tools/fuzz.sh with clang,
// never by the gtest globs): the contract every reader of outside bytes must keep is "returns a
// value or throws m2c::Error"; any other exception, crash, sanitizer report, leak or hang is a bug.
#pragma once

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <span>

#include "m2c/base/error.h"

namespace m2c::fuzz {

// Runs `f`; m2c::Error is the expected outcome of bad input; anything else aborts (a finding).
template <class F>
void expect_value_or_error(const char* what, F&& f) {
  try {
    f();
  } catch (const m2c::Error&) {
    // A clear one-line error: fine.
  } catch (const std::exception& e) {
    std::fprintf(stderr, "%s: escaped non-m2c exception: %s\n", what, e.what());
    std::abort();
  }
}

// Checks an invariant of an accepted input; aborts with a message when it fails.
inline void require(bool ok, const char* what) {
  if (!ok) {
    std::fprintf(stderr, "fuzz invariant failed: %s\n", what);
    std::abort();
  }
}

}  // namespace m2c::fuzz
