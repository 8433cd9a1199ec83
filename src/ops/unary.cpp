// Element-wise unary ops and scalar forms: neg, add/mul by a scalar, s - a, s / a, exp, log, tanh,
// sigmoid, relu, gelu (exact erf form), sqrt, square, abs. Each is a forward map and the local
// derivative, written from the saved input x or output y (whichever is cheaper).
#include <algorithm>
#include <cmath>
#include <vector>

#include "m2c/ops/ops.h"
#include "m2c/tensor/gemm.h"
#include "ops_internal.h"

// GELU's erf and exp go through libmvec (M2C_MVEC, ops_internal.h) when the build targets
// AVX-512; else std::erf.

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

// gx (n) += g (n) * d(s (n)) where s is the saved x or y (add_to_grad: = 0 + that where fresh).
template <class D>
void map_backward(const float* g, const float* s, int64_t n, autograd::GradSlot gx, D d) {
  add_to_grad(gx, n, [&](int64_t i) { return g[i] * d(s[i]); });
}

// What a unary op's derivative is a function of, and so what its closure keeps alive.
enum class Saves { kNothing, kInput, kOutput };

// Records a unary op whose derivative d is a function of the saved input or output (or of
// nothing: a constant).
template <class F, class D>
Var unary(const Var& a, const char* name, Saves saves, F f, D d) {
  M2C_CHECK(a.defined(), name, ": undefined input");
  Tensor y = map_forward(a.data(), f);
  // Capturing y (the output Tensor, not the Var) is cycle-free.
  Tensor s = saves == Saves::kInput ? a.data() : saves == Saves::kOutput ? y : Tensor();
  return autograd::make_result(y, name, {a}, [s, d](const Tensor& g, std::span<const Var> in) {
    // With nothing saved d ignores its argument: any n readable floats will do, g's own.
    const float* sp = s.defined() ? s.data() : g.data();
    map_backward(g.data(), sp, g.numel(), autograd::grad_slot(in[0]), d);
  });
}

}  // namespace

Var neg(const Var& a) {
  return unary(
      a, "neg", Saves::kNothing, [](float x) { return -x; }, [](float) { return -1.f; });
}
Var add_scalar(const Var& a, float s) {
  return unary(
      a, "add_scalar", Saves::kNothing, [s](float x) { return x + s; }, [](float) { return 1.f; });
}
Var mul_scalar(const Var& a, float s) {
  return unary(
      a, "mul_scalar", Saves::kNothing, [s](float x) { return x * s; }, [s](float) { return s; });
}
Var rsub_scalar(float s, const Var& a) {
  return unary(
      a, "rsub_scalar", Saves::kNothing, [s](float x) { return s - x; },
      [](float) { return -1.f; });
}
Var rdiv_scalar(float s, const Var& a) {
  return unary(
      a, "rdiv_scalar", Saves::kInput, [s](float x) { return s / x; },
      [s](float x) { return -s / (x * x); });
}
Var exp(const Var& a) {
  return unary(
      a, "exp", Saves::kOutput, [](float x) { return std::exp(x); }, [](float y) { return y; });
}
Var log(const Var& a) {
  return unary(
      a, "log", Saves::kInput, [](float x) { return std::log(x); },
      [](float x) { return 1.f / x; });
}
Var tanh(const Var& a) {
  return unary(
      a, "tanh", Saves::kOutput, [](float x) { return std::tanh(x); },
      [](float y) { return 1.f - y * y; });
}
Var sigmoid(const Var& a) {
  return unary(
      a, "sigmoid", Saves::kOutput, [](float x) { return 1.f / (1.f + std::exp(-x)); },
      [](float y) { return y * (1.f - y); });
}
namespace {

// y = relu(x) and bits (64 per word) of y > 0, in one pass: word w covers elements [64 w, 64 w + 64).
void relu_forward_bits(const float* x, int64_t n, float* y, uint64_t* bits) {
  const int64_t nw = (n + 63) / 64;
  M2C_PARALLEL_FOR_IF(n >= kParallelElems)
  for (int64_t w = 0; w < nw; ++w) {
    const int64_t i0 = 64 * w, len = std::min<int64_t>(64, n - i0);
    uint64_t word = 0;
    for (int64_t i = 0; i < len; ++i) {
      const float v = x[i0 + i];
      y[i0 + i] = v > 0.f ? v : 0.f;
      word |= static_cast<uint64_t>(v > 0.f) << i;
    }
    bits[w] = word;
  }
}

// gx += g where the bit is set, else g * 0: the same bits as the derivative from y (gx = 0 + that
// where fresh).
void relu_backward_bits(const float* g, const uint64_t* bits, int64_t n, autograd::GradSlot gx) {
#if M2C_MVEC
  // g * 1 is g: a lane's value is g, or g * 0 where its bit is clear.
  for_each_lane_group(n, [&](int64_t i, __mmask16 m) {
    const __m512 gv = _mm512_maskz_loadu_ps(m, g + i);
    const auto keep = static_cast<__mmask16>(bits[i >> 6] >> (i & 63));
    add_to_grad16(gx, i, m, _mm512_mask_mov_ps(_mm512_mul_ps(gv, _mm512_setzero_ps()), keep, gv));
  });
#else
  add_to_grad(gx, n, [&](int64_t i) { return g[i] * ((bits[i >> 6] >> (i & 63)) & 1 ? 1.f : 0.f); });
#endif
}

}  // namespace

