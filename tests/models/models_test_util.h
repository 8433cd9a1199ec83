// Helpers for the models tests: the PyTorch goldens of tools/gen_model_goldens.py
// (tests/data/models/*.safetensors), loaded by name, and a scale-relative comparison.
#pragma once

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <string>

#include "common/test_util.h"
#include "m2c/io/safetensors.h"
#include "m2c/nn/module.h"
#include "m2c/nn/state_dict.h"
#include "m2c/tensor/tensor.h"

namespace m2c::models::testing {

inline const io::Safetensors& golden(const std::string& name) {
  static std::map<std::string, io::Safetensors> cache;
  auto it = cache.find(name);
  if (it == cache.end())
    it = cache.emplace(name, io::read_safetensors(m2c::testing::test_data_file("models/" + name))).first;
  return it->second;
}

inline const io::NdArray& nd(const io::Safetensors& st, const std::string& name) {
  auto it = st.tensors.find(name);
  if (it == st.tensors.end()) throw std::runtime_error("golden tensor missing: " + name);
  return it->second;
}

inline tensor::Tensor ten(const io::Safetensors& st, const std::string& name) {
  return tensor::from_ndarray(nd(st, name));
}
inline tensor::IndexTensor idx(const io::Safetensors& st, const std::string& name) {
  return tensor::index_from_ndarray(nd(st, name));
}
inline double scalar(const io::Safetensors& st, const std::string& name) { return nd(st, name).to_f64().at(0); }

// The "param.*" entries with the prefix stripped: a PyTorch state dict.
inline std::map<std::string, io::NdArray> params_of(const io::Safetensors& st) {
  std::map<std::string, io::NdArray> out;
  for (const auto& [n, a] : st.tensors)
    if (n.rfind("param.", 0) == 0) out[n.substr(6)] = a;
  return out;
}

// Max |got - want| <= rtol * max|want| + atol (per tensor, the golden's own scale).
inline ::testing::AssertionResult close_rel(const std::vector<float>& got, const std::vector<float>& want,
                                            double rtol, const std::string& what, double atol = 1e-7) {
  if (got.size() != want.size())
    return ::testing::AssertionFailure() << what << ": size " << got.size() << " vs " << want.size();
  double scale = 0, err = 0;
  size_t at = 0;
  for (size_t i = 0; i < want.size(); ++i) {
    scale = std::max(scale, double(std::fabs(want[i])));
    const double e = std::fabs(double(got[i]) - double(want[i]));
    if (!(e <= err)) {
      err = e;
      at = i;
    }
  }
  if (err <= rtol * scale + atol) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << what << ": max |diff| " << err << " at " << at << " (got " << got[at]
                                       << ", want " << want[at] << "), scale " << scale << ", rel "
                                       << (scale > 0 ? err / scale : err) << " > " << rtol;
}

// Max |got - want| / max|want|; 0 for tensors whose golden scale is below 1e-6 (analytically
// zero gradients such as attention key biases hold only rounding noise; close_rel's atol covers them).
inline double rel_err(const std::vector<float>& got, const std::vector<float>& want) {
  double scale = 0, e = 0;
  for (size_t i = 0; i < want.size(); ++i) {
    scale = std::max(scale, double(std::fabs(want[i])));
    e = std::max(e, double(std::fabs(got[i] - want[i])));
  }
  return scale > 1e-6 ? e / scale : 0.0;
}

// Compares every "grad.<name>" of the golden with the param's grad; returns the worst rel error.
// Params without a golden grad must have no grad (or an all-zero one).
inline double check_grads(const io::Safetensors& st, const nn::ParamList& ps, double rtol) {
  double worst = 0;
  int n = 0;
  for (const auto& p : ps) {
    auto it = st.tensors.find("grad." + p.name);
    if (it == st.tensors.end()) {
      if (p.var.grad().defined()) {
        for (float g : p.var.grad().to_vector()) EXPECT_EQ(g, 0.f) << p.name << " has a grad PyTorch has not";
      }
      continue;
    }
    ++n;
    EXPECT_TRUE(p.var.grad().defined()) << "no grad for " << p.name;
    if (!p.var.grad().defined()) continue;
    const std::vector<float> want = it->second.to_f32(), got = p.var.grad().to_vector();
    EXPECT_TRUE(close_rel(got, want, rtol, "grad " + p.name));
    worst = std::max(worst, rel_err(got, want));
  }
  int golden_grads = 0;
  for (const auto& [name, a] : st.tensors) golden_grads += name.rfind("grad.", 0) == 0;
  EXPECT_EQ(n, golden_grads) << "every golden gradient must belong to a parameter";
  return worst;
}

}  // namespace m2c::models::testing
