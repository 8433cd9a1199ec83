// Audio decoding (libsndfile: WAV, FLAC, OGG/Vorbis, and whatever else the installed libsndfile
// reads), mono mixdown (mean of the channels) and resampling (libsamplerate), as float32.
//
// Bailando decodes with essentia's MonoLoader (REFERENCE §1.1): mean of the channels, resampled
// at resampleQuality 1, which m2c takes as libsamplerate's SRC_SINC_MEDIUM_QUALITY. Integer PCM
// is scaled by 1/32768 for 16-bit (libsndfile's normalised float read), as librosa.load gives.
//
// Every failure is an m2c::Error naming the file: missing, empty, truncated (fewer samples than
// the header declares), corrupt or unsupported, no samples, non-finite samples.
#pragma once

#include <span>
#include <string>
#include <vector>

namespace m2c::audio {

struct DecodeConfig {
  double target_sr = 0;  // <= 0: keep the file's rate
  std::string resample_quality = "sinc_medium";
  template <class V>
  void fields(V& v) {
    v(target_sr, "target_sr", "", "output sample rate in Hz; <= 0 keeps the file's rate");
    v(resample_quality, "resample_quality", "{sinc_best,sinc_medium,sinc_fastest,zero_order_hold,linear}",
      "libsamplerate converter (essentia MonoLoader quality 1 = sinc_medium)");
  }
};

struct Audio {
  std::vector<float> samples;  // mono
  double sr = 0;
  int file_channels = 0;
  double file_sr = 0;
};

// Decodes `path` to mono float32 at its own rate.
Audio decode_audio(const std::string& path);
// Resamples mono float32 from sr_in to sr_out with libsamplerate (identity when equal).
std::vector<float> resample_audio(std::span<const float> x, double sr_in, double sr_out,
                                  const std::string& quality);
// decode_audio + resample_audio to c.target_sr; checks the result is finite.
Audio load_audio(const std::string& path, const DecodeConfig& c);

}  // namespace m2c::audio
