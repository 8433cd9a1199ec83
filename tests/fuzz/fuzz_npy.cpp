// libFuzzer target: io::parse_npy on arbitrary bytes. An accepted array must be self-consistent
// (bytes == numel * dtype size) and must survive serialize_npy -> parse_npy unchanged.
#include "fuzz_common.h"
#include "m2c/io/npy.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace m2c;
  fuzz::expect_value_or_error("parse_npy", [&] {
    const io::NdArray a = io::parse_npy(std::span<const uint8_t>(data, size), "fuzz.npy");
    fuzz::require(static_cast<int64_t>(a.bytes.size()) == a.numel() * io::dtype_size(a.dtype),
                  "npy: byte count != numel * dtype size");
    const std::vector<uint8_t> again = io::serialize_npy(a);
    const io::NdArray b = io::parse_npy(again, "again.npy");
    fuzz::require(b.dtype == a.dtype && b.shape == a.shape && b.bytes == a.bytes,
                  "npy: serialize -> parse round trip changed the array");
  });
  return 0;
}
