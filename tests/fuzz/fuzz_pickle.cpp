// libFuzzer target: io::load_pickle on arbitrary bytes (also the .npy-with-object-dtype path).
// Accepted values are walked fully (every accessor of every node) so lazy corruption shows up;
// the parser's depth/memo/output bounds are the defaults a user gets.
#include "fuzz_common.h"
#include "m2c/io/pickle.h"

namespace {

void walk(const m2c::io::PyValue& v, int depth) {
  using K = m2c::io::PyValue::Kind;
  m2c::fuzz::require(depth < 1000, "pickle: result nested deeper than the limit");
  (void)v.type_name();
  switch (v.kind()) {
    case K::kList:
    case K::kTuple:
      for (const auto& e : v.as_items()) walk(e, depth + 1);
      break;
    case K::kDict:
      (void)v.keys();
      for (const auto& kv : v.as_dict().items) walk(kv.second, depth + 1);
      break;
    case K::kArray: {
      const auto& a = v.as_array();
      m2c::fuzz::require(static_cast<int64_t>(a.bytes.size()) == a.numel() * m2c::io::dtype_size(a.dtype),
                         "pickle: array byte count != numel * dtype size");
      break;
    }
    default:
      break;
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace m2c;
  fuzz::expect_value_or_error("load_pickle", [&] {
    const io::PyValue v = io::load_pickle(std::span<const uint8_t>(data, size), "fuzz.pkl");
    walk(v, 0);
  });
  return 0;
}
