// Helpers for the PyTorch-golden tests of nn/optim: load tests/data/nn/*.safetensors (written by
// tools/gen_torch_goldens.py), pull tensors by name, load a case's parameters into a layer by
// state-dict name (strict: proves our names are PyTorch's), and compare with a per-name tolerance.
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

namespace m2c::nn::golden {

inline const io::Safetensors& file(const std::string& name) {
  static std::map<std::string, io::Safetensors> cache;
  auto it = cache.find(name);
  if (it == cache.end())
    it = cache.emplace(name, io::read_safetensors(m2c::testing::test_data_file("nn/" + name))).first;
  return it->second;
}

inline const io::NdArray& nd(const io::Safetensors& st, const std::string& name) {
  auto it = st.tensors.find(name);
  if (it == st.tensors.end()) throw std::runtime_error("golden tensor missing: " + name);
  return it->second;
}

inline tensor::Tensor tensor(const io::Safetensors& st, const std::string& name) {
  return tensor::from_ndarray(nd(st, name));
}

// The sub-file of "<case>.param.*" with the prefix stripped: a PyTorch state dict.
inline io::Safetensors state_dict_of(const io::Safetensors& st, const std::string& c) {
  io::Safetensors out;
  const std::string p = c + ".param.";
  for (const auto& [n, a] : st.tensors)
    if (n.rfind(p, 0) == 0) out.tensors[n.substr(p.size())] = a;
  return out;
}

// Loads the case's weights into `ps` strictly (every name must match both ways, shapes too).
inline void load_case_params(const io::Safetensors& st, const std::string& c, const ParamList& ps) {
  load_state_dict(state_dict_of(st, c).tensors, c, ps);
}

// Scale-relative closeness: |got - want| <= rtol |want| + atol_scale max|want| elementwise.
inline ::testing::AssertionResult close(const std::vector<float>& got,
                                        const std::vector<float>& want, double rtol,
                                        double atol_scale, const std::string& what) {
  double scale = 0;
  for (float w : want) scale = std::max(scale, double(std::fabs(w)));
  return m2c::testing::all_close(got, want, atol_scale * scale, rtol, what);
}

// Max |got - want| / max|want| (for reporting measured agreement).
inline double rel_err(const std::vector<float>& got, const std::vector<float>& want) {
  double scale = 0, e = 0;
  for (size_t i = 0; i < want.size(); ++i) {
    scale = std::max(scale, double(std::fabs(want[i])));
    e = std::max(e, double(std::fabs(got[i] - want[i])));
  }
  return scale > 0 ? e / scale : e;
}

}  // namespace m2c::nn::golden