// The derivative is y > 0 (exactly when x > 0). Under saved_bf16() the next op (a conv in the
// VQ-VAEs' residual blocks) keeps a bf16 copy of y only if nothing else holds y, so relu then
// keeps the bits of y > 0 instead of y: 1 bit per element instead of 32.
Var relu(const Var& a) {
  auto f = [](float x) { return x > 0.f ? x : 0.f; };
  auto d = [](float y) { return y > 0.f ? 1.f : 0.f; };
  if (!saved_bf16_active(precision()) || !autograd::grad_enabled() || !a.requires_grad())
    return unary(a, "relu", Saves::kOutput, f, d);
  const int64_t n = a.numel();
  Tensor y = Tensor::empty(a.shape());
  Tensor bits = Tensor::empty(Shape{2 * ((n + 63) / 64)});  // 64-bit words, two floats each
  relu_forward_bits(a.data().data(), n, y.data(), reinterpret_cast<uint64_t*>(bits.data()));
  ++detail::saved_bf16_counts().relu_masks;
  return autograd::make_result(y, "relu", {a}, [bits, n](const Tensor& g, std::span<const Var> in) {
    relu_backward_bits(g.data(), reinterpret_cast<const uint64_t*>(bits.data()), n,
                       autograd::grad_slot(in[0]));
  });
}
#if M2C_MVEC
namespace {

constexpr int64_t kGeluBlock = kLaneBlock;

// gelu'(v) = cdf(v) + v pdf(v), from e = erf(v / sqrt 2).
inline __m512 gelu_derivative_vec(__m512 v, __m512 e) {
  const __m512 cdf = _mm512_mul_ps(_mm512_set1_ps(0.5f), _mm512_add_ps(_mm512_set1_ps(1.f), e));
  const __m512 x2 = _mm512_mul_ps(_mm512_mul_ps(_mm512_set1_ps(-0.5f), v), v);
  const __m512 pdf = _mm512_mul_ps(_mm512_set1_ps(kInvSqrt2Pi), _ZGVeN16v_expf(x2));
  return _mm512_add_ps(cdf, _mm512_mul_ps(v, pdf));
}

// erf(v / sqrt 2) of the lanes m of x.
inline __m512 erf_scaled(const float* x, __mmask16 m, __m512& v) {
  v = _mm512_maskz_loadu_ps(m, x);
  return _ZGVeN16v_erff(_mm512_mul_ps(v, _mm512_set1_ps(kInvSqrt2)));
}

// The lanes m of y = 0.5 x (1 + erf(x / sqrt 2)) and, where d is non-null, of d = gelu'(x).
inline void gelu_lanes(const float* x, __mmask16 m, float* y, float* d) {
  __m512 v;
  const __m512 e = erf_scaled(x, m, v);
  const __m512 h = _mm512_mul_ps(_mm512_set1_ps(0.5f), v);
  _mm512_mask_storeu_ps(y, m, _mm512_add_ps(h, _mm512_mul_ps(h, e)));
  if (d) _mm512_mask_storeu_ps(d, m, gelu_derivative_vec(v, e));
}

// y (n) = gelu(x); d (n) = gelu'(x) too where d is non-null.
void gelu_forward_mvec(const float* x, float* y, int64_t n, float* d) {
  for_each_lane_group(n, [&](int64_t i, __mmask16 m) { gelu_lanes(x + i, m, y + i, d ? d + i : nullptr); });
}

// gx (n) += g (n) gelu'(x) (add_to_grad16: = 0 + that where fresh).
void gelu_backward_mvec(const float* g, const float* x, int64_t n, autograd::GradSlot gx) {
  for_each_lane_group(n, [&](int64_t i, __mmask16 m) {
    __m512 v;
    const __m512 e = erf_scaled(x + i, m, v);
    add_to_grad16(gx, i, m, _mm512_mul_ps(_mm512_maskz_loadu_ps(m, g + i), gelu_derivative_vec(v, e)));
  });
}

}  // namespace

