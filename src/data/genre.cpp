// The nearest-centroid genre classifier (see genre.h).
#include "m2c/data/genre.h"

#include <algorithm>
#include <cmath>
#include <map>

#include "m2c/base/error.h"
#include "m2c/data/cache.h"
#include "m2c/eval/bas.h"
#include "m2c/io/npy.h"

namespace m2c::data {

template <class R>
GenreFeatureVec genre_features(const R* p, int64_t T) {  // p: (T, 24, 3)
  M2C_CHECK(T >= 90, "genre features: ", T, " frames, need at least 90");
  std::vector<double> j(static_cast<size_t>(T) * 72);
  for (size_t i = 0; i < j.size(); ++i) {
    j[i] = static_cast<double>(p[i]);
    M2C_CHECK(std::isfinite(j[i]), "genre features: non-finite joint value at frame ", i / 72);
  }
  const int fps = 60;
  // Tempo from the autocorrelation of the mean joint speed curve.
  std::vector<double> speed = eval::joint_speed_curve<double>(j.data(), T);
  double mean = 0;
  for (double v : speed) mean += v;
  mean /= static_cast<double>(speed.size());
  for (double& v : speed) v -= mean;
  const int lo = 20, hi = 45;
  std::vector<double> ac(hi + 2, 0.0);
  for (int lag = lo - 1; lag <= hi + 1; ++lag)
    for (size_t t = 0; t + lag < speed.size(); ++t) ac[lag] += speed[t] * speed[t + lag];
  int best = lo;
  for (int lag = lo; lag <= hi; ++lag)
    if (ac[lag] > ac[best]) best = lag;
  double period = best;
  const double den = ac[best - 1] - 2 * ac[best] + ac[best + 1];
  if (den < 0) period += std::clamp(0.5 * (ac[best - 1] - ac[best + 1]) / den, -0.5, 0.5);
  // Mean speeds of body parts and the root.
  auto at = [&](int64_t t, int joint, int c) {
    return j[static_cast<size_t>((t * 24 + joint) * 3 + c)];
  };
  auto part_speed = [&](std::initializer_list<int> ids) {
    double s = 0;
    for (int64_t t = 0; t + 1 < T; ++t)
      for (int i : ids) {
        double d2 = 0;
        for (int c = 0; c < 3; ++c) d2 += std::pow(at(t + 1, i, c) - at(t, i, c), 2);
        s += std::sqrt(d2);
      }
    return s * fps / (static_cast<double>(T - 1) * static_cast<double>(ids.size()));
  };
  double root_h = 0, root_v = 0, wrist = 0;
  for (int64_t t = 0; t + 1 < T; ++t) {
    root_h += std::hypot(at(t + 1, 0, 0) - at(t, 0, 0), at(t + 1, 0, 2) - at(t, 0, 2));
    root_v += std::fabs(at(t + 1, 0, 1) - at(t, 0, 1));
  }
  for (int64_t t = 0; t < T; ++t) wrist += (at(t, 20, 1) + at(t, 21, 1)) / 2 - at(t, 0, 1);
  const double n = static_cast<double>(T - 1);
  return {60.0 * fps / period,
          part_speed({1, 2, 4, 5, 7, 8, 10, 11}),
          part_speed({16, 17, 18, 19, 20, 21}),
          root_h * fps / n,
          root_v * fps / n,
          wrist / static_cast<double>(T)};
}

template GenreFeatureVec genre_features<float>(const float*, int64_t);
template GenreFeatureVec genre_features<double>(const double*, int64_t);

void GenreClassifier::fit(const std::vector<GenreFeatureVec>& features,
                          const std::vector<std::string>& genres) {
  M2C_CHECK(features.size() == genres.size() && !features.empty(),
            "genre classifier: ", features.size(), " feature vectors for ", genres.size(),
            " labels");
  std::map<std::string, std::vector<const GenreFeatureVec*>> by;
  for (size_t i = 0; i < features.size(); ++i) by[genres[i]].push_back(&features[i]);
  M2C_CHECK(by.size() >= 2, "genre classifier: need at least two genres, got ", by.size());
  genres_.clear();
  std::vector<GenreFeatureVec> means;
  GenreFeatureVec var{};
  for (const auto& [g, fs] : by) {
    GenreFeatureVec m{};
    for (const auto* f : fs)
      for (int k = 0; k < kGenreFeatures; ++k) m[k] += (*f)[k] / static_cast<double>(fs.size());
    for (const auto* f : fs)
      for (int k = 0; k < kGenreFeatures; ++k) var[k] += std::pow((*f)[k] - m[k], 2);
    genres_.push_back(g);
    means.push_back(m);
  }
  const double dof = std::max<double>(1.0, static_cast<double>(features.size() - by.size()));
  for (int k = 0; k < kGenreFeatures; ++k) scale_[k] = std::sqrt(var[k] / dof) + 1e-9;
  centroids_ = means;
  for (auto& c : centroids_)
    for (int k = 0; k < kGenreFeatures; ++k) c[k] /= scale_[k];
}

std::string GenreClassifier::predict(const GenreFeatureVec& f) const {
  M2C_CHECK(!centroids_.empty(), "genre classifier: predict before fit");
  size_t best = 0;
  double best_d = INFINITY;
  for (size_t g = 0; g < centroids_.size(); ++g) {
    double d = 0;
    for (int k = 0; k < kGenreFeatures; ++k) d += std::pow(f[k] / scale_[k] - centroids_[g][k], 2);
    if (d < best_d) {
      best_d = d;
      best = g;
    }
  }
  return genres_[best];
}

GenreClassifier fit_genre_classifier(const Cache& cache) {
  std::vector<GenreFeatureVec> fs;
  std::vector<std::string> gs;
  for (const std::string& seq : cache.split("train")) {
    const io::NdArray a = io::read_npy(cache.joints_path(seq));
    const std::vector<float> j = a.to_f32();
    fs.push_back(genre_features(j.data(), a.shape[0]));
    gs.push_back(cache.genre_of(seq));
  }
  GenreClassifier c;
  c.fit(fs, gs);
  return c;
}

}  // namespace m2c::data
