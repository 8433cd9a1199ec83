// libFuzzer target: io::parse_safetensors on arbitrary bytes. An accepted file must hold tensors
// whose byte counts match their shapes, and serialize -> parse must give the same tensors.
#include "fuzz_common.h"
#include "m2c/io/safetensors.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace m2c;
  fuzz::expect_value_or_error("parse_safetensors", [&] {
    const io::Safetensors st = io::parse_safetensors(std::span<const uint8_t>(data, size), "fuzz.safetensors");
    for (const auto& [name, a] : st.tensors)
      fuzz::require(static_cast<int64_t>(a.bytes.size()) == a.numel() * io::dtype_size(a.dtype),
                    "safetensors: byte count != numel * dtype size");
    const std::vector<uint8_t> again = io::serialize_safetensors(st);
    const io::Safetensors b = io::parse_safetensors(again, "again.safetensors");
    fuzz::require(b.tensors.size() == st.tensors.size(), "safetensors: round trip changed the tensor count");
    for (const auto& [name, a] : st.tensors) {
      const auto it = b.tensors.find(name);
      fuzz::require(it != b.tensors.end() && it->second.dtype == a.dtype && it->second.shape == a.shape &&
                        it->second.bytes == a.bytes,
                    "safetensors: round trip changed a tensor");
    }
  });
  return 0;
}
