// `m2c features` end to end (runs $M2C_BIN): the .npy it writes for a reference clip matches
// librosa's CLIP.feat438.npy within issue 9's bounds, FLAC/stereo inputs give the same numbers,
// OGG and resampled inputs work, and every kind of bad input exits 1 with one error line naming
// the file.
#include <gtest/gtest.h>
#include <sndfile.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "common/test_util.h"
#include "m2c/audio/decode.h"
#include "m2c/io/file.h"
#include "m2c/io/npy.h"

namespace {

using m2c::testing::reference_file;
using m2c::testing::run_m2c;
using m2c::testing::scratch_dir;

void write_sound(const std::string& path, int format, int channels, int sr, const std::vector<float>& inter) {
  SF_INFO info{};
  info.samplerate = sr;
  info.channels = channels;
  info.format = format;
  SNDFILE* f = sf_open(path.c_str(), SFM_WRITE, &info);
  ASSERT_NE(f, nullptr) << sf_strerror(nullptr);
  sf_command(f, SFC_SET_CLIPPING, nullptr, SF_TRUE);
  ASSERT_EQ(sf_writef_float(f, inter.data(), static_cast<sf_count_t>(inter.size() / channels)),
            static_cast<sf_count_t>(inter.size() / channels));
  sf_close(f);
}

void write_bytes(const std::string& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary) << bytes;
}

// Max |a - b| over columns [lo, hi) of two (T, 438) arrays.
double block_err(const std::vector<double>& a, const std::vector<double>& b, int lo, int hi) {
  double m = 0;
  for (size_t t = 0; t < a.size() / 438; ++t)
    for (int j = lo; j < hi; ++j) m = std::max(m, std::abs(a[t * 438 + j] - b[t * 438 + j]));
  return m;
}

void expect_matches_reference(const std::string& npy, const std::string& ref_npy) {
  const m2c::io::NdArray got = m2c::io::read_npy(npy);
  const m2c::io::NdArray want = m2c::io::read_npy(ref_npy);
  ASSERT_EQ(got.dtype, m2c::io::DType::kF32);
  ASSERT_EQ(got.shape, want.shape);
  const std::vector<double> g = got.to_f64(), w = want.to_f64();
  EXPECT_LE(block_err(g, w, 0, 20), 2e-3) << "mfcc";
  EXPECT_LE(block_err(g, w, 20, 40), 1e-3) << "delta";
  EXPECT_LE(block_err(g, w, 40, 52), 1e-4) << "chroma";
  EXPECT_LE(block_err(g, w, 52, 53), 1e-3) << "onset";
  EXPECT_EQ(block_err(g, w, 53, 54), 0.0) << "beats";
  EXPECT_LE(block_err(g, w, 54, 438), 1e-4) << "tempogram";
}

TEST(FeaturesCli, Help) {
  const auto r = run_m2c({"features", "--help"});
  EXPECT_EQ(r.exit_code, 0);
  EXPECT_NE(r.out.find("--preset"), std::string::npos);
}

TEST(FeaturesCli, WavMatchesLibrosaAtBothRatesWithComponents) {
  const std::string dir = scratch_dir("features_cli");
  for (const bool low : {false, true}) {
    const std::string stem = std::string("synth_noise_bursts_120bpm") + (low ? ".sr3840" : "");
    const std::string out = dir + "/" + stem + ".npy", comp = dir + "/" + stem + ".json";
    const auto r = run_m2c({"features", "--audio", reference_file("audio/" + stem + ".wav"), "--preset",
                            low ? "bailando7.5" : "bailando60", "--out", out, "--components", comp});
    ASSERT_EQ(r.exit_code, 0) << r.err;
    expect_matches_reference(out, reference_file("audio/" + stem + ".feat438.npy"));
    const nlohmann::json j = nlohmann::json::parse(m2c::io::read_text_file(comp));
    const nlohmann::json ref =
        nlohmann::json::parse(m2c::io::read_text_file(reference_file("audio/" + stem + ".features.json")));
    EXPECT_EQ(j["beat_frames"], ref["beat_frames"]);
    EXPECT_EQ(j["tempo"].get<double>(), ref["tempo"].get<double>());
    EXPECT_EQ(j["tuning"].get<double>(), ref["debug_tuning"].get<double>());
    EXPECT_EQ(j["n_frames"], ref["n_frames"]);
    EXPECT_EQ(j["config"]["sr"].get<double>(), low ? 3840.0 : 30720.0);
  }
}

