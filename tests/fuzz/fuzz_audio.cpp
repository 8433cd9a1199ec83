// libFuzzer target: the audio decoder front end (audio::decode_audio: container sniffing,
// libsndfile open, header checks, truncation detection, mixdown, finiteness) and a short resample
// of what it decodes. decode_audio takes a path, so each input is written to one per-process
// temp file in /dev/shm (or $TMPDIR) first.
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <string>

#include "fuzz_common.h"
#include "m2c/audio/decode.h"

namespace {

const std::string& temp_path() {
  static const std::string p = [] {
    const char* dir = std::getenv("M2C_FUZZ_TMP");
    return std::string(dir ? dir : "/dev/shm") + "/m2c_fuzz_audio_" + std::to_string(::getpid());
  }();
  static const bool registered = [] {
    std::atexit([] { std::remove(temp_path().c_str()); });
    return true;
  }();
  (void)registered;
  return p;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace m2c;
  {
    FILE* f = std::fopen(temp_path().c_str(), "wb");
    fuzz::require(f != nullptr, "cannot create the fuzz temp file");
    if (size) std::fwrite(data, 1, size, f);
    std::fclose(f);
  }
  fuzz::expect_value_or_error("decode_audio", [&] {
    const audio::Audio a = audio::decode_audio(temp_path());
    fuzz::require(!a.samples.empty() && a.sr > 0 && a.file_channels >= 1, "audio: accepted but empty");
    // Resample a short prefix to a fixed rate (keeps each execution cheap).
    const size_t n = std::min<size_t>(a.samples.size(), 2048);
    if (a.sr >= 1000 && a.sr <= 384000) {
      const auto y = audio::resample_audio(std::span<const float>(a.samples.data(), n), a.sr, 8000.0, "linear");
      (void)y;
    }
  });
  return 0;
}
