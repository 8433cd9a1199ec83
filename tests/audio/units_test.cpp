// Unit tests of the audio stages: constants, properties and goldens (the end-to-end librosa
// comparison is reference_test.cpp).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <random>
#include <thread>
#include <vector>

#include "common/test_util.h"
#include "m2c/audio/cqt.h"
#include "m2c/audio/decode.h"
#include "m2c/audio/features.h"
#include "m2c/audio/fft.h"
#include "m2c/audio/hpss.h"
#include "m2c/audio/pitch.h"
#include "m2c/audio/spectral.h"
#include "m2c/base/error.h"
#include "m2c/base/parallel.h"
#include "m2c/io/config.h"
#include "m2c/io/npy.h"

namespace m2c::audio {
namespace {

std::vector<float> noise(size_t n, unsigned seed, float amp = 0.5f) {
  std::mt19937 g(seed);
  std::uniform_real_distribution<float> u(-amp, amp);
  std::vector<float> v(n);
  for (float& x : v) x = u(g);
  return v;
}

TEST(Audio, ReflectIndexIsNumpyReflect) {
  // np.pad(np.arange(3), 7, mode='reflect') = [1 2 1 0 1 2 1 | 0 1 2 | 1 0 1 2 1 0 1]
  const int want[] = {1, 2, 1, 0, 1, 2, 1, 0, 1, 2, 1, 0, 1, 2, 1, 0, 1};
  for (int i = -7; i < 10; ++i) EXPECT_EQ(reflect_index(i, 3), want[i + 7]) << i;
}

TEST(Audio, LinspaceAndTuningBinEdgesAreNumpys) {
  // np.linspace(-0.5, 0.5, 101)[54], [56], [58] (the reference's debug_tuning values)
  const std::vector<double> e = linspace(-0.5, 0.5, 101);
  EXPECT_EQ(e[54], 0.040000000000000036);
  EXPECT_EQ(e[56], 0.06000000000000005);
  EXPECT_EQ(e[58], 0.07999999999999996);
  EXPECT_EQ(e[100], 0.5);
}

TEST(Audio, SlaneyMelScale) {
  // Slaney: linear 200/3 Hz per mel below 1 kHz, log above; 1000 Hz = 15 mel.
  EXPECT_DOUBLE_EQ(hz_to_mel(1000.0, false), 15.0);
  EXPECT_DOUBLE_EQ(hz_to_mel(500.0, false), 7.5);
  EXPECT_NEAR(hz_to_mel(6400.0, false), 42.0, 1e-12);  // 15 + 27 at 6.4 kHz
  for (double f : {0.0, 123.4, 999.0, 1000.0, 4321.0, 15360.0}) {
    EXPECT_NEAR(mel_to_hz(hz_to_mel(f, false), false), f, 1e-9 * std::max(1.0, f));
    EXPECT_NEAR(mel_to_hz(hz_to_mel(f, true), true), f, 1e-9 * std::max(1.0, f));
  }
}

TEST(Audio, MelFilterbankSlaneyAreaAndEmptyFilters) {
  MelConfig mc;
  const MatF fb = mel_filterbank(30720, 2048, mc);
  ASSERT_EQ(fb.rows, 128);
  ASSERT_EQ(fb.cols, 1025);
  for (float v : fb.v) EXPECT_GE(v, 0.0f);
  // fmax 11025 at sr 3840 (onset_strength's default above Nyquist): filters 64..127 are empty.
  mc.fmax = 11025;
  const MatF lo = mel_filterbank(3840, 2048, mc);
  for (int m = 0; m < 128; ++m) {
    float mx = 0;
    for (int k = 0; k < 1025; ++k) mx = std::max(mx, lo(m, k));
    if (m < 64) EXPECT_GT(mx, 0.0f) << m;
    else EXPECT_EQ(mx, 0.0f) << m;
  }
}

TEST(Audio, StftParsevalAndIstftReconstruction) {
  const std::vector<float> y = noise(30000, 1);
  StftConfig c;
  const MatCF d = stft(y, c);
  ASSERT_EQ(d.rows, 1 + 30000 / 512);
  // Parseval on one interior frame: sum |X|^2 (one-sided, doubled) = n * sum (w x)^2.
  const std::vector<double> w = get_window("hann", 2048);
  const int64_t t = 20;
  double e_time = 0, e_freq = 0;
  for (int j = 0; j < 2048; ++j) e_time += std::pow(w[j] * y[t * 512 - 1024 + j], 2);
  for (int k = 0; k < 1025; ++k) e_freq += (k == 0 || k == 1024 ? 1.0 : 2.0) * std::norm(std::complex<double>(d(t, k)));
  EXPECT_NEAR(e_freq / 2048.0, e_time, 1e-5 * e_time);
  const std::vector<float> back = istft(d, c, static_cast<int64_t>(y.size()));
  ASSERT_EQ(back.size(), y.size());
  // librosa's istft yields 512 (T - 1) samples, then fix_length zero-pads to len(y).
  const size_t natural = 512 * static_cast<size_t>(d.rows - 1);
  double err = 0;
  for (size_t i = 0; i < natural; ++i) err = std::max(err, std::abs(static_cast<double>(back[i]) - y[i]));
  EXPECT_LT(err, 1e-5);
  for (size_t i = natural; i < y.size(); ++i) ASSERT_EQ(back[i], 0.0f) << i;
}

TEST(Audio, FftPlansAreSharedAndThreadSafe) {
  const std::vector<float> y = noise(20000, 2);
  StftConfig c;
  const MatCF ref = stft(y, c);
  const int plans = fftw_plan_count();
  std::vector<MatCF> outs(4);
  std::vector<std::thread> th;
  for (int i = 0; i < 4; ++i) th.emplace_back([&, i] { outs[i] = stft(y, c); });
  for (auto& t : th) t.join();
  for (const auto& o : outs) EXPECT_EQ(o.v, ref.v);
  EXPECT_EQ(fftw_plan_count(), plans);  // no new plans for a size already planned
}

// Brute-force median with scipy 'reflect' edges.
MatF brute_median(const MatF& x, int size) {
  MatF out(x.rows, x.cols);
  const int h = size / 2;
  const int64_t n = x.cols;
  for (int64_t r = 0; r < x.rows; ++r)
    for (int64_t t = 0; t < n; ++t) {
      std::vector<float> w;
      for (int j = -h; j <= h; ++j) {
        int64_t i = t + j, p = 2 * n, m = ((i % p) + p) % p;
        w.push_back(x(r, m < n ? m : p - 1 - m));
      }
      std::nth_element(w.begin(), w.begin() + h, w.end());
      out(r, t) = w[h];
    }
  return out;
}

TEST(Audio, SlidingMedianEqualsBruteForce) {
  for (int size : {1, 3, 31}) {
    for (int64_t cols : {5, 40, 300}) {
      MatF x(3, cols);
      std::mt19937 g(static_cast<unsigned>(size * 1000 + cols));
      std::uniform_int_distribution<int> u(0, 6);  // many ties
      for (float& v : x.v) v = static_cast<float>(u(g)) * 0.25f;
      EXPECT_EQ(median_filter_rows(x, size).v, brute_median(x, size).v) << size << " " << cols;
    }
  }
}

TEST(Audio, ColumnAndRowMediansEqualBruteForceOnEveryLaneGroup) {
  // 37 rows/cols: two full 16-lane groups plus a partial one; sizes around the SIMD limit (63)
  // and windows longer than the axis (multiple reflections).
  for (int size : {1, 5, 31, 63, 65}) {
    for (int64_t n : {7, 50}) {
      MatF x(37, n);
      std::mt19937 g(static_cast<unsigned>(size * 7919 + n));
      std::uniform_int_distribution<int> u(0, 9);
      for (float& v : x.v) v = static_cast<float>(u(g)) * 0.5f;
      EXPECT_EQ(median_filter_rows(x, size).v, brute_median(x, size).v) << size << " " << n;
      const MatF xt = transpose(x);  // (n, 37): median along the 37 rows
      EXPECT_EQ(median_filter_cols(xt, size).v, transpose(brute_median(x, size)).v) << size << " " << n;
    }
  }
}

TEST(Audio, ResampyKaiserFastTableMatchesGolden) {
  const std::vector<double> want = io::read_npy(testing::test_data_file("audio/resampy_kaiser_fast.npy")).to_f64();
  const std::vector<double>& got = resampy_kaiser_fast();
  ASSERT_EQ(got.size(), want.size());
  for (size_t i = 0; i < got.size(); ++i) ASSERT_NEAR(got[i], want[i], 1e-15) << i;
}

TEST(Audio, HalvingFastPathEqualsResampyLoop) {
  // resampy's loop written out directly (eta = 0 at ratio 1/2), float32 accumulation.
  const std::vector<float> x = noise(1001, 3);
  const std::vector<double>& win = resampy_kaiser_fast();
  const int64_t n = 1001, n_out = n / 2;
  std::vector<float> want(n_out);
  for (int64_t t = 0; t < n_out; ++t) {
    const int64_t c = 2 * t;
    float acc = 0;
    for (int64_t i = 0; i < std::min<int64_t>(c + 1, 32); ++i)
      acc = static_cast<float>(acc + 0.5 * win[256 * i] * x[c - i]);
    for (int64_t k = 0; k < std::min<int64_t>(n - c - 1, 31); ++k)
      acc = static_cast<float>(acc + 0.5 * win[256 + 256 * k] * x[c + 1 + k]);
    want[t] = acc;
  }
  EXPECT_EQ(resampy_resample(x, 2, 1), want);
  const std::vector<float> lib = librosa_resample(x, 2, 1, true);
  ASSERT_EQ(lib.size(), 501u);  // ceil(1001 / 2), zero-padded
  EXPECT_EQ(lib.back(), 0.0f);
  EXPECT_EQ(lib[7], want[7] / static_cast<float>(std::sqrt(0.5)));
}

TEST(Audio, DeltaAndMfccBasics) {
  MatF x(5, 1);
  const float v[] = {1, 4, 9, 16, 25};
  for (int t = 0; t < 5; ++t) x(t, 0) = v[t];
  const MatF d = delta(x, DeltaConfig{});
  EXPECT_FLOAT_EQ(d(0, 0), 4.0f);   // (9 - 1) / 2: line fitted to the first 3 frames
  EXPECT_FLOAT_EQ(d(2, 0), 6.0f);   // (16 - 4) / 2
  EXPECT_FLOAT_EQ(d(4, 0), 8.0f);   // (25 - 9) / 2
  MatF flat(2, 128, -40.0f);
  const MatF c = mfcc(flat, MfccConfig{});
  EXPECT_NEAR(c(0, 0), -40.0 * std::sqrt(128.0), 1e-3);  // ortho DC
  for (int k = 1; k < 20; ++k) EXPECT_NEAR(c(1, k), 0.0, 1e-4);
}

TEST(Audio, PresetsMatchConfigFile) {
  const io::Json file = io::load_config_file(std::string(M2C_SOURCE_DIR) + "/configs/features_bailando.json");
  for (const std::string& name : feature_preset_names()) {
    ASSERT_TRUE(file.contains(name)) << name;
    FeatureConfig c;
    io::from_json(c, file[name], name);
    EXPECT_EQ(io::to_json(c), io::to_json(feature_preset(name))) << name;
  }
  EXPECT_EQ(feature_preset("bailando60").cqt.n_octaves, 7);
  EXPECT_EQ(feature_preset("bailando7.5").cqt.n_octaves, 5);
  EXPECT_EQ(feature_preset("bailando7.5").sr, 3840.0);
  EXPECT_THROW(feature_preset("bailando30"), Error);
  FeatureConfig c;
  EXPECT_THROW(io::from_json(c, io::Json::parse(R"({"hpss": {"kernel": 31}})")), io::ConfigError);
}

TEST(Audio, ExtractRejectsShortAndNonFiniteAudio) {
  const FeatureConfig c = feature_preset("bailando60");
  EXPECT_THROW(extract_features(std::vector<float>(2047, 0.1f), c), Error);
  std::vector<float> y = noise(40000, 4);
  y[100] = std::numeric_limits<float>::infinity();
  EXPECT_THROW(extract_features(y, c), Error);
}

TEST(Audio, SilenceGivesLibrosaEdgeCases) {
  // All-zero audio: HPSS masks are 0.5 (both medians 0), tuning falls back to 0, beat_track
  // returns early, the tempogram is zero.
  const Features f = extract_features(std::vector<float>(30720, 0.0f), feature_preset("bailando60"));
  EXPECT_EQ(f.n_frames, 61);
  EXPECT_EQ(f.tuning, 0.0);
  EXPECT_EQ(f.tempo, 0.0);
  EXPECT_TRUE(f.beat_frames.empty());
  for (double v : f.tempogram.v) EXPECT_EQ(v, 0.0);
  for (float v : f.chroma.v) EXPECT_EQ(v, 0.0f);
  EXPECT_EQ(f.concat().size(), static_cast<size_t>(61 * 438));
}

}  // namespace
}  // namespace m2c::audio

