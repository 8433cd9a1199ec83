// The Bailando evaluation protocol end to end (DESIGN §2 `m2c evaluate`, §6; REFERENCE.md §4):
// pred and GT motion folders -> per-sequence features (GT cached by content) -> FID_k, FID_g,
// Div_k, Div_g (+ the GT diversities) and, with a music folder, the Beat Align Score.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "m2c/eval/bas.h"
#include "m2c/eval/features.h"
#include "m2c/eval/metrics.h"

namespace m2c::eval {

struct EvalConfig {
  int64_t crop_frames = 1200;  // pred frames used for FID/Div (Bailando: the first 1200 = 20 s)
  int beat_column = 53;
  double bas_smooth_sigma = 5.0;
  double bas_sigma = 3.0;
  bool gt_diversity = true;  // also compute gt_div_k / gt_div_g (O(n_gt²) distances)
  bool use_cache = true;
  std::string cache_dir;           // "" = <gt>/.m2c_feature_cache
  bool cache_trust_stamps = true;  // reuse a file's content key while its stat stamp is unchanged

  template <class V>
  void fields(V& v) {
    v(crop_frames, "crop_frames", "[0,inf)",
      "pred frames kept for FID/Div (0 = all); Bailando crops to 1200 (20 s at 60 fps)");
    v(beat_column, "beat_column", "[0,inf)", "music feature column holding the beat one-hot");
    v(bas_smooth_sigma, "bas_smooth_sigma", "(0,inf)",
      "sigma (frames) of the Gaussian smoothing of the joint speed curve");
    v(bas_sigma, "bas_sigma", "(0,inf)", "sigma (frames) of the beat-distance kernel");
    v(gt_diversity, "gt_diversity", "", "also report the GT set's diversity (gt_div_k/g)");
    v(use_cache, "use_cache", "", "cache GT features by file content");
    v(cache_dir, "cache_dir", "", "GT feature cache folder; empty = <gt>/.m2c_feature_cache");
    v(cache_trust_stamps, "cache_trust_stamps", "",
      "skip re-hashing a GT file whose path, inode, size, mtime and ctime are unchanged");
  }
};

struct SeqReport {
  std::string stem, path;
  int64_t frames = 0;
  SeqFeatures features;
  std::optional<BasDetail> bas;
  double dist_k = 0, dist_g = 0;  // ‖normalised feature‖ = distance to the GT mean in GT std units
};

struct EvalResult {
  double fid_k = 0, fid_g = 0, div_k = 0, div_g = 0;
  std::optional<double> gt_div_k, gt_div_g, bas;
  int64_t n_pred = 0, n_gt = 0;
  // GT feature dimensions with std 0 over the GT set (normalised by 1e-10: a corpus that cannot
  // measure them; each is also a warning).
  int constant_gt_kinetic = 0, constant_gt_geometric = 0;
  std::vector<SeqReport> pred;        // sorted by file name
  std::vector<std::string> warnings;  // stated degenerate cases (also logged)
  int64_t cache_hits = 0, cache_misses = 0;
  std::string cache_path;
  double seconds = 0;
};

// Metrics from features already computed. `pred` may carry BAS details (bas is their mean when
// every pred has one). Throws when n_pred < 2 or n_gt < 2 (covariances undefined); n_gt <= dim
// adds a warning (the GT covariance is singular: FID stays finite but is a poor estimate).
EvalResult evaluate_features(std::vector<SeqReport> pred, const std::vector<SeqFeatures>& gt,
                             const EvalConfig& cfg);

// The whole protocol over folders. music_dir empty = no BAS; otherwise every pred stem needs a
// `<music_dir>/<stem>.npy` (or `.json`) music feature.
EvalResult evaluate_dirs(const std::string& pred_dir, const std::string& gt_dir,
                         const std::string& music_dir, const EvalConfig& cfg);

// {"fid_k","fid_g","div_k","div_g","bas" (only with music),"n_pred","n_gt","gt_div_k","gt_div_g",
//  "warnings", and with per_seq "per_seq": [{stem, frames, bas, dist_k, dist_g}, ...]}.
nlohmann::json result_json(const EvalResult& r, bool per_seq);
// The human-readable table of the same numbers.
std::string result_table(const EvalResult& r, bool per_seq);

}  // namespace m2c::eval
