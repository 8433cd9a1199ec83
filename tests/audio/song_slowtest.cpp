// Regression pin for the speed work on the feature extractor (issue 9): the full 438-d output and
// the main intermediates of a 240-s "song" (a reference clip tiled, exactly as m2c_bench features
// builds it) must stay byte-identical. The FNV-1a hashes below were recorded with the extractor
// as it was before the Session 3 optimisations (its clip outputs are those pinned against librosa
// by reference_test.cpp); any change of any bit fails here.
// The hashes hold for the build flavor they were recorded in: Release (-O3) GCC with AVX-512 and
// no sanitizer. Another flavor (the -O2 sanitizer build, an AVX2-only machine, clang) contracts and
// vectorises some float expressions differently, so there the same songs are checked for
// identical bits between 1 and 2 threads and between two runs instead (the reference tests in
// reference_test.cpp hold for every flavor).
#include <gtest/gtest.h>

#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

#include "common/test_util.h"
#include "m2c/audio/decode.h"
#include "m2c/audio/features.h"
#include "m2c/base/parallel.h"

namespace m2c::audio {
namespace {

uint64_t fnv1a(const void* data, size_t bytes, uint64_t h = 1469598103934665603ull) {
  const unsigned char* p = static_cast<const unsigned char*>(data);
  for (size_t i = 0; i < bytes; ++i) {
    h ^= p[i];
    h *= 1099511628211ull;
  }
  return h;
}
template <class V>
uint64_t hash_vec(const V& v) {
  return fnv1a(v.data(), v.size() * sizeof(v[0]));
}

struct SongHashes {
  uint64_t feat438, harmonic, percussive, melspec, cqt_mag, onset_mel_db, tempogram, beats;
  double tuning, tempo;
};

SongHashes song_hashes(const std::string& clip, const std::string& preset, double seconds) {
  const Audio a = decode_audio(testing::reference_file(clip));
  const FeatureConfig c = feature_preset(preset);
  std::vector<float> song(static_cast<size_t>(seconds * c.sr));
  for (size_t i = 0; i < song.size(); ++i) song[i] = a.samples[i % a.samples.size()];
  const Features f = extract_features(song, c);
  SongHashes h{hash_vec(f.concat()),   hash_vec(f.y_harmonic),       hash_vec(f.y_percussive),
               hash_vec(f.melspec.v),  hash_vec(f.cqt_mag.v),        hash_vec(f.onset_melspec_db.v),
               hash_vec(f.tempogram.v), hash_vec(f.beat_frames),     f.tuning,
               f.tempo};
  std::printf("%s %s %.0f s: feat438 %016llx harmonic %016llx percussive %016llx melspec %016llx cqt %016llx "
              "onset_mel %016llx tempogram %016llx beats %016llx tuning %.17g tempo %.17g (T %lld)\n",
              clip.c_str(), preset.c_str(), seconds, static_cast<unsigned long long>(h.feat438),
              static_cast<unsigned long long>(h.harmonic), static_cast<unsigned long long>(h.percussive),
              static_cast<unsigned long long>(h.melspec), static_cast<unsigned long long>(h.cqt_mag),
              static_cast<unsigned long long>(h.onset_mel_db), static_cast<unsigned long long>(h.tempogram),
              static_cast<unsigned long long>(h.beats), h.tuning, h.tempo, static_cast<long long>(f.n_frames));
  return h;
}

#if defined(M2C_BUILD_TYPE) && defined(__AVX512F__) && defined(__GNUC__) && !defined(__clang__) && \
    !defined(__SANITIZE_ADDRESS__)
const bool kPinnedFlavor = std::string(M2C_BUILD_TYPE) == "Release";
#else
const bool kPinnedFlavor = false;
#endif

void expect_same_hashes(const SongHashes& got, const SongHashes& want) {
  EXPECT_EQ(got.feat438, want.feat438);
  EXPECT_EQ(got.harmonic, want.harmonic);
  EXPECT_EQ(got.percussive, want.percussive);
  EXPECT_EQ(got.melspec, want.melspec);
  EXPECT_EQ(got.cqt_mag, want.cqt_mag);
  EXPECT_EQ(got.onset_mel_db, want.onset_mel_db);
  EXPECT_EQ(got.tempogram, want.tempogram);
  EXPECT_EQ(got.beats, want.beats);
  EXPECT_EQ(got.tuning, want.tuning);
  EXPECT_EQ(got.tempo, want.tempo);
}

// The pinned hashes in the pinned flavor; otherwise a run on 1 thread and one on 2 threads of the
// same song must agree bit for bit.
void expect_hashes(const std::string& clip, const std::string& preset, double seconds,
                   const SongHashes& pinned) {
  if (kPinnedFlavor) {
    expect_same_hashes(song_hashes(clip, preset, seconds), pinned);
    return;
  }
  std::printf("build flavor other than the pinned one: checking 1 vs 2 threads instead\n");
  const int before = num_threads();
  set_num_threads(1);
  const SongHashes one = song_hashes(clip, preset, seconds);
  set_num_threads(2);
  expect_same_hashes(song_hashes(clip, preset, seconds), one);
  set_num_threads(before);
}

TEST(AudioSong, Song240sAt60FpsIsBitIdenticalToThePinnedOutput) {
  const SongHashes want{0x1983cebe4c9eeb7full, 0x06c8d048400689fcull, 0x79596bdf6a5f7eb7ull,
                        0xece0d9d478d137eeull, 0x4ee511f5a0b07469ull, 0x93ef6baf72580a03ull,
                        0x8c537288a351465full, 0x2dde577dded27e9aull, -0.049999999999999989,
                        70.588235294117652};
  expect_hashes("audio/blues_lincity_city_blues.wav", "bailando60", 240.0, want);
}

TEST(AudioSong, Song240sAt7_5FpsIsBitIdenticalToThePinnedOutputOnOneAndTwoThreads) {
  // The noise bursts exercise the onset/beat/tempogram path at 7.5 fps (zero on real music).
  const SongHashes bursts{0xa672973ed8ae73eaull, 0xa3072b1dfc36ff70ull, 0x76d28055c2ab074cull,
                          0x58c022bb1292dc80ull, 0x080b31114d00b9f9ull, 0xc481afe045d10bc1ull,
                          0xb9aa20e130e86380ull, 0x1df2c4b56f2708bdull, 0.07999999999999996, 112.5};
  const SongHashes blues{0xf42fc8ee16333e6eull, 0xda2f881ac8ac1317ull, 0x4e3299fffe2913b5ull,
                         0xab549e2dad65a491ull, 0x7ee53288f7add268ull, 0xd1ab92a732b2d450ull,
                         0x2d584251a4fe1383ull, 0x14650fb0739d0383ull, 0.060000000000000053, 0.0};
  const int before = num_threads();
  // In another flavor expect_hashes itself compares 1 with 2 threads: one pass is enough.
  for (int threads : kPinnedFlavor ? std::vector<int>{1, 2} : std::vector<int>{before}) {
    set_num_threads(threads);
    expect_hashes("audio/synth_noise_bursts_120bpm.sr3840.wav", "bailando7.5", 240.0, bursts);
    expect_hashes("audio/blues_lincity_city_blues.sr3840.wav", "bailando7.5", 240.0, blues);
  }
  set_num_threads(before);
}

}  // namespace
}  // namespace m2c::audio
