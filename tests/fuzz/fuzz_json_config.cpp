// libFuzzer target: the JSON config front end: io::parse_json_text, then from_json into real
// config structs (the train loop's, the audio feature preset's, the prepare step's), merge_json
// and apply_override. The input is "<json text>\n--\n<override a.b=v>" (the override part is
// optional). A config that parses must round-trip: from_json(to_json(cfg)) is accepted and gives
// the same JSON.
#include <string>

#include "fuzz_common.h"
#include "m2c/audio/features.h"
#include "m2c/data/cache.h"
#include "m2c/io/config.h"
#include "m2c/train/loop.h"

namespace {

template <class C>
void try_config(const m2c::io::Json& j, const char* section) {
  using namespace m2c;
  const auto it = j.is_object() ? j.find(section) : j.end();
  const io::Json& sub = it != j.end() ? *it : j;
  fuzz::expect_value_or_error(section, [&] {
    C cfg{};
    io::from_json(cfg, sub);
    const io::Json out = io::to_json(cfg);
    C again{};
    try {
      io::from_json(again, out);
    } catch (const Error& e) {
      std::fprintf(stderr, "config '%s' accepted but its to_json is refused: %s\n%s\n", section, e.what(),
                   out.dump().c_str());
      std::abort();
    }
    fuzz::require(io::to_json(again) == out, "config: to_json -> from_json -> to_json not stable");
  });
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace m2c;
  std::string text(reinterpret_cast<const char*>(data), size);
  std::string override_text;
  const size_t sep = text.find("\n--\n");
  if (sep != std::string::npos) {
    override_text = text.substr(sep + 4);
    text.resize(sep);
  }
  fuzz::expect_value_or_error("parse_json_text", [&] {
    io::Json j = io::parse_json_text(text, "fuzz.json");
    if (!override_text.empty()) {
      io::apply_override(j, override_text);
    }
    io::Json base = {{"train", {{"epochs", 3}}}, {"decode", {{"target_sr", 22050.0}}}};
    io::merge_json(base, j);
    try_config<train::LoopConfig>(j, "train");
    try_config<audio::FeatureConfig>(j, "features");
    try_config<data::PrepareConfig>(j, "prepare");
    try_config<train::LoopConfig>(base, "train");
  });
  return 0;
}
