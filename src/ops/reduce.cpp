// Reductions: sum / mean / max, total (0-d result) or along one axis (keepdim optional), and
// argmax over the last axis. Totals sum fixed-size chunks in double and combine them in order, so
// the result is the same for any thread count.
#include <cmath>
#include <limits>

#include "m2c/ops/ops.h"
#include "ops_internal.h"

namespace m2c::ops {

namespace {

using namespace detail;

constexpr int64_t kChunk = 1 << 14;

double total_sum(const float* x, int64_t n) {
  const int64_t nc = (n + kChunk - 1) / kChunk;
  std::vector<double> part(nc, 0.0);
  M2C_PARALLEL_FOR_IF(n >= kParallelElems)
  for (int64_t c = 0; c < nc; ++c) {
    const int64_t lo = c * kChunk, hi = std::min(n, lo + kChunk);
    double s = 0;
    for (int64_t i = lo; i < hi; ++i) s += x[i];
    part[c] = s;
  }
  double s = 0;
  for (double p : part) s += p;
  return s;
}

Shape reduced_shape(const Shape& s, int axis, bool keepdim) {
  Shape r;
  for (int i = 0; i < s.size(); ++i) {
    if (i != axis)
      r.push_back(s[i]);
    else if (keepdim)
      r.push_back(1);
  }
  return r;
}

// out (outer, inner) = scale * sum_j x (outer, n, inner).
void sum_axis_forward(const float* x, const AxisSplit& sp, float scale, float* out) {
  M2C_PARALLEL_FOR_IF(sp.outer * sp.n * sp.inner >= kParallelElems)
  for (int64_t o = 0; o < sp.outer; ++o) {
    const float* xo = x + o * sp.n * sp.inner;
    float* y = out + o * sp.inner;
    if (sp.inner == 1) {
      double s = 0;
      for (int64_t j = 0; j < sp.n; ++j) s += xo[j];
      y[0] = static_cast<float>(s * scale);
      continue;
    }
    for (int64_t i = 0; i < sp.inner; ++i) y[i] = 0.f;
    for (int64_t j = 0; j < sp.n; ++j)
      for (int64_t i = 0; i < sp.inner; ++i) y[i] += xo[j * sp.inner + i];
    for (int64_t i = 0; i < sp.inner; ++i) y[i] *= scale;
  }
}

// gx (outer, n, inner) += scale * g (outer, inner).
void sum_axis_backward(const float* g, const AxisSplit& sp, float scale, float* gx) {
  M2C_PARALLEL_FOR_IF(sp.outer * sp.n * sp.inner >= kParallelElems)
  for (int64_t o = 0; o < sp.outer; ++o)
    for (int64_t j = 0; j < sp.n; ++j)
      for (int64_t i = 0; i < sp.inner; ++i)
        gx[(o * sp.n + j) * sp.inner + i] += scale * g[o * sp.inner + i];
}

Var sum_total(const Var& a, bool mean, const char* name) {
  M2C_CHECK(a.defined(), name, ": undefined input");
  const int64_t n = a.numel();
  const double s = total_sum(a.data().data(), n);
  const float scale = mean ? (n ? 1.f / static_cast<float>(n) : 0.f) : 1.f;
  Tensor out = Tensor::scalar(static_cast<float>(mean ? (n ? s / n : 0.0) : s));
  return autograd::make_result(out, name, {a},
                               [scale, n](const Tensor& g, std::span<const Var> in) {
                                 const float v = g.data()[0] * scale;
                                 float* gx = gptr(in[0]);
                                 M2C_PARALLEL_FOR_IF(n >= kParallelElems)
                                 for (int64_t i = 0; i < n; ++i) gx[i] += v;
                               });
}

Var sum_axis(const Var& a, int axis, bool keepdim, bool mean, const char* name) {
  M2C_CHECK(a.defined(), name, ": undefined input");
  const int ax = a.shape().axis(axis, name);
  const AxisSplit sp = split_axis(a.shape(), ax);
  const float scale = mean ? (sp.n ? 1.f / static_cast<float>(sp.n) : 0.f) : 1.f;
  Tensor out = Tensor::empty(reduced_shape(a.shape(), ax, keepdim));
  sum_axis_forward(a.data().data(), sp, scale, out.data());
  return autograd::make_result(out, name, {a},
                               [sp, scale](const Tensor& g, std::span<const Var> in) {
                                 sum_axis_backward(g.data(), sp, scale, gptr(in[0]));
                               });
}

}  // namespace

Var sum(const Var& a) { return sum_total(a, false, "sum"); }
Var mean(const Var& a) { return sum_total(a, true, "mean"); }
Var sum(const Var& a, int axis, bool keepdim) { return sum_axis(a, axis, keepdim, false, "sum"); }
Var mean(const Var& a, int axis, bool keepdim) { return sum_axis(a, axis, keepdim, true, "mean"); }

Var max(const Var& a, int axis, bool keepdim) {
  M2C_CHECK(a.defined(), "max: undefined input");
  const int ax = a.shape().axis(axis, "max");
  const AxisSplit sp = split_axis(a.shape(), ax);
  M2C_CHECK(sp.n > 0, "max: empty axis in shape ", a.shape().str());
  Tensor out = Tensor::empty(reduced_shape(a.shape(), ax, keepdim));
  auto arg = std::make_shared<std::vector<int64_t>>(sp.outer * sp.inner);
  const float* x = a.data().data();
  float* y = out.data();
  // out (outer, inner) = max_j x (outer, n, inner); arg = first j attaining it.
  M2C_PARALLEL_FOR_IF(sp.outer * sp.n * sp.inner >= kParallelElems)
  for (int64_t o = 0; o < sp.outer; ++o)
    for (int64_t i = 0; i < sp.inner; ++i) {
      const float* xo = x + o * sp.n * sp.inner + i;
      float best = xo[0];
      int64_t bj = 0;
      for (int64_t j = 1; j < sp.n; ++j)
        if (xo[j * sp.inner] > best) {
          best = xo[j * sp.inner];
          bj = j;
        }
      y[o * sp.inner + i] = best;
      (*arg)[o * sp.inner + i] = bj;
    }
  return autograd::make_result(out, "max", {a},
                               [arg, sp](const Tensor& g, std::span<const Var> in) {
                                 float* gx = gptr(in[0]);
                                 const float* gp = g.data();
                                 for (int64_t o = 0; o < sp.outer; ++o)
                                   for (int64_t i = 0; i < sp.inner; ++i) {
                                     const int64_t j = (*arg)[o * sp.inner + i];
                                     gx[(o * sp.n + j) * sp.inner + i] += gp[o * sp.inner + i];
                                   }
                               });
}

Var max(const Var& a) {
  M2C_CHECK(a.defined() && a.numel() > 0, "max: empty input");
  const float* x = a.data().data();
  int64_t bi = 0;
  for (int64_t i = 1; i < a.numel(); ++i)
    if (x[i] > x[bi]) bi = i;
  Tensor out = Tensor::scalar(x[bi]);
  return autograd::make_result(out, "max", {a}, [bi](const Tensor& g, std::span<const Var> in) {
    gptr(in[0])[bi] += g.data()[0];
  });
}

IndexTensor argmax_last(const Tensor& a) {
  M2C_CHECK(a.defined() && a.ndim() >= 1 && last_dim(a.shape()) > 0,
            "argmax_last: needs a non-empty last axis, got ", a.shape().str());
  const int64_t C = last_dim(a.shape()), R = a.numel() / C;
  Shape s;
  for (int i = 0; i + 1 < a.ndim(); ++i) s.push_back(a.shape()[i]);
  IndexTensor out(s);
  const float* x = a.data();
  int64_t* o = out.data();
  M2C_PARALLEL_FOR_IF(R * C >= kParallelElems)
  for (int64_t r = 0; r < R; ++r) {
    const float* xr = x + r * C;
    int64_t bj = 0;
    for (int64_t j = 1; j < C; ++j)
      if (xr[j] > xr[bj]) bj = j;
    o[r] = bj;
  }
  return out;
}

}  // namespace m2c::ops
