// Bailando's root-relative representation, body halves, window rules and test paddings.
#include "m2c/motion/representation.h"

#include "m2c/base/error.h"
#include "m2c/motion/skeleton.h"

namespace m2c::motion {

RootMode root_mode_from_string(const std::string& s) {
  if (s == "zero") return RootMode::kZero;
  if (s == "velocity") return RootMode::kVelocity;
  if (s == "absolute") return RootMode::kAbsolute;
  M2C_FAIL("unknown root mode '", s, "' (allowed: zero, velocity, absolute)");
}

static void check_tc(const std::vector<double>& x, int64_t T, int64_t C, const char* op) {
  M2C_CHECK(T >= 0 && static_cast<int64_t>(x.size()) == T * C, op, ": got ", x.size(),
            " values, expected (", T, ", ", C, ")");
}

std::vector<double> encode_motion(const std::vector<double>& joints, int64_t T, RootMode mode) {
  check_tc(joints, T, 72, "encode_motion");
  std::vector<double> rep(joints.size());
  for (int64_t t = 0; t < T; ++t) {
    const double* j = joints.data() + t * 72;
    double* r = rep.data() + t * 72;
    for (int i = 1; i < kNumJoints; ++i)
      for (int c = 0; c < 3; ++c) r[i * 3 + c] = j[i * 3 + c] - j[c];
    for (int c = 0; c < 3; ++c) {
      if (mode == RootMode::kAbsolute) r[c] = j[c];
      else if (mode == RootMode::kZero) r[c] = 0.0;
      else if (t + 1 < T) r[c] = joints[(t + 1) * 72 + c] - j[c];
      else r[c] = T >= 2 ? joints[(T - 1) * 72 + c] - joints[(T - 2) * 72 + c] : 0.0;
    }
  }
  return rep;
}

std::vector<double> decode_motion(const std::vector<double>& rep, int64_t T, RootMode mode) {
  check_tc(rep, T, 72, "decode_motion");
  std::vector<double> out(rep.size());
  double root[3] = {0, 0, 0};
  for (int64_t t = 0; t < T; ++t) {
    const double* r = rep.data() + t * 72;
    if (mode == RootMode::kAbsolute) {
      for (int c = 0; c < 3; ++c) root[c] = r[c];
    } else if (mode == RootMode::kVelocity && t > 0) {
      for (int c = 0; c < 3; ++c) root[c] += rep[(t - 1) * 72 + c];
    }
    double* o = out.data() + t * 72;
    for (int c = 0; c < 3; ++c) o[c] = root[c];
    for (int i = 1; i < kNumJoints; ++i)
      for (int c = 0; c < 3; ++c) o[i * 3 + c] = r[i * 3 + c] + root[c];
  }
  return out;
}

std::vector<double> split_down(const std::vector<double>& rep, int64_t T) {
  return gather_joints(rep, T, kDownJoints.data(), static_cast<int>(kDownJoints.size()));
}

std::vector<double> split_up(const std::vector<double>& rep, int64_t T) {
  return gather_joints(rep, T, kUpJoints.data(), static_cast<int>(kUpJoints.size()));
}

std::vector<double> merge_halves(const std::vector<double>& up, const std::vector<double>& down,
                                 int64_t T) {
  std::vector<double> out(static_cast<size_t>(T) * 72, 0.0);
  scatter_joints(up, T, kUpJoints.data(), static_cast<int>(kUpJoints.size()), out);
  scatter_joints(down, T, kDownJoints.data(), static_cast<int>(kDownJoints.size()), out);
  return out;
}

std::vector<int64_t> window_starts(int64_t length, const WindowConfig& cfg) {
  M2C_CHECK(cfg.window >= 1 && cfg.stride >= 1, "window_starts: window ", cfg.window,
            " and stride ", cfg.stride, " must be >= 1");
  std::vector<int64_t> out;
  for (int64_t s = 0; s + cfg.window <= length; s += cfg.stride) out.push_back(s);
  return out;
}

std::vector<GptWindow> gpt_windows(int64_t dance_len, int64_t music_len,
                                   const GptWindowConfig& cfg) {
  M2C_CHECK(cfg.stride >= 1 && cfg.rate_ratio >= 1, "gpt_windows: stride ", cfg.stride,
            " and rate_ratio ", cfg.rate_ratio, " must be >= 1");
  std::vector<GptWindow> out;
  const int64_t bound = cfg.reference_start_bound ? music_len : dance_len;
  for (int64_t i = 0; i < bound; i += cfg.stride) {
    const int64_t m = i / cfg.rate_ratio;
    if (m + cfg.music_window > music_len || i + cfg.dance_window > dance_len) continue;
    out.push_back({i, m});
  }
  return out;
}

int64_t padded_length(int64_t T, int64_t multiple) {
  M2C_CHECK(T >= 0 && multiple >= 1, "padded_length: T ", T, ", multiple ", multiple);
  return (T / multiple + 1) * multiple;
}

std::vector<double> pad_with_last(const std::vector<double>& x, int64_t T, int64_t C,
                                  int64_t new_T) {
  check_tc(x, T, C, "pad_with_last");
  M2C_CHECK(T >= 1 && new_T >= T, "pad_with_last: cannot pad ", T, " rows to ", new_T);
  std::vector<double> out(x);
  out.reserve(static_cast<size_t>(new_T * C));
  for (int64_t t = T; t < new_T; ++t) out.insert(out.end(), x.end() - C, x.end());
  return out;
}

}  // namespace m2c::motion