namespace m2c::audio {
namespace {

TEST(Audio, ResultsDoNotDependOnThreadCount) {
  const Audio a = decode_audio(testing::reference_file("audio/synth_noise_bursts_120bpm.sr3840.wav"));
  const FeatureConfig c = feature_preset("bailando7.5");
  const int before = num_threads();
  set_num_threads(1);
  const std::vector<float> one = extract_features(a.samples, c).concat();
  set_num_threads(2);
  const std::vector<float> two = extract_features(a.samples, c).concat();
  set_num_threads(before);
  EXPECT_EQ(one, two);
}

}  // namespace
}  // namespace m2c::audio

namespace m2c::audio {
namespace {

TEST(Audio, FullFeatureAt60FpsDoesNotDependOnThreadCount) {
  // The 438-d output and every stored intermediate, bit for bit, on 1 and 2 threads.
  const Audio a = decode_audio(testing::reference_file("audio/blues_lincity_city_blues.wav"));
  const FeatureConfig c = feature_preset("bailando60");
  const int before = num_threads();
  set_num_threads(1);
  const Features one = extract_features(a.samples, c);
  set_num_threads(2);
  const Features two = extract_features(a.samples, c);
  set_num_threads(before);
  EXPECT_EQ(one.concat(), two.concat());
  EXPECT_EQ(one.y_harmonic, two.y_harmonic);
  EXPECT_EQ(one.y_percussive, two.y_percussive);
  EXPECT_EQ(one.melspec.v, two.melspec.v);
  EXPECT_EQ(one.cqt_mag.v, two.cqt_mag.v);
  EXPECT_EQ(one.onset_melspec_db.v, two.onset_melspec_db.v);
  EXPECT_EQ(one.tuning, two.tuning);
  EXPECT_EQ(one.tempo, two.tempo);
  EXPECT_EQ(one.beat_frames, two.beat_frames);
  EXPECT_EQ(one.beat_cumscore, two.beat_cumscore);
}

TEST(Audio, FusedStagesEqualTheUnfusedChain) {
  // The fused STFT/mel/HPSS paths must give the same bits as the stage-by-stage functions.
  const std::vector<float> y = noise(30000, 11);
  const StftConfig sc;
  const MatCF d = stft(y, sc);
  EXPECT_EQ(stft_magnitude(y, sc, 1.0).v, magnitude(d, 1.0).v);
  EXPECT_EQ(stft_magnitude(y, sc, 2.0).v, magnitude(d, 2.0).v);
  const MatF fb = mel_filterbank(22050.0, sc.n_fft, MelConfig{});
  const MatF want = apply_filterbank(fb, magnitude(d, 2.0));
  EXPECT_EQ(apply_filterbank_power(fb, d).v, want.v);
  EXPECT_EQ(stft_filterbank_power(y, sc, fb).v, want.v);
  const Pitches want_p = piptrack(magnitude(d, 1.0), 22050.0, sc.n_fft, PiptrackConfig{});
  const Pitches got_p = stft_piptrack(y, sc, 22050.0, PiptrackConfig{});
  EXPECT_FALSE(want_p.freq.empty());
  EXPECT_EQ(got_p.freq, want_p.freq);
  EXPECT_EQ(got_p.mag, want_p.mag);
  EXPECT_EQ(estimate_tuning_stft(y, sc, 22050.0, TuningConfig{}),
            estimate_tuning(magnitude(d, 1.0), 22050.0, sc.n_fft, TuningConfig{}));
  for (double margin : {1.0, 2.0}) {
    HpssConfig hc;
    hc.margin_harmonic = hc.margin_percussive = margin;
    const HpssSpectra hs = hpss_spectra(d, hc);
    const HpssSignals sig = hpss(y, sc, hc, &d);
    EXPECT_EQ(std::vector<float>(sig.harmonic.begin(), sig.harmonic.end()),
              istft(hs.harmonic, sc, static_cast<int64_t>(y.size())))
        << margin;
    EXPECT_EQ(std::vector<float>(sig.percussive.begin(), sig.percussive.end()),
              istft(hs.percussive, sc, static_cast<int64_t>(y.size())))
        << margin;
  }
}

}  // namespace
}  // namespace m2c::audio

