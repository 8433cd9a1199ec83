// Bailando's Beat Align Score (REFERENCE.md §4.6, `utils/beat_align_score.py`): motion beats are
// the strict local minima of the mean joint speed smoothed by scipy.ndimage.gaussian_filter
// (σ = 5, truncate 4, mode reflect); music beats are the non-zero entries of the music feature's
// beat column (53) within the first T−1 frames; BAS = mean over music beats b of
// exp(−min_m (m − b)² / (2σ²)), σ = 3 frames. Arithmetic mirrors numpy/scipy on the motion's
// dtype (float32 speeds with numpy's pairwise joint mean, a double filter rounded to float32).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "m2c/eval/motion.h"

namespace m2c::eval {

// v[t] = mean_j ‖p[t+1, j] − p[t, j]‖, t = 0..T−2. p: (T, 24, 3).
template <class R>
std::vector<R> joint_speed_curve(const R* p, int64_t T);

// scipy.ndimage.gaussian_filter1d(x, sigma, mode='reflect', truncate) for a 1-D signal: weights
// exp(−x²/(2σ²)) normalised by their (pairwise) sum, radius int(truncate·σ + 0.5), computed in
// double with scipy's symmetric loop, rounded to R. Any length >= 1 (repeated reflection).
template <class R>
std::vector<R> gaussian_filter1d(const std::vector<R>& x, double sigma, double truncate = 4.0);

// Indices i in [1, n−2] with x[i] < x[i−1] and x[i] < x[i+1] (argrelextrema(np.less)).
template <class R>
std::vector<int64_t> strict_local_minima(const std::vector<R>& x);

// Frames i < limit where music[i, column] != 0. music: (T_music, C) with C > column, any
// numeric dtype, finite. Errors name `name`.
std::vector<int64_t> music_beat_frames(const io::NdArray& music, int column, int64_t limit,
                                       const std::string& name);

// (1/|B|) Σ_{b∈B} exp(−min_m (m − b)² / 2 / σ²). music_beats must be non-empty; with no motion
// beat the score is 0 (the limit of an infinitely distant beat; Bailando's code would crash).
double beat_align_score(const std::vector<int64_t>& music_beats,
                        const std::vector<int64_t>& motion_beats, double sigma_frames = 3.0);

struct BasConfig {
  int beat_column = 53;
  double smooth_sigma = 5.0;
  double sigma_frames = 3.0;
};

struct BasDetail {
  double score = 0;
  int64_t n_curve = 0;               // T − 1
  std::vector<int64_t> music_beats;  // after truncation to n_curve
  std::vector<int64_t> motion_beats;
};

// The full-length motion (no crop, no root subtraction) against its music feature. Throws when
// the music has no beat within the first T−1 frames (the score is undefined there).
BasDetail motion_bas(const Motion& m, const io::NdArray& music, const BasConfig& cfg,
                     const std::string& name);

// Reads a music feature for BAS: an .npy (T, C) array, or Bailando's JSON {"music_array": ...}.
io::NdArray load_music(const std::string& path);

}  // namespace m2c::eval
