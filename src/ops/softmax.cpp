// softmax and log_softmax along the last axis, row-parallel. Rows whose entries are all -inf give
// zeros (softmax) / -inf (log_softmax) instead of NaN.
#include <cmath>
#include <limits>

#include "m2c/ops/ops.h"
#include "ops_internal.h"

namespace m2c::ops {

namespace {

using namespace detail;

// y (R, C) = softmax (log = false) or log_softmax (log = true) of x (R, C) per row.
void softmax_forward(const float* x, int64_t R, int64_t C, bool log, float* y) {
  M2C_PARALLEL_FOR_IF(R * C >= kParallelElems)
  for (int64_t r = 0; r < R; ++r) {
    const float* xr = x + r * C;
    float* yr = y + r * C;
    float m = -std::numeric_limits<float>::infinity();
    for (int64_t j = 0; j < C; ++j) m = std::max(m, xr[j]);
    if (m == -std::numeric_limits<float>::infinity()) {
      for (int64_t j = 0; j < C; ++j) yr[j] = log ? m : 0.f;
      continue;
    }
    float s = 0.f;
    if (log) {
      for (int64_t j = 0; j < C; ++j) s += std::exp(xr[j] - m);
      const float lse = m + std::log(s);
      for (int64_t j = 0; j < C; ++j) yr[j] = xr[j] - lse;
    } else {
      for (int64_t j = 0; j < C; ++j) {
        yr[j] = std::exp(xr[j] - m);
        s += yr[j];
      }
      const float inv = 1.f / s;
      for (int64_t j = 0; j < C; ++j) yr[j] *= inv;
    }
  }
}

// gx (R, C) += softmax': y (g - <g, y>);  log_softmax': g - exp(y) sum(g).
void softmax_backward(const float* g, const float* y, int64_t R, int64_t C, bool log, float* gx) {
  M2C_PARALLEL_FOR_IF(R * C >= kParallelElems)
  for (int64_t r = 0; r < R; ++r) {
    const float* gr = g + r * C;
    const float* yr = y + r * C;
    float* dr = gx + r * C;
    if (log) {
      float s = 0.f;
      for (int64_t j = 0; j < C; ++j) s += gr[j];
      for (int64_t j = 0; j < C; ++j) dr[j] += gr[j] - std::exp(yr[j]) * s;
    } else {
      float s = 0.f;
      for (int64_t j = 0; j < C; ++j) s += gr[j] * yr[j];
      for (int64_t j = 0; j < C; ++j) dr[j] += yr[j] * (gr[j] - s);
    }
  }
}

Var softmax_impl(const Var& a, bool log, const char* name) {
  M2C_CHECK(a.defined() && a.ndim() >= 1, name, ": needs a >= 1-D input");
  const int64_t C = last_dim(a.shape());
  const int64_t R = C ? a.numel() / C : 0;
  Tensor y = Tensor::empty(a.shape());
  softmax_forward(a.data().data(), R, C, log, y.data());
  return autograd::make_result(y, name, {a},
                               [y, R, C, log](const Tensor& g, std::span<const Var> in) {
                                 softmax_backward(g.data(), y.data(), R, C, log, gptr(in[0]));
                               });
}

}  // namespace

Var softmax(const Var& a) { return softmax_impl(a, false, "softmax"); }
Var log_softmax(const Var& a) { return softmax_impl(a, true, "log_softmax"); }

}  // namespace m2c::ops