void detail::gelu_forward(const float* x, float* y, int64_t n, float* d) {
  gelu_forward_mvec(x, y, n, d);
}
void detail::gelu_forward_bf16(const float* x, uint16_t* y16, int64_t n, float* d) {
  const int64_t nb = (n + kGeluBlock - 1) / kGeluBlock;
  M2C_PARALLEL_FOR_IF(n >= kParallelElems)
  for (int64_t b = 0; b < nb; ++b) {
    alignas(64) float y[kGeluBlock];  // one block's fp32 values, rounded while still in L1
    const int64_t i0 = b * kGeluBlock, len = std::min(kGeluBlock, n - i0);
    for (int64_t i = 0; i < len; i += 16)
      gelu_lanes(x + i0 + i, lanes(len - i), y + i, d ? d + i0 + i : nullptr);
    tensor::to_bf16_as_packed(y, y16 + i0, len);
  }
}
void detail::gelu_backward(const float* g, const float* x, int64_t n, autograd::GradSlot gx) {
  gelu_backward_mvec(g, x, n, gx);
}
#else
namespace {

float gelu_value(float x) { return 0.5f * x * (1.f + std::erf(x * kInvSqrt2)); }
float gelu_derivative(float x) {
  const float cdf = 0.5f * (1.f + std::erf(x * kInvSqrt2));
  const float pdf = kInvSqrt2Pi * std::exp(-0.5f * x * x);
  return cdf + x * pdf;
}

}  // namespace

void detail::gelu_forward(const float* x, float* y, int64_t n, float* d) {
  M2C_PARALLEL_FOR_IF(n >= kParallelElems)
  for (int64_t i = 0; i < n; ++i) {
    y[i] = gelu_value(x[i]);
    if (d) d[i] = gelu_derivative(x[i]);
  }
}
void detail::gelu_forward_bf16(const float* x, uint16_t* y16, int64_t n, float* d) {
  std::vector<float> y(static_cast<size_t>(n));
  gelu_forward(x, y.data(), n, d);
  tensor::to_bf16_as_packed(y.data(), y16, n);
}
void detail::gelu_backward(const float* g, const float* x, int64_t n, autograd::GradSlot gx) {
  map_backward(g, x, n, gx, gelu_derivative);
}
#endif

// dst (n) += g (n) d (n) (add_to_grad: = 0 + that where fresh).
void detail::scale_into(const float* g, const float* d, int64_t n, autograd::GradSlot dst) {
  add_to_grad(dst, n, [&](int64_t i) { return g[i] * d[i]; });
}

Var gelu(const Var& a) {
  M2C_CHECK(a.defined(), "gelu: undefined input");
  const Tensor x = a.data();
  Tensor y = Tensor::empty(x.shape());
  gelu_forward(x.data(), y.data(), x.numel());
  return autograd::make_result(y, "gelu", {a}, [x](const Tensor& g, std::span<const Var> in) {
    gelu_backward(g.data(), x.data(), g.numel(), autograd::grad_slot(in[0]));
  });
}
Var sqrt(const Var& a) {
  return unary(
      a, "sqrt", Saves::kOutput, [](float x) { return std::sqrt(x); },
      [](float y) { return 0.5f / y; });
}
Var square(const Var& a) {
  return unary(
      a, "square", Saves::kInput, [](float x) { return x * x; }, [](float x) { return 2.f * x; });
}
Var abs(const Var& a) {
  return unary(
      a, "abs", Saves::kInput, [](float x) { return std::fabs(x); },
      [](float x) { return x > 0.f ? 1.f : (x < 0.f ? -1.f : 0.f); });
}

}  // namespace m2c::ops
