// Decoding with libsndfile, mono mixdown, resampling with libsamplerate (see decode.h).
#include "numpy_rounding.h"  // first: no FMA contraction (numpy rounding)

#include "m2c/audio/decode.h"

#include <samplerate.h>
#include <sndfile.h>
#include <sys/stat.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>

#include "m2c/base/error.h"

namespace m2c::audio {

namespace {

struct SndfileCloser {
  void operator()(SNDFILE* f) const { sf_close(f); }
};

// libsndfile notes a header that claims more data than the file holds as "(should be N)".
bool log_reports_short_data(SNDFILE* f) {
  char log[8192] = {0};
  sf_command(f, SFC_GET_LOG_INFO, log, sizeof(log) - 1);
  const char* data = std::strstr(log, "data :");
  if (!data) data = std::strstr(log, "data:");
  if (!data) return false;
  const char* eol = std::strchr(data, '\n');
  const char* should = std::strstr(data, "should be");
  return should && (!eol || should < eol);
}

int converter_type(const std::string& q) {
  if (q == "sinc_best") return SRC_SINC_BEST_QUALITY;
  if (q == "sinc_medium") return SRC_SINC_MEDIUM_QUALITY;
  if (q == "sinc_fastest") return SRC_SINC_FASTEST;
  if (q == "zero_order_hold") return SRC_ZERO_ORDER_HOLD;
  if (q == "linear") return SRC_LINEAR;
  M2C_FAIL("resample: unknown quality '", q,
           "' (allowed: sinc_best, sinc_medium, sinc_fastest, zero_order_hold, linear)");
}

// The container named by the file's first bytes, or "" when it is none libsndfile should be
// asked to open (so that text or junk never reaches its MPEG prober, which prints to stderr).
std::string sniff_container(const std::string& path) {
  unsigned char b[12] = {0};
  FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) return "";
  const size_t n = std::fread(b, 1, sizeof(b), f);
  std::fclose(f);
  auto is = [&](size_t off, const char* tag) {
    const size_t len = std::strlen(tag);
    return n >= off + len && std::memcmp(b + off, tag, len) == 0;
  };
  if ((is(0, "RIFF") || is(0, "RIFX") || is(0, "RF64")) && is(8, "WAVE")) return "wav";
  if (is(0, "riff")) return "w64";
  if (is(0, "fLaC")) return "flac";
  if (is(0, "OggS")) return "ogg";
  if (is(0, "FORM") && (is(8, "AIFF") || is(8, "AIFC"))) return "aiff";
  if (is(0, ".snd")) return "au";
  if (is(0, "caff")) return "caf";
  if (is(0, "ID3") || (n >= 2 && b[0] == 0xFF && (b[1] & 0xE0) == 0xE0)) return "mp3";
  return "";
}

}  // namespace

Audio decode_audio(const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0)
    throw Error(str_cat("cannot open audio '", path, "': ", std::strerror(errno)));
  if (!S_ISREG(st.st_mode)) throw Error(str_cat("audio '", path, "' is not a regular file"));
  if (st.st_size == 0) throw Error(str_cat("audio '", path, "' is empty (0 bytes)"));
  if (sniff_container(path).empty())
    throw Error(str_cat("cannot decode audio '", path, "': unsupported format or corrupt header "
                        "(WAV, FLAC and OGG/Vorbis are supported)"));
  SF_INFO info{};
  std::unique_ptr<SNDFILE, SndfileCloser> f(sf_open(path.c_str(), SFM_READ, &info));
  if (!f) {
    std::string why = sf_strerror(nullptr);
    while (!why.empty() && (why.back() == '\n' || why.back() == '.')) why.pop_back();
    throw Error(str_cat("cannot decode audio '", path, "': ", why,
                        " (unsupported format or corrupt file; WAV, FLAC and OGG/Vorbis are supported)"));
  }
  if (info.channels < 1 || info.samplerate < 1)
    throw Error(str_cat("cannot decode audio '", path, "': bad header (", info.channels, " channels, ",
                        info.samplerate, " Hz)"));
  if (info.frames <= 0) throw Error(str_cat("audio '", path, "' has no samples"));
  if (log_reports_short_data(f.get()))
    throw Error(str_cat("audio '", path, "' is truncated: the header declares more data than the file holds"));
  const int ch = info.channels;
  std::vector<float> inter(static_cast<size_t>(info.frames) * ch);
  const sf_count_t got = sf_readf_float(f.get(), inter.data(), info.frames);
  if (sf_error(f.get()) != SF_ERR_NO_ERROR)
    throw Error(str_cat("cannot decode audio '", path, "': ", sf_strerror(f.get())));
  if (got != info.frames)
    throw Error(str_cat("audio '", path, "' is truncated or corrupt: decoded ", got, " of ", info.frames,
                        " frames"));
  Audio a;
  a.sr = info.samplerate;
  a.file_sr = info.samplerate;
  a.file_channels = ch;
  a.samples.resize(static_cast<size_t>(got));
  if (ch == 1) {
    a.samples.assign(inter.begin(), inter.end());
  } else {
    for (sf_count_t i = 0; i < got; ++i) {
      float acc = 0.0f;  // np.mean(float32, axis=0): float32 sum, then divide
      for (int c = 0; c < ch; ++c) acc += inter[i * ch + c];
      a.samples[i] = acc / static_cast<float>(ch);
    }
  }
  for (size_t i = 0; i < a.samples.size(); ++i)
    if (!std::isfinite(a.samples[i]))
      throw Error(str_cat("audio '", path, "' has a non-finite sample at index ", i));
  return a;
}

std::vector<float> resample_audio(std::span<const float> x, double sr_in, double sr_out,
                                  const std::string& quality) {
  M2C_CHECK(sr_in > 0 && sr_out > 0, "resample: rates must be > 0, got ", sr_in, " -> ", sr_out);
  const int type = converter_type(quality);
  if (sr_in == sr_out) return std::vector<float>(x.begin(), x.end());
  const double ratio = sr_out / sr_in;
  M2C_CHECK(src_is_valid_ratio(ratio), "resample: ratio ", ratio, " is out of libsamplerate's range");
  const long n_out = static_cast<long>(std::ceil(static_cast<double>(x.size()) * ratio));
  std::vector<float> out(static_cast<size_t>(n_out) + 16);
  SRC_DATA d{};
  d.data_in = x.data();
  d.input_frames = static_cast<long>(x.size());
  d.data_out = out.data();
  d.output_frames = static_cast<long>(out.size());
  d.src_ratio = ratio;
  d.end_of_input = 1;
  const int err = src_simple(&d, type, 1);
  M2C_CHECK(err == 0, "resample: libsamplerate failed: ", src_strerror(err));
  out.resize(static_cast<size_t>(d.output_frames_gen));
  return out;
}

Audio load_audio(const std::string& path, const DecodeConfig& c) {
  Audio a = decode_audio(path);
  if (c.target_sr > 0 && c.target_sr != a.sr) {
    a.samples = resample_audio(a.samples, a.sr, c.target_sr, c.resample_quality);
    a.sr = c.target_sr;
    for (size_t i = 0; i < a.samples.size(); ++i)
      if (!std::isfinite(a.samples[i]))
        throw Error(str_cat("audio '", path, "': resampling produced a non-finite sample at ", i));
  }
  return a;
}

}  // namespace m2c::audio
