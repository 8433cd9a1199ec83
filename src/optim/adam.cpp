// Adam / AdamW with torch 1.13's single-tensor arithmetic (float32 element math, double
// scalars cast to float where torch casts them), and global grad-norm clipping.
#include <cmath>

#include "m2c/base/error.h"
#include "m2c/base/parallel.h"
#include "m2c/optim/optim.h"

namespace m2c::optim {

Adam::Adam(const ParamList& params, const AdamConfig& cfg)
    : cfg_(cfg), lr_(cfg.lr), params_(nn::trainable(params)) {
  M2C_CHECK(cfg.kind == "adam" || cfg.kind == "adamw", "Adam: kind must be adam or adamw, got '",
            cfg.kind, "'");
  M2C_CHECK(cfg.beta1 >= 0 && cfg.beta1 < 1 && cfg.beta2 >= 0 && cfg.beta2 < 1,
            "Adam: betas must be in [0, 1), got ", cfg.beta1, ", ", cfg.beta2);
  slots_.resize(params_.size());
  for (size_t i = 0; i < params_.size(); ++i) {
    slots_[i].exp_avg = Tensor::zeros(params_[i].var.shape());
    slots_[i].exp_avg_sq = Tensor::zeros(params_[i].var.shape());
  }
}

void Adam::zero_grad() const { nn::zero_grad(params_); }

void Adam::step() {
  const bool decoupled = cfg_.kind == "adamw";
  const double wd = cfg_.weight_decay;
  for (size_t i = 0; i < params_.size(); ++i) {
    const auto& var = params_[i].var;
    const Tensor& g = var.grad();
    if (!g.defined()) continue;
    M2C_CHECK(g.numel() == var.numel(), "Adam: grad of '", params_[i].name, "' has shape ",
              g.shape().str(), ", the param ", var.shape().str());
    Slot& s = slots_[i];
    s.step += 1;
    const double bc1 = 1.0 - std::pow(cfg_.beta1, static_cast<double>(s.step));
    const double bc2 = 1.0 - std::pow(cfg_.beta2, static_cast<double>(s.step));
    const float step_size = static_cast<float>(lr_ / bc1);
    const float bc2_sqrt = static_cast<float>(std::sqrt(bc2));
    const float decay = static_cast<float>(1.0 - lr_ * wd);
    const float wdf = static_cast<float>(wd);
    const float b1 = static_cast<float>(cfg_.beta1), omb1 = static_cast<float>(1.0 - cfg_.beta1);
    const float b2 = static_cast<float>(cfg_.beta2), omb2 = static_cast<float>(1.0 - cfg_.beta2);
    const float eps = static_cast<float>(cfg_.eps);
    const bool l2 = !decoupled && wd != 0.0, dec = decoupled && wd != 0.0;
    float* p = var.data().data();
    const float* gp = g.data();
    float* m = s.exp_avg.data();
    float* v = s.exp_avg_sq.data();
    const int64_t n = var.numel();
    // p, g, m, v: (n) element-wise; iterations are independent.
    M2C_PARALLEL_FOR_IF(n > (1 << 15))
    for (int64_t j = 0; j < n; ++j) {
      if (dec) p[j] = p[j] * decay;
      const float gj = l2 ? gp[j] + wdf * p[j] : gp[j];
      m[j] = m[j] * b1 + omb1 * gj;
      v[j] = v[j] * b2 + omb2 * gj * gj;
      const float denom = std::sqrt(v[j]) / bc2_sqrt + eps;
      p[j] = p[j] + (-step_size) * m[j] / denom;
    }
  }
}

void Adam::visit_state(const StateTensorVisitor& tensors, const StateCounterVisitor& counters) {
  for (size_t i = 0; i < params_.size(); ++i) {
    const std::string base = "state." + params_[i].name;
    tensors(base + ".exp_avg", slots_[i].exp_avg);
    tensors(base + ".exp_avg_sq", slots_[i].exp_avg_sq);
    counters(base + ".step", slots_[i].step);
  }
}

namespace {

// Sum of squares in double over fixed 16K-element chunks (chunks in parallel, summed in order):
// the result does not depend on the thread count.
double sum_squares(const float* x, int64_t n) {
  constexpr int64_t kChunk = 1 << 14;
  const int64_t nc = (n + kChunk - 1) / kChunk;
  if (nc <= 1) {
    double s = 0;
    for (int64_t i = 0; i < n; ++i) s += double(x[i]) * double(x[i]);
    return s;
  }
  std::vector<double> part(static_cast<size_t>(nc), 0.0);
  M2C_PARALLEL_FOR
  for (int64_t c = 0; c < nc; ++c) {
    const int64_t b = c * kChunk, e = std::min(n, b + kChunk);
    double s = 0;
    for (int64_t i = b; i < e; ++i) s += double(x[i]) * double(x[i]);
    part[static_cast<size_t>(c)] = s;
  }
  double s = 0;
  for (double v : part) s += v;
  return s;
}

}  // namespace

double grad_norm(const ParamList& params) {
  double total = 0;
  for (const auto& p : params) {
    const Tensor& g = p.var.grad();
    if (g.defined()) total += sum_squares(g.data(), g.numel());
  }
  return std::sqrt(total);
}

double clip_grad_norm(const ParamList& params, double max_norm) {
  M2C_CHECK(max_norm > 0, "clip_grad_norm: max_norm must be positive, got ", max_norm);
  const double total = grad_norm(params);
  const double coef = max_norm / (total + 1e-6);
  if (coef < 1.0) {
    const float c = static_cast<float>(coef);
    for (const auto& p : params) {
      const Tensor& g = p.var.grad();
      if (!g.defined()) continue;
      float* gp = g.data();
      const int64_t n = g.numel();
      M2C_PARALLEL_FOR_IF(n > (1 << 15))
      for (int64_t i = 0; i < n; ++i) gp[i] *= c;
    }
  }
  return total;
}

}  // namespace m2c::optim
