// Bailando's per-sequence motion features (REFERENCE.md §4.3-4.4), quirks kept:
//   kinetic (72): per joint [horizontal kinetic energy, vertical kinetic energy, "energy
//     expenditure"], joint-major; frame_time 1/60, sliding window 2, with the upstream precedence
//     bug v1 = p[i] - p[i-1]/dt, so the third number depends on absolute position;
//   manual / geometric (32): the means over frames 1..T-1 of 32 boolean pose predicates with
//     time_per_frame 1/120, the hard-coded rest-pose constants hl/sw/hw, f_move measuring its
//     third joint, strict angle bounds (a NaN angle is false).
// Inputs are root-relative (T, 24, 3) positions in the input's precision R (float or double);
// arithmetic that numpy does in the array's dtype is done in R, accumulations in double.
#pragma once

#include <array>
#include <cstdint>
#include <vector>

#include "m2c/eval/motion.h"

namespace m2c::eval {

constexpr int kKineticDim = 72;
constexpr int kManualDim = 32;
// Bumped whenever a feature's definition or arithmetic changes (it keys the GT feature cache).
constexpr uint32_t kFeatureVersion = 1;

using KineticVec = std::array<float, kKineticDim>;
using ManualVec = std::array<float, kManualDim>;

struct SeqFeatures {
  KineticVec kinetic{};
  ManualVec manual{};
};

// p: (T, 24, 3) root-relative positions, T >= 3.
template <class R>
KineticVec kinetic_features(const R* p, int64_t T);
template <class R>
ManualVec manual_features(const R* p, int64_t T);
// The 32 boolean predicates of every frame t = 1..T-1 (entry t-1; bit f = feature f, Bailando's
// order). manual_features is the per-bit mean of these (one implementation).
template <class R>
std::vector<uint32_t> manual_predicates(const R* p, int64_t T);

// The humerus length, shoulder width and hip width of manual_new.py's rest pose.
struct ManualConstants {
  double hl, sw, hw;
};
ManualConstants manual_constants();

// The evaluation protocol for one motion: the first `crop_frames` frames (0 = all; Bailando
// crops pred to 1200 and keeps GT at full length), minus the first-frame root position in every
// joint, then both features. Throws if a feature comes out non-finite (e.g. overflow).
SeqFeatures motion_features(const Motion& m, int64_t crop_frames, const std::string& name);

}  // namespace m2c::eval
