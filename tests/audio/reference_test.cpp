// The Bailando feature pipeline against librosa 0.8.1's outputs in tests/data/reference/audio:
// every clip at both rates, every stage and every intermediate stored there. Bounds are issue 9's:
// MFCC <= 2e-3 abs, delta <= 1e-3, chroma <= 1e-4, onset envelope <= 1e-3, tempogram <= 1e-4,
// intermediates <= 1e-5 relative to their maxima; beats, one-hot, tempo and tuning identical.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "common/test_util.h"
#include "m2c/audio/decode.h"
#include "m2c/audio/features.h"
#include "m2c/io/file.h"
#include "m2c/io/npy.h"

namespace m2c::audio {
namespace {

using nlohmann::json;

const char* const kClips[] = {
    "metal_sectoid_metal_madness",  "electronic_etr_freezing_point", "blues_lincity_city_blues",
    "drums_btanks_batterie",        "synth_tone_a440_harmonics",     "synth_clicks_120bpm",
    "synth_noise_bursts_120bpm",
};

std::vector<double> flat(const json& j) {
  std::vector<double> out;
  if (j.is_array()) {
    for (const auto& e : j) {
      if (e.is_array()) {
        for (const auto& x : e) out.push_back(x.get<double>());
      } else {
        out.push_back(e.get<double>());
      }
    }
  } else if (j.is_number()) {
    out.push_back(j.get<double>());
  }
  return out;
}

template <class M>
std::vector<double> first_rows(const M& m, int64_t rows) {
  std::vector<double> out;
  for (int64_t r = 0; r < std::min(rows, m.rows); ++r)
    for (int64_t c = 0; c < m.cols; ++c) out.push_back(static_cast<double>(m(r, c)));
  return out;
}
template <class T>
std::vector<double> to_d(const std::vector<T>& v) {
  return std::vector<double>(v.begin(), v.end());
}

double max_abs_diff(const std::vector<double>& a, const std::vector<double>& b) {
  double m = 0;
  for (size_t i = 0; i < std::min(a.size(), b.size()); ++i) m = std::max(m, std::abs(a[i] - b[i]));
  return m;
}
double max_abs(const std::vector<double>& a) {
  double m = 0;
  for (double x : a) m = std::max(m, std::abs(x));
  return m;
}

struct Case {
  std::string clip;
  bool low;  // 3840 Hz set
};

class ReferenceTest : public ::testing::TestWithParam<Case> {};

// Checks `got` against the reference key within `bound`, absolute or relative to max|want|.
::testing::AssertionResult close(const std::string& what, const std::vector<double>& got,
                                 const std::vector<double>& want, double bound, bool relative) {
  if (got.size() != want.size())
    return ::testing::AssertionFailure() << what << ": size " << got.size() << " vs reference " << want.size();
  const double d = max_abs_diff(got, want);
  const double scale = relative ? max_abs(want) : 1.0;
  const double err = relative ? (scale > 0 ? d / scale : d) : d;
  std::printf("  %-34s %s err %.3g (bound %.0e)\n", what.c_str(), relative ? "rel" : "abs", err, bound);
  if (err <= bound) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << what << ": " << (relative ? "relative" : "absolute") << " error " << err
                                       << " exceeds " << bound;
}

TEST_P(ReferenceTest, MatchesLibrosa) {
  const Case& cs = GetParam();
  const std::string stem = cs.clip + (cs.low ? ".sr3840" : "");
  const json ref = json::parse(io::read_text_file(testing::reference_file("audio/" + stem + ".features.json")));
  const FeatureConfig cfg = feature_preset(cs.low ? "bailando7.5" : "bailando60");
  const Audio a = decode_audio(testing::reference_file("audio/" + stem + ".wav"));
  ASSERT_EQ(a.sr, cfg.sr);
  ASSERT_EQ(static_cast<int64_t>(a.samples.size()), ref["params"]["input"]["samples"].get<int64_t>());
  const Features f = extract_features(a.samples, cfg);
  std::printf("%s\n", stem.c_str());
  const int64_t T = ref["n_frames"].get<int64_t>();
  ASSERT_EQ(f.n_frames, T);
  // The 438-d pieces.
  EXPECT_TRUE(close("mfcc", first_rows(f.mfcc, T), flat(ref["mfcc"]), 2e-3, false));
  EXPECT_TRUE(close("mfcc_delta", first_rows(f.mfcc_delta, T), flat(ref["mfcc_delta"]), 1e-3, false));
  EXPECT_TRUE(close("chroma_cqt", first_rows(f.chroma, T), flat(ref["chroma_cqt"]), 1e-4, false));
  EXPECT_TRUE(close("onset_env", to_d(f.onset_env), flat(ref["onset_env"]), 1e-3, false));
  EXPECT_TRUE(close("tempogram", first_rows(f.tempogram, T), flat(ref["tempogram"]), 1e-4, false));
  // Discrete outputs: identical.
  EXPECT_EQ(f.beat_frames, ref["beat_frames"].get<std::vector<int64_t>>());
  EXPECT_EQ(to_d(f.onset_beat), flat(ref["onset_beat"]));
  EXPECT_EQ(f.beat_frames_untrimmed, ref["debug_beat_frames_untrimmed"].get<std::vector<int64_t>>());
  EXPECT_EQ(f.tempo, ref["tempo"].get<double>());
  EXPECT_EQ(f.tuning, ref["debug_tuning"].get<double>());
  // Intermediates, relative to their maxima.
  EXPECT_TRUE(close("debug_melspec_first40", first_rows(f.melspec, 40), flat(ref["debug_melspec_first40"]), 1e-5, true));
  EXPECT_TRUE(close("debug_melspec_ref_max", {f.melspec_ref_max}, flat(ref["debug_melspec_ref_max"]), 1e-5, true));
  EXPECT_TRUE(close("debug_melspec_db_first40", first_rows(f.melspec_db, 40), flat(ref["debug_melspec_db_first40"]), 1e-5, true));
  EXPECT_TRUE(close("debug_cqt_first40", first_rows(f.cqt_mag, 40), flat(ref["debug_cqt_first40"]), 1e-5, true));
  const std::vector<double> yh(f.y_harmonic.begin(), f.y_harmonic.begin() + 4096);
  const std::vector<double> yp(f.y_percussive.begin(), f.y_percussive.begin() + 4096);
  EXPECT_TRUE(close("debug_y_harmonic_first4096", yh, flat(ref["debug_y_harmonic_first4096"]), 1e-5, true));
  EXPECT_TRUE(close("debug_y_percussive_first4096", yp, flat(ref["debug_y_percussive_first4096"]), 1e-5, true));
  EXPECT_TRUE(close("debug_onset_melspec_db_first40", first_rows(f.onset_melspec_db, 40),
                    flat(ref["debug_onset_melspec_db_first40"]), 1e-5, true));
  if (ref["debug_beat_localscore"].is_null()) {
    EXPECT_TRUE(f.beat_localscore.empty());
    EXPECT_TRUE(f.beat_cumscore.empty());
    EXPECT_EQ(f.tempo, 0.0);
  } else {
    EXPECT_TRUE(close("debug_tempo_tg480_mean", f.tempo_tg_mean, flat(ref["debug_tempo_tg480_mean"]), 1e-5, true));
    EXPECT_TRUE(close("debug_beat_localscore", f.beat_localscore, flat(ref["debug_beat_localscore"]), 1e-5, true));
    EXPECT_TRUE(close("debug_beat_cumscore", f.beat_cumscore, flat(ref["debug_beat_cumscore"]), 1e-5, true));
  }
  // Resolved CQT parameters.
  const json& pc = ref["params"]["cqt"];
  EXPECT_NEAR(f.cqt_info.fmin_tuned, pc["fmin_tuned_hz"].get<double>(), 1e-9);
  EXPECT_NEAR(f.cqt_info.filter_cutoff, pc["filter_cutoff_hz"].get<double>(), 1e-6);
  EXPECT_EQ(f.cqt_info.early_downsample_count, pc["early_downsample_count"].get<int>());
  ASSERT_EQ(f.cqt_info.octaves.size(), pc["per_octave"].size());
  for (size_t i = 0; i < f.cqt_info.octaves.size(); ++i) {
    const json& po = pc["per_octave"][i];
    EXPECT_EQ(f.cqt_info.octaves[i].sr, po["sr"].get<double>()) << "octave " << i;
    EXPECT_EQ(f.cqt_info.octaves[i].hop_length, po["hop_length"].get<int>()) << "octave " << i;
    EXPECT_EQ(f.cqt_info.octaves[i].n_samples, po["n_samples"].get<int64_t>()) << "octave " << i;
    EXPECT_EQ(f.cqt_info.octaves[i].n_fft, po["n_fft"].get<int>()) << "octave " << i;
    EXPECT_EQ(f.cqt_info.octaves[i].nnz, po["nnz_fft_basis"].get<int>()) << "octave " << i;
  }
  // The (T, 438) array against CLIP.feat438.npy, block by block with the same bounds.
  const io::NdArray npy = io::read_npy(testing::reference_file("audio/" + stem + ".feat438.npy"));
  ASSERT_EQ(npy.shape, (std::vector<int64_t>{T, 438}));
  const std::vector<double> want = npy.to_f64();
  const std::vector<float> got = f.concat();
  ASSERT_EQ(got.size(), want.size());
  struct Block { int lo, hi; double bound; const char* name; };
  const Block blocks[] = {{0, 20, 2e-3, "npy mfcc"}, {20, 40, 1e-3, "npy delta"}, {40, 52, 1e-4, "npy chroma"},
                          {52, 53, 1e-3, "npy onset"}, {53, 54, 0.0, "npy beat"}, {54, 438, 1e-4, "npy tempogram"}};
  for (const Block& b : blocks) {
    double m = 0;
    for (int64_t t = 0; t < T; ++t)
      for (int j = b.lo; j < b.hi; ++j) m = std::max(m, std::abs(got[t * 438 + j] - want[t * 438 + j]));
    EXPECT_LE(m, b.bound) << b.name;
  }
}

std::vector<Case> all_cases() {
  std::vector<Case> v;
  for (const char* c : kClips) {
    v.push_back({c, false});
    v.push_back({c, true});
  }
  return v;
}

INSTANTIATE_TEST_SUITE_P(AllClips, ReferenceTest, ::testing::ValuesIn(all_cases()),
                         [](const ::testing::TestParamInfo<Case>& i) {
                           return i.param.clip + (i.param.low ? "_sr3840" : "_sr30720");
                         });

}  // namespace
}  // namespace m2c::audio