namespace m2c::audio {
namespace {

TEST(Audio, StreamedStftHpssAndMelEqualTheStoredStftRoute) {
  // hpss_with_melspec computes the STFT inside the HPSS segments (several segments here, frames at
  // segment edges transformed twice) and must give the bits of stft + apply_filterbank_power + hpss,
  // on any thread count.
  const std::vector<float> y = noise(200000, 23);
  const StftConfig sc;
  const MatCF d = stft(y, sc);
  ASSERT_GT(d.rows, 3 * 128);  // more than three 128-hop segments
  const std::shared_ptr<const Filterbank> fb = cached_mel_filterbank(22050.0, sc.n_fft, MelConfig{});
  const MatF want_mel = apply_filterbank_power(mel_filterbank(22050.0, sc.n_fft, MelConfig{}), d);
  const HpssConfig hc;
  const HpssSignals want = hpss(y, sc, hc, &d);
  const int before = num_threads();
  for (int threads : {1, 2}) {
    set_num_threads(threads);
    const HpssMel got = hpss_with_melspec(y, sc, hc, *fb);
    EXPECT_EQ(got.melspec.rows, want_mel.rows);
    EXPECT_EQ(got.melspec.v, want_mel.v) << threads;
    EXPECT_EQ(got.signals.harmonic, want.harmonic) << threads;
    EXPECT_EQ(got.signals.percussive, want.percussive) << threads;
  }
  set_num_threads(before);
}

TEST(Audio, CachedSetupEqualsAFreshBuild) {
  const MelConfig mc;
  const std::shared_ptr<const Filterbank> a = cached_mel_filterbank(30720.0, 2048, mc);
  const std::shared_ptr<const Filterbank> b = cached_mel_filterbank(30720.0, 2048, mc);
  EXPECT_EQ(a.get(), b.get());  // built once
  EXPECT_EQ(a->fb.v, mel_filterbank(30720.0, 2048, mc).v);
  MelConfig other = mc;
  other.fmax = 11025.0;
  const std::shared_ptr<const Filterbank> c = cached_mel_filterbank(30720.0, 2048, other);
  EXPECT_NE(a.get(), c.get());
  EXPECT_EQ(c->fb.v, mel_filterbank(30720.0, 2048, other).v);
  // Each row's range holds all its non-zeros.
  for (int64_t m = 0; m < c->fb.rows; ++m)
    for (int64_t k = 0; k < c->fb.cols; ++k)
      if (c->fb(m, k) != 0.0f) {
        EXPECT_GE(k, c->lo[m]);
        EXPECT_LT(k, c->hi[m]);
      }
}

TEST(Audio, CqtMagnitudeEqualsMagnitudeOfCqtAndRepeatsExactly) {
  const std::vector<float> y = noise(3840 * 6, 31);
  CqtConfig cc;
  cc.n_octaves = 5;
  CqtInfo i1, i2;
  const MatF mag = cqt_magnitude(y, 3840.0, 0.03, cc, &i1);
  const MatF want = magnitude(cqt(y, 3840.0, 0.03, cc, &i2), 1.0);  // second call: cached basis
  EXPECT_EQ(mag.rows, want.rows);
  EXPECT_EQ(mag.v, want.v);
  ASSERT_EQ(i1.octaves.size(), 5u);
  EXPECT_EQ(i1.octaves[4].nnz, i2.octaves[4].nnz);
  EXPECT_EQ(i1.octaves[4].n_samples, i2.octaves[4].n_samples);
  // A different tuning is a different basis (not a stale cache entry).
  EXPECT_NE(cqt_magnitude(y, 3840.0, -0.2, cc).v, mag.v);
}

}  // namespace
}  // namespace m2c::audio
