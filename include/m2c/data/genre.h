// A nearest-centroid genre classifier on simple motion features, fitted on joints + genre labels
// (e.g. the train split of a cache) and applied to any (T, 24, 3) dance, such as a generated one.
// Deterministic: no random draws; centroids are means, the scale is a pooled standard deviation.
//
// Features of a motion (joints in metres, y up, 60 fps; T >= 90 frames):
//   0 tempo: 3600 / P in beats per minute, P the lag in [20, 45] frames (80-180 bpm) with the
//     largest autocorrelation of the mean joint speed curve (REFERENCE §4.6's kinetic curve, mean
//     removed), refined by a parabola through the peak;
//   1-3 mean speed (m/s) of the legs (hips, knees, ankles, toes), the arms (shoulders, elbows,
//     wrists) and the root's horizontal motion;
//   4 mean |vertical speed| of the root (m/s);
//   5 mean height of the wrists above the pelvis (m).
// Each feature is divided by its pooled within-genre standard deviation over the fitting set
// (so the units do not matter), and a motion gets the genre of the nearest centroid (Euclidean;
// ties go to the genre that sorts first).
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace m2c::data {

class Cache;

constexpr int kGenreFeatures = 6;
using GenreFeatureVec = std::array<double, kGenreFeatures>;

// joints: (T, 24, 3). Throws if T < 90 or a value is not finite.
template <class R>
GenreFeatureVec genre_features(const R* joints, int64_t T);

class GenreClassifier {
 public:
  // Needs at least two genres; features[i] belongs to genres[i].
  void fit(const std::vector<GenreFeatureVec>& features, const std::vector<std::string>& genres);
  std::string predict(const GenreFeatureVec& f) const;
  template <class R>
  std::string predict(const R* joints, int64_t T) const {
    return predict(genre_features(joints, T));
  }
  const std::vector<std::string>& genres() const { return genres_; }  // sorted
  const std::vector<GenreFeatureVec>& centroids() const { return centroids_; }
  const GenreFeatureVec& scale() const { return scale_; }

 private:
  std::vector<std::string> genres_;
  std::vector<GenreFeatureVec> centroids_;  // in scaled units
  GenreFeatureVec scale_{};
};

// Fits on the cache's "train" split (joints + the manifest's genre of each sequence).
GenreClassifier fit_genre_classifier(const Cache& cache);

}  // namespace m2c::data
