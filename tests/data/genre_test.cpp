// The nearest-centroid genre classifier (data/genre.h): its tempo feature reads the period of a
// motion's speed curve, it separates clusters, and it rejects bad input.
#include "m2c/data/genre.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "m2c/base/error.h"

namespace m2c::data {
namespace {

// (T, 24, 3) joints: every joint swings sideways as x = A cos(pi t / P) (speed minima every P
// frames), the root also bobbing by `bob`, the wrists lifted by `lift`.
std::vector<double> swing(int64_t T, double P, double A, double bob, double lift) {
  std::vector<double> j(static_cast<size_t>(T) * 72);
  for (int64_t t = 0; t < T; ++t)
    for (int k = 0; k < 24; ++k) {
      double* p = j.data() + (t * 24 + k) * 3;
      p[0] = 0.1 * k + A * std::cos(M_PI * t / P);
      p[1] = 0.05 * k + bob * std::cos(M_PI * t / P) + ((k == 20 || k == 21) ? lift : 0.0);
      p[2] = 0.0;
    }
  return j;
}

TEST(GenreFeatures, TempoFromTheSpeedCurve) {
  for (double bpm : {96.0, 110.0, 125.0}) {
    const double P = 3600.0 / bpm;  // frames per beat
    const auto j = swing(1200, P, 0.1, 0.02, 0.0);
    const GenreFeatureVec f = genre_features(j.data(), 1200);
    EXPECT_NEAR(f[0], bpm, 1.5) << bpm;
    EXPECT_GT(f[1], 0.0);
    EXPECT_GT(f[4], 0.0);  // the root bobs
  }
  const auto j = swing(300, 30, 0.1, 0.0, 0.3);
  const std::vector<float> jf(j.begin(), j.end());
  const GenreFeatureVec a = genre_features(j.data(), 300), b = genre_features(jf.data(), 300);
  for (int k = 0; k < kGenreFeatures; ++k)
    EXPECT_NEAR(a[k], b[k], 1e-3 * (1 + std::fabs(a[k]))) << k;
  EXPECT_NEAR(a[5], 0.3 + 0.05 * 20.5, 1e-9);  // mean wrist height above the pelvis
}

TEST(GenreClassifier, SeparatesClustersDeterministically) {
  std::vector<GenreFeatureVec> fs;
  std::vector<std::string> gs;
  for (int i = 0; i < 12; ++i) {
    const double d = 0.01 * (i % 4);
    fs.push_back({100 + d, 0.5, 0.6, 0.1, 0.05, 0.2});
    gs.push_back("BR");
    fs.push_back({125 + d, 0.7, 0.5, 0.3, 0.1, 0.1});
    gs.push_back("HO");
  }
  GenreClassifier c;
  c.fit(fs, gs);
  EXPECT_EQ(c.genres(), (std::vector<std::string>{"BR", "HO"}));
  EXPECT_EQ(c.predict(GenreFeatureVec{101, 0.5, 0.6, 0.1, 0.05, 0.2}), "BR");
  EXPECT_EQ(c.predict(GenreFeatureVec{123, 0.7, 0.5, 0.3, 0.1, 0.1}), "HO");
  GenreClassifier c2;
  c2.fit(fs, gs);
  EXPECT_EQ(c2.centroids(), c.centroids());
  EXPECT_EQ(c2.scale(), c.scale());
  const auto j = swing(600, 3600.0 / 125, 0.1, 0.02, 0.0);
  EXPECT_FALSE(c.predict(j.data(), 600).empty());
}

TEST(GenreClassifier, RejectsBadInput) {
  GenreClassifier c;
  EXPECT_THROW(c.predict(GenreFeatureVec{}), Error);                                 // before fit
  EXPECT_THROW(c.fit({GenreFeatureVec{}, GenreFeatureVec{}}, {"BR", "BR"}), Error);  // one genre
  EXPECT_THROW(c.fit({GenreFeatureVec{}}, {"BR", "HO"}), Error);                     // sizes
  const auto j = swing(60, 30, 0.1, 0.0, 0.0);
  EXPECT_THROW(genre_features(j.data(), 60), Error);  // too short
}

}  // namespace
}  // namespace m2c::data
