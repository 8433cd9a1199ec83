// Element-wise unary ops and scalar forms: neg, add/mul by a scalar, s - a, s / a, exp, log, tanh,
// sigmoid, relu, gelu (exact erf form), sqrt, square, abs. Each is a forward map and the local
// derivative, written from the saved input x or output y (whichever is cheaper).
#include <cmath>

#include "m2c/ops/ops.h"
#include "ops_internal.h"

namespace m2c::ops {

namespace {

using namespace detail;

constexpr float kInvSqrt2 = 0.70710678118654752440f;
constexpr float kInvSqrt2Pi = 0.39894228040143267794f;

// y (n) = f(x (n)).
template <class F>
Tensor map_forward(const Tensor& x, F f) {
  Tensor y = Tensor::empty(x.shape());
  const float* xp = x.data();
  float* yp = y.data();
  const int64_t n = x.numel();
  M2C_PARALLEL_FOR_IF(n >= kParallelElems)
  for (int64_t i = 0; i < n; ++i) yp[i] = f(xp[i]);
  return y;
}

// gx (n) += g (n) * d(s (n)) where s is the saved x or y.
template <class D>
void map_backward(const float* g, const float* s, int64_t n, float* gx, D d) {
  M2C_PARALLEL_FOR_IF(n >= kParallelElems)
  for (int64_t i = 0; i < n; ++i) gx[i] += g[i] * d(s[i]);
}

// Records a unary op whose derivative is a function of the saved input (use_y false) or output.
template <class F, class D>
Var unary(const Var& a, const char* name, bool use_y, F f, D d) {
  M2C_CHECK(a.defined(), name, ": undefined input");
  Tensor y = map_forward(a.data(), f);
  Tensor saved = use_y ? Tensor() : a.data();
  // Capturing y (the output Tensor, not the Var) is cycle-free.
  Tensor ys = use_y ? y : Tensor();
  return autograd::make_result(y, name, {a},
                               [saved, ys, d](const Tensor& g, std::span<const Var> in) {
                                 const Tensor& s = saved.defined() ? saved : ys;
                                 map_backward(g.data(), s.data(), g.numel(), gptr(in[0]), d);
                               });
}

}  // namespace

Var neg(const Var& a) {
  return unary(
      a, "neg", false, [](float x) { return -x; }, [](float) { return -1.f; });
}
Var add_scalar(const Var& a, float s) {
  return unary(
      a, "add_scalar", false, [s](float x) { return x + s; }, [](float) { return 1.f; });
}
Var mul_scalar(const Var& a, float s) {
  return unary(
      a, "mul_scalar", false, [s](float x) { return x * s; }, [s](float) { return s; });
}
Var rsub_scalar(float s, const Var& a) {
  return unary(
      a, "rsub_scalar", false, [s](float x) { return s - x; }, [](float) { return -1.f; });
}
Var rdiv_scalar(float s, const Var& a) {
  return unary(
      a, "rdiv_scalar", false, [s](float x) { return s / x; },
      [s](float x) { return -s / (x * x); });
}
Var exp(const Var& a) {
  return unary(
      a, "exp", true, [](float x) { return std::exp(x); }, [](float y) { return y; });
}
Var log(const Var& a) {
  return unary(
      a, "log", false, [](float x) { return std::log(x); }, [](float x) { return 1.f / x; });
}
Var tanh(const Var& a) {
  return unary(
      a, "tanh", true, [](float x) { return std::tanh(x); }, [](float y) { return 1.f - y * y; });
}
Var sigmoid(const Var& a) {
  return unary(
      a, "sigmoid", true, [](float x) { return 1.f / (1.f + std::exp(-x)); },
      [](float y) { return y * (1.f - y); });
}
Var relu(const Var& a) {
  return unary(
      a, "relu", false, [](float x) { return x > 0.f ? x : 0.f; },
      [](float x) { return x > 0.f ? 1.f : 0.f; });
}
Var gelu(const Var& a) {
  return unary(
      a, "gelu", false, [](float x) { return 0.5f * x * (1.f + std::erf(x * kInvSqrt2)); },
      [](float x) {
        const float cdf = 0.5f * (1.f + std::erf(x * kInvSqrt2));
        const float pdf = kInvSqrt2Pi * std::exp(-0.5f * x * x);
        return cdf + x * pdf;
      });
}
Var sqrt(const Var& a) {
  return unary(
      a, "sqrt", true, [](float x) { return std::sqrt(x); }, [](float y) { return 0.5f / y; });
}
Var square(const Var& a) {
  return unary(
      a, "square", false, [](float x) { return x * x; }, [](float x) { return 2.f * x; });
}
Var abs(const Var& a) {
  return unary(
      a, "abs", false, [](float x) { return std::fabs(x); },
      [](float x) { return x > 0.f ? 1.f : (x < 0.f ? -1.f : 0.f); });
}

}  // namespace m2c::ops
