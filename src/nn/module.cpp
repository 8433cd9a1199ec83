// Parameter-list helpers (zero_grad, param_count, shapes) and PyTorch's default initialisers.
#include "m2c/nn/module.h"

#include <cmath>

namespace m2c::nn {

std::string join_name(std::string_view prefix, std::string_view name) {
  if (prefix.empty()) return std::string(name);
  std::string s(prefix);
  s += '.';
  s += name;
  return s;
}

std::string index_name(std::string_view prefix, std::string_view member, size_t i) {
  return join_name(join_name(prefix, member), std::to_string(i));
}

ParamList trainable(const ParamList& ps) {
  ParamList out;
  for (const auto& p : ps)
    if (p.var.requires_grad()) out.push_back(p);
  return out;
}

int64_t param_count(const ParamList& ps, bool trainable_only) {
  int64_t n = 0;
  for (const auto& p : ps)
    if (!trainable_only || p.var.requires_grad()) n += p.var.numel();
  return n;
}

void zero_grad(const ParamList& ps) {
  for (const auto& p : ps) p.var.zero_grad();
}

std::map<std::string, std::vector<int64_t>> param_shapes(const ParamList& ps) {
  std::map<std::string, std::vector<int64_t>> out;
  for (const auto& p : ps) out[p.name] = p.var.shape().vec();
  return out;
}

void init_uniform_(const Var& v, float lo, float hi, Rng& rng) {
  const Tensor t = Tensor::uniform(v.shape(), rng, lo, hi);
  v.data().copy_from(t);
}

void init_normal_(const Var& v, float mean, float stddev, Rng& rng) {
  const Tensor t = Tensor::randn(v.shape(), rng, mean, stddev);
  v.data().copy_from(t);
}

void init_constant_(const Var& v, float value) { v.data().fill(value); }

float default_bound(int64_t fan_in) {
  M2C_CHECK(fan_in > 0, "default_bound: fan_in must be positive, got ", fan_in);
  return static_cast<float>(1.0 / std::sqrt(static_cast<double>(fan_in)));
}

Var uniform_param(const Shape& shape, float bound, Rng& rng) {
  return Var::param(Tensor::uniform(shape, rng, -bound, bound));
}

}  // namespace m2c::nn