TEST(FeaturesCli, FlacAndStereoGiveTheWavNumbers) {
  const std::string dir = scratch_dir("features_cli");
  const std::string stem = "synth_clicks_120bpm.sr3840";
  const m2c::audio::Audio a = m2c::audio::decode_audio(reference_file("audio/" + stem + ".wav"));
  write_sound(dir + "/c.flac", SF_FORMAT_FLAC | SF_FORMAT_PCM_16, 1, 3840, a.samples);
  std::vector<float> st;
  for (float v : a.samples) {
    st.push_back(v);
    st.push_back(v);
  }
  write_sound(dir + "/s.wav", SF_FORMAT_WAV | SF_FORMAT_PCM_16, 2, 3840, st);
  for (const char* in : {"c.flac", "s.wav"}) {
    const auto r = run_m2c({"features", "--audio", dir + "/" + in, "--preset", "bailando7.5", "--out", dir + "/o.npy"});
    ASSERT_EQ(r.exit_code, 0) << in << ": " << r.err;
    expect_matches_reference(dir + "/o.npy", reference_file("audio/" + stem + ".feat438.npy"));
  }
}

TEST(FeaturesCli, OggAndResampledInputs) {
  const std::string dir = scratch_dir("features_cli");
  const m2c::audio::Audio a = m2c::audio::decode_audio(reference_file("audio/synth_tone_a440_harmonics.wav"));
  write_sound(dir + "/t.ogg", SF_FORMAT_OGG | SF_FORMAT_VORBIS, 1, 30720, a.samples);
  // OGG at 30720 Hz -> bailando7.5 (resampled to 3840 Hz): 6 s -> 46 frames.
  auto r = run_m2c({"features", "--audio", dir + "/t.ogg", "--preset", "bailando7.5", "--out", dir + "/o.npy"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(m2c::io::read_npy(dir + "/o.npy").shape, (std::vector<int64_t>{46, 438}));
  // A 44.1 kHz WAV -> bailando60: 6 s -> 361 frames, and the tone's chroma still peaks at A.
  const std::vector<float> up = m2c::audio::resample_audio(a.samples, 30720, 44100, "sinc_medium");
  write_sound(dir + "/t44.wav", SF_FORMAT_WAV | SF_FORMAT_FLOAT, 1, 44100, up);
  r = run_m2c({"features", "--audio", dir + "/t44.wav", "--preset", "bailando60", "--out", dir + "/o.npy"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const m2c::io::NdArray o = m2c::io::read_npy(dir + "/o.npy");
  ASSERT_EQ(o.shape, (std::vector<int64_t>{361, 438}));
  const std::vector<float> v = o.to_f32();
  EXPECT_EQ(v[180 * 438 + 40 + 9], 1.0f);  // chroma A (index 9) is the frame maximum
}

// Each bad input: exit 1, exactly one stderr line "error: ..." naming the file.
void expect_bad(const std::vector<std::string>& args, const std::string& must_name) {
  const auto r = run_m2c(args);
  EXPECT_EQ(r.exit_code, 1) << r.out << r.err;
  EXPECT_EQ(r.err.rfind("error: ", 0), 0u) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_NE(r.err.find(must_name), std::string::npos) << r.err;
}

TEST(FeaturesCli, BadInputsFailWithOneLine) {
  const std::string dir = scratch_dir("features_cli");
  auto run = [&](const std::string& audio, const std::string& preset = "bailando60") {
    return std::vector<std::string>{"features", "--audio", audio, "--preset", preset, "--out", dir + "/o.npy"};
  };
  expect_bad(run(dir + "/missing.wav"), "missing.wav");
  write_bytes(dir + "/empty.wav", "");
  expect_bad(run(dir + "/empty.wav"), "empty.wav");
  const std::string full = m2c::io::read_text_file(reference_file("audio/synth_clicks_120bpm.wav"));
  write_bytes(dir + "/trunc.wav", full.substr(0, 100000));
  expect_bad(run(dir + "/trunc.wav"), "trunc.wav");
  write_bytes(dir + "/header.wav", full.substr(0, 30));
  expect_bad(run(dir + "/header.wav"), "header.wav");
  std::string junk(5000, '\0');
  for (size_t i = 0; i < junk.size(); ++i) junk[i] = static_cast<char>((i * 2654435761u) >> 13);
  write_bytes(dir + "/corrupt.flac", junk);
  expect_bad(run(dir + "/corrupt.flac"), "corrupt.flac");
  write_bytes(dir + "/notes.mp3", "this is not audio at all\n");
  expect_bad(run(dir + "/notes.mp3"), "notes.mp3");
  write_sound(dir + "/short.wav", SF_FORMAT_WAV | SF_FORMAT_PCM_16, 1, 30720, std::vector<float>(2000, 0.1f));
  expect_bad(run(dir + "/short.wav"), "short.wav");
  std::vector<float> nan(40000, 0.1f);
  nan[1234] = std::numeric_limits<float>::quiet_NaN();
  write_sound(dir + "/nan.wav", SF_FORMAT_WAV | SF_FORMAT_FLOAT, 1, 30720, nan);
  expect_bad(run(dir + "/nan.wav"), "nan.wav");
  expect_bad(run(reference_file("audio/synth_clicks_120bpm.wav"), "bailando30"), "bailando30");
  const auto r = run_m2c({"features", "--audio", reference_file("audio/synth_clicks_120bpm.wav")});
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_EQ(r.err.rfind("error: ", 0), 0u) << r.err;
}

}  // namespace
