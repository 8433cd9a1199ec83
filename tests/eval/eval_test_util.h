// Helpers shared by the eval tests: the reference metrics fixture (tests/data/reference/metrics).
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "common/test_util.h"
#include "m2c/io/file.h"
#include "m2c/io/npy.h"

namespace m2c::eval::testing {

inline const nlohmann::json& expected() {
  static const nlohmann::json j = nlohmann::json::parse(
      io::read_text_file(m2c::testing::reference_file("metrics/expected.json")));
  return j;
}

// The stems listed under expected()[key] ("gt_frames" or "pred_frames"), in key order.
inline std::vector<std::string> stems(const std::string& key) {
  std::vector<std::string> out;
  for (const auto& [k, v] : expected()[key].items()) out.push_back(k);
  return out;
}

inline std::vector<float> load_f32(const std::string& path) { return io::read_npy(path).to_f32(); }

// |got - want| <= max(atol, rtol * |want|) for every element; returns the worst ratio of the
// error to its allowance (<= 1 passes).
inline double worst_ratio(const float* got, const std::vector<float>& want, double rtol,
                          double atol) {
  double worst = 0;
  for (size_t i = 0; i < want.size(); ++i) {
    const double allow = std::max(atol, rtol * std::abs(double(want[i])));
    worst = std::max(worst, std::abs(double(got[i]) - double(want[i])) / allow);
  }
  return worst;
}

}  // namespace m2c::eval::testing
