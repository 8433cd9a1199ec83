// Adam / AdamW with torch 1.13's single-tensor arithmetic (float32 element math, double
// scalars cast to float where torch casts them), and global grad-norm clipping.
#include <algorithm>
#include <cmath>

#if defined(__AVX512F__)
#include <immintrin.h>
// GCC 12 flags the intentionally undefined vector inside _mm512_sqrt_ps (`__m512 __Y = __Y`) as
// maybe-uninitialized: a false positive in a system header (as in src/tensor/gemm.cpp).
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#endif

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

namespace {

using detail::AdamScalars;

// One element, torch 1.13's operation order. The two FMAs are the contractions GCC made of the
// earlier plain-expression loop (-march=native), written out so the vector path below gives the
// same bits: m = m b1 + (1 - b1) g and v = v b2 + (1 - b2) g g, each one FMA.
inline void adam_element(float& p, float g, float& m, float& v, const AdamScalars& c) {
  if (c.dec) p = p * c.decay;
  const float gj = c.l2 ? std::fma(c.wd, p, g) : g;
  m = std::fma(m, c.b1, c.omb1 * gj);
  v = std::fma(v, c.b2, c.omb2 * gj * gj);
  const float denom = std::sqrt(v) / c.bc2_sqrt + c.eps;
  p = p + (c.neg_step * m) / denom;
}

// Elements [lo, hi): 16 lanes at a time with the operations of adam_element (IEEE mul, add, div,
// sqrt and fma are exact-rounded per lane, so the bits are those of the scalar form).
void adam_range(float* p, const float* g, float* m, float* v, int64_t lo, int64_t hi,
                const AdamScalars& c) {
#if defined(__AVX512F__)
  const __m512 decay = _mm512_set1_ps(c.decay), wd = _mm512_set1_ps(c.wd);
  const __m512 b1 = _mm512_set1_ps(c.b1), omb1 = _mm512_set1_ps(c.omb1);
  const __m512 b2 = _mm512_set1_ps(c.b2), omb2 = _mm512_set1_ps(c.omb2);
  const __m512 bc2 = _mm512_set1_ps(c.bc2_sqrt), eps = _mm512_set1_ps(c.eps);
  const __m512 neg_step = _mm512_set1_ps(c.neg_step);
  for (int64_t j = lo; j < hi; j += 16) {
    const __mmask16 k = hi - j >= 16 ? __mmask16(0xFFFF) : __mmask16((1u << (hi - j)) - 1);
    __m512 P = _mm512_maskz_loadu_ps(k, p + j), G = _mm512_maskz_loadu_ps(k, g + j);
    __m512 M = _mm512_maskz_loadu_ps(k, m + j), V = _mm512_maskz_loadu_ps(k, v + j);
    if (c.dec) P = _mm512_mul_ps(P, decay);
    if (c.l2) G = _mm512_fmadd_ps(wd, P, G);
    M = _mm512_fmadd_ps(M, b1, _mm512_mul_ps(omb1, G));
    V = _mm512_fmadd_ps(V, b2, _mm512_mul_ps(_mm512_mul_ps(omb2, G), G));
    const __m512 D = _mm512_add_ps(_mm512_div_ps(_mm512_sqrt_ps(V), bc2), eps);
    P = _mm512_add_ps(P, _mm512_div_ps(_mm512_mul_ps(neg_step, M), D));
    _mm512_mask_storeu_ps(p + j, k, P);
    _mm512_mask_storeu_ps(m + j, k, M);
    _mm512_mask_storeu_ps(v + j, k, V);
  }
#else
  for (int64_t j = lo; j < hi; ++j) adam_element(p[j], g[j], m[j], v[j], c);
#endif
}

}  // namespace

void detail::adam_update_scalar(float* p, const float* g, float* m, float* v, int64_t n,
                                const AdamScalars& s) {
  for (int64_t j = 0; j < n; ++j) adam_element(p[j], g[j], m[j], v[j], s);
}

void detail::adam_update(float* p, const float* g, float* m, float* v, int64_t n,
                         const AdamScalars& s) {
  constexpr int64_t kBlock = 1 << 14;  // elements per parallel task (a multiple of 16)
  const int64_t nb = (n + kBlock - 1) / kBlock;
  // p, g, m, v: (n) element-wise; blocks are independent.
  M2C_PARALLEL_FOR_IF(n > (1 << 15))
  for (int64_t b = 0; b < nb; ++b)
    adam_range(p, g, m, v, b * kBlock, std::min(n, (b + 1) * kBlock), s);
}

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
    detail::AdamScalars a;
    a.neg_step = -static_cast<float>(lr_ / bc1);
    a.bc2_sqrt = static_cast<float>(std::sqrt(bc2));
    a.decay = static_cast<float>(1.0 - lr_ * wd);
    a.wd = static_cast<float>(wd);
    a.b1 = static_cast<float>(cfg_.beta1);
    a.omb1 = static_cast<float>(1.0 - cfg_.beta1);
    a.b2 = static_cast<float>(cfg_.beta2);
    a.omb2 = static_cast<float>(1.0 - cfg_.beta2);
    a.eps = static_cast<float>(cfg_.eps);
    a.l2 = !decoupled && wd != 0.0;
    a.dec = decoupled && wd != 0.0;
    detail::adam_update(var.data().data(), g.data(), s.exp_avg.data(), s.exp_avg_sq.data(),
                        var.numel(), a);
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
