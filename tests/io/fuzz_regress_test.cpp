// Regression cases from fuzzing the readers (tests/fuzz/, tools/fuzz.sh): each input that once
// crashed, overflowed or was wrongly accepted is inlined here and must now be a clear m2c::Error.
#include <gtest/gtest.h>

#include <cstring>
#include <string>
#include <vector>

#include "m2c/base/error.h"
#include "m2c/io/config.h"
#include "m2c/io/npy.h"
#include "m2c/io/safetensors.h"

namespace m2c::io {
namespace {

std::vector<uint8_t> safetensors_bytes(const std::string& header) {
  const uint64_t n = header.size();
  std::vector<uint8_t> b(8 + header.size());
  std::memcpy(b.data(), &n, 8);  // little-endian host
  std::memcpy(b.data() + 8, header.data(), header.size());
  return b;
}

std::string error_of(const std::vector<uint8_t>& bytes) {
  try {
    parse_safetensors(bytes, "f.safetensors");
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

// shape (2^40, 2^40): each dimension passes the per-dimension bound, and the running product used
// to be multiplied before it was checked, overflowing int64 (UB; wrapping to 0 made the
// 0-byte tensor valid).
TEST(FuzzRegress, SafetensorsShapeProductOverflowIsRefused) {
  const std::string e = error_of(safetensors_bytes(
      R"({"t":{"dtype":"F32","shape":[1099511627776,1099511627776],"data_offsets":[0,0]}})"));
  EXPECT_NE(e.find("'f.safetensors'"), std::string::npos) << e;
  EXPECT_NE(e.find("implausibly large"), std::string::npos) << e;
  // Three dimensions whose product is 2^64 exactly (wraps to 0).
  const std::string e3 = error_of(safetensors_bytes(
      R"({"t":{"dtype":"U8","shape":[4194304,4194304,1048576],"data_offsets":[0,0]}})"));
  EXPECT_NE(e3.find("implausibly large"), std::string::npos) << e3;
  // A zero dimension keeps a large shape legal (0 elements, 0 bytes).
  const Safetensors ok = parse_safetensors(
      safetensors_bytes(R"({"t":{"dtype":"F32","shape":[0,1099511627776],"data_offsets":[0,0]}})"), "z");
  EXPECT_EQ(ok.tensors.at("t").numel(), 0);
}

// A number beyond double range made nlohmann throw out_of_range (406), which escaped
// parse_json_text as a non-m2c exception (crash-767713c2 of fuzz_json_config, minimised).
TEST(FuzzRegress, JsonNumberOverflowIsAConfigError) {
  for (const char* text : {"{\"train\": {\"optim\": {\"lr\": 1e32748784}}}", "[-1e400]", "1e309"}) {
    try {
      parse_json_text(text, "c.json");
      ADD_FAILURE() << text << ": expected an error";
    } catch (const ConfigError& e) {
      const std::string msg = e.what();
      EXPECT_NE(msg.find("'c.json': invalid JSON"), std::string::npos) << msg;
      EXPECT_NE(msg.find("number overflow"), std::string::npos) << msg;
    }
  }
}

// --set with bytes that are not UTF-8 made the type error's message (json dump of the string)
// throw nlohmann's type_error 316 (crash-c4df3766 of fuzz_json_config, minimised).
struct SeedCfg {
  int64_t seed = 1;
  template <class V>
  void fields(V& v) {
    v(seed, "seed", "[0,inf)", "seed");
  }
};

TEST(FuzzRegress, NonUtf8OverrideGivesAClearTypeError) {
  Json j = Json::object();
  apply_override(j, "seed=\xb7" "7");
  SeedCfg c;
  try {
    from_json(c, j);
    ADD_FAILURE() << "expected an error";
  } catch (const ConfigError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("config key 'seed' must be an integer, got the string"), std::string::npos) << msg;
  }
}

}  // namespace
}  // namespace m2c::io
