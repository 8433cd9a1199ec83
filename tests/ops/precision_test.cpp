// bf16 products (ops::PrecisionScope, issue 18): each GEMM-backed op's bf16 value and gradients
// against its fp32 result, within the bound the rounding allows; the per-step bf16 weight copies
// (ops::Bf16WeightCache); bf16 results independent of the thread count.
//
// The bound of a bilinear op (matmul, linear, conv1d, conv_transpose1d and each of their
// gradients): every output element is y = sum_k a_k b_k (+ bias) over some inner length K.
// bf16 rounds each factor to 8 significant bits (unit round-off u = 2^-8), so each product is off
// by at most (2u + u^2) |a_k b_k|; both results then sum in fp32, each within gamma_K =
// K 2^-24 / (1 - K 2^-24) of sum |a_k b_k| (K + 2 terms with the bias and the fp32 kernel's
// chunk carries). Hence
//   |y_bf16 - y_fp32| <= (2u + u^2 + 2 gamma_{K+2}) S,   S = sum_k |a_k b_k| (+ |bias|),
// and S is the same op run in fp32 on |a|, |b| (its own error, gamma_K S, is folded in).
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <functional>
#include <limits>
#include <optional>
#include <vector>

#include "m2c/base/error.h"
#include "m2c/base/parallel.h"
#include "m2c/ops/ops.h"

namespace m2c::ops {
namespace {

using In = std::span<const Var>;
using tensor::Precision;

struct Result {
  std::vector<std::vector<float>> v;  // value, then the gradient of each input
};

// f on inputs (randn, seeds 100 + i; |x| when `absolute`) and upstream gradient (randn seed 7, or
// its |.|), at precision p.
Result run(const std::function<Var(In)>& f, const std::vector<Shape>& shapes, Precision p,
           bool absolute = false, bool cache = false) {
  const PrecisionScope scope(p);
  std::optional<Bf16WeightCache> wc;
  if (cache) wc.emplace();
  std::vector<Var> in;
  for (size_t i = 0; i < shapes.size(); ++i) {
    Rng rng(100 + i);
    Tensor t = Tensor::randn(shapes[i], rng);
    if (absolute)
      for (int64_t j = 0; j < t.numel(); ++j) t.data()[j] = std::fabs(t.data()[j]);
    in.push_back(Var::param(t));
  }
  Var y = f(in);
  Rng rng(7);
  Tensor g = Tensor::randn(y.shape(), rng);
  if (absolute)
    for (int64_t j = 0; j < g.numel(); ++j) g.data()[j] = std::fabs(g.data()[j]);
  y.backward(g);
  Result r;
  r.v.push_back(y.data().to_vector());
  for (const Var& x : in) r.v.push_back(x.grad().to_vector());
  return r;
}

// Checks the bilinear bound above for the value and the gradients of the two factors; K: the
// largest inner length of any of the op's products. A bias (input 2) gradient is a plain fp32
// sum in both runs, so it must be bit-identical.
void expect_bilinear_bound(const char* what, const std::function<Var(In)>& f,
                           const std::vector<Shape>& shapes, int64_t K) {
  if (!tensor::bf16_gemm_available()) GTEST_SKIP() << "no AVX512_BF16 on this CPU";
  const Result a = run(f, shapes, Precision::fp32), b = run(f, shapes, Precision::bf16);
  const Result s = run(f, shapes, Precision::fp32, true);
  const double u = std::ldexp(1.0, -8), e32 = std::ldexp(1.0, -24);
  const double gam = (K + 2) * e32 / (1 - (K + 2) * e32);
  const double c = (2 * u + u * u + 2 * gam) * (1 + gam);
  for (size_t i = 0; i < a.v.size(); ++i) {
    ASSERT_EQ(a.v[i].size(), b.v[i].size());
    if (i == 3) {  // the bias
      EXPECT_EQ(0, std::memcmp(a.v[i].data(), b.v[i].data(), 4 * a.v[i].size())) << what << " bias grad";
      continue;
    }
    double worst = 0, diff2 = 0, ref2 = 0;
    for (size_t j = 0; j < a.v[i].size(); ++j) {
      const double d = std::fabs(double(b.v[i][j]) - a.v[i][j]);
      const double bound = c * s.v[i][j] + 1e-30;
      worst = std::max(worst, d / bound);
      diff2 += d * d;
      ref2 += double(a.v[i][j]) * a.v[i][j];
    }
    const std::string part = i ? "grad of input " + std::to_string(i - 1) : "value";
    EXPECT_LE(worst, 1.0) << what << " " << part << ": error / bound";
    // bf16 is really in use: the error is far above fp32's (about 2^-24 relative) ...
    const double rel = std::sqrt(diff2 / std::max(ref2, 1e-300));
    if (ref2 > 0) {
      EXPECT_GT(rel, 1e-4) << what << " " << part << ": bf16 results equal fp32's";
      // ... and of the size the rounding predicts (about u / sqrt(3) per factor, accumulated).
      EXPECT_LT(rel, 2 * u) << what << " " << part;
    }
    std::printf("[bf16] %-22s %-16s max error/bound %.3f, relative L2 %.2e\n", what, part.c_str(),
                worst, rel);
  }
}

TEST(Bf16Ops, BilinearOpsWithinTheRoundingBound) {
  expect_bilinear_bound("matmul", [](In x) { return matmul(x[0], x[1]); }, {{300, 256}, {256, 520}}, 520);
  expect_bilinear_bound("matmul_batched", [](In x) { return matmul(x[0], x[1]); },
                        {{8, 40, 32}, {8, 32, 50}}, 50);
  expect_bilinear_bound("matmul_shared_b", [](In x) { return matmul(x[0], x[1]); },
                        {{4, 33, 64}, {64, 70}}, 4 * 33);
  expect_bilinear_bound("linear", [](In x) { return linear(x[0], x[1], x[2]); },
                        {{4, 87, 128}, {512, 128}, {512}}, 512);
  expect_bilinear_bound("conv1d_nct", [](In x) { return conv1d(x[0], x[1], x[2], {2, 1, 1}); },
                        {{8, 32, 64}, {48, 32, 4}, {48}}, 8 * 64);
  Conv1dParams cnt{1, 3, 3};
  cnt.layout = ConvLayout::kCNT;
  expect_bilinear_bound("conv1d_cnt_implicit", [cnt](In x) { return conv1d(x[0], x[1], x[2], cnt); },
                        {{64, 2, 100}, {64, 64, 3}, {64}}, 2 * 100);
  Conv1dParams one{1, 0, 1};
  one.layout = ConvLayout::kCNT;
  expect_bilinear_bound("conv1d_cnt_1tap", [one](In x) { return conv1d(x[0], x[1], x[2], one); },
                        {{64, 3, 50}, {32, 64, 1}, {32}}, 3 * 50);
  expect_bilinear_bound("conv_transpose1d",
                        [](In x) { return conv_transpose1d(x[0], x[1], x[2], {2, 1, 0, 1}); },
                        {{4, 32, 30}, {32, 48, 4}, {48}}, 4 * 60);
}

// Attention is not bilinear (softmax between its two products); its bound is stated normwise:
// relative Frobenius error of the value and of each gradient at most 8u = 2^-5 for unit-scale
// inputs (two products, each at most about 2u, and softmax's gradient, which scales by P).
TEST(Bf16Ops, AttentionWithinItsNormwiseBound) {
  if (!tensor::bf16_gemm_available()) GTEST_SKIP() << "no AVX512_BF16 on this CPU";
  Tensor mask = Tensor::zeros(Shape{29, 29});
  for (int i = 0; i < 29; ++i)
    for (int j = i + 1; j < 29; ++j) mask.data()[i * 29 + j] = -1e9f;
  AttentionParams p;
  p.n_head = 4;
  auto f = [&](In x) { return attention(x[0], x[1], x[2], mask, p); };
  const std::vector<Shape> shapes{{3, 29, 64}, {3, 29, 64}, {3, 29, 64}};
  const Result a = run(f, shapes, Precision::fp32), b = run(f, shapes, Precision::bf16);
  for (size_t i = 0; i < a.v.size(); ++i) {
    double d2 = 0, r2 = 0;
    for (size_t j = 0; j < a.v[i].size(); ++j) {
      d2 += std::pow(double(b.v[i][j]) - a.v[i][j], 2);
      r2 += double(a.v[i][j]) * a.v[i][j];
    }
    const double rel = std::sqrt(d2 / r2);
    std::printf("[bf16] attention %s relative L2 %.2e\n", i ? "grad" : "value", rel);
    EXPECT_LT(rel, std::ldexp(1.0, -5)) << "attention part " << i;
    EXPECT_GT(rel, 1e-4) << "attention part " << i << ": bf16 results equal fp32's";
  }
}

// The bf16 path's softmax rows (16-lane vectors, libmvec's expf) against the fp32 path's scalar
// rows, per element. Forward: each exp within 4 ulp of glibc's scalar expf (libmvec's stated
// bound) + 1 of that one's; the row sum in another order within 2 (n - 1) u relatively; the
// subtraction of the max is exact in both (same operands); the scale, 2 more: (2n + 6) u of the
// weight, plus FLT_MIN (the vector row flushes weights below it to 0). Backward r_j = p_j (r_j - s): s = sum r_k p_k in another order (with FMA) differs by at
// most 2 n u sum |r_k p_k|, plus 2 u of |r'_j|. Masked (-inf) entries and an all -inf row too.
TEST(Bf16Ops, SoftmaxRowsWithinTheirRoundingBound) {
  Rng rng(3);
  const double u = std::ldexp(1.0, -24);
  for (int64_t n : {1, 5, 16, 17, 87, 100}) {
    for (int masked = 0; masked < 3; ++masked) {
      std::vector<float> x(n), mk(n, 0.f), r(n);
      for (int64_t j = 0; j < n; ++j) {
        x[j] = static_cast<float>((j % 7 == 3 ? 30.0 : 4.0) * rng.normal());  // some below e^-87
        r[j] = static_cast<float>(rng.normal());
        if (masked == 1 && j % 3 == 2) mk[j] = -std::numeric_limits<float>::infinity();
        if (masked == 2) mk[j] = -std::numeric_limits<float>::infinity();
      }
      auto a = x, b = x;
      detail::softmax_row(a.data(), mk.data(), n, Precision::fp32);
      detail::softmax_row(b.data(), mk.data(), n, Precision::bf16);
      for (int64_t j = 0; j < n; ++j)
        ASSERT_LE(std::abs(double(b[j]) - a[j]),
                  (2.0 * n + 6.0) * u * a[j] + std::numeric_limits<float>::min())
            << "n " << n << " masked " << masked << " j " << j << ": " << a[j] << " vs " << b[j];
      if (masked == 2) {
        for (int64_t j = 0; j < n; ++j) ASSERT_EQ(b[j], 0.f);
        continue;
      }
      auto ra = r, rb = r;
      double dot = 0;
      for (int64_t j = 0; j < n; ++j) dot += std::abs(double(r[j]) * a[j]);
      detail::softmax_row_backward(ra.data(), a.data(), n, Precision::fp32);
      detail::softmax_row_backward(rb.data(), a.data(), n, Precision::bf16);
      for (int64_t j = 0; j < n; ++j)
        ASSERT_LE(std::abs(double(rb[j]) - ra[j]), 2.0 * n * u * dot * a[j] + 2.0 * u * std::abs(ra[j]))
            << "backward n " << n << " j " << j;
    }
  }
}

// A NaN score makes the whole row NaN in both forms (the vector row's flush to 0 must not hide it).
TEST(Bf16Ops, SoftmaxRowKeepsNaN) {
  for (int64_t n : {5, 40}) {
    for (Precision p : {Precision::fp32, Precision::bf16}) {
      std::vector<float> x(n, -1.f);
      x[n / 2] = std::numeric_limits<float>::quiet_NaN();
      detail::softmax_row(x.data(), nullptr, n, p);
      for (int64_t j = 0; j < n; ++j) EXPECT_TRUE(std::isnan(x[j])) << "n " << n << " j " << j;
    }
  }
}

TEST(Bf16Ops, DefaultIsFp32BitForBit) {
  EXPECT_EQ(precision(), Precision::fp32);
  auto f = [](In x) { return linear(x[0], x[1], x[2]); };
  const std::vector<Shape> shapes{{2, 50, 96}, {80, 96}, {80}};
  const Result a = run(f, shapes, Precision::fp32);
  Result b;
  {
    std::vector<Var> in;
    for (size_t i = 0; i < shapes.size(); ++i) {
      Rng rng(100 + i);
      in.push_back(Var::param(Tensor::randn(shapes[i], rng)));
    }
    Var y = f(in);  // no scope at all
    Rng rng(7);
    y.backward(Tensor::randn(y.shape(), rng));
    b.v.push_back(y.data().to_vector());
    for (const Var& x : in) b.v.push_back(x.grad().to_vector());
  }
  for (size_t i = 0; i < a.v.size(); ++i)
    EXPECT_EQ(0, std::memcmp(a.v[i].data(), b.v[i].data(), 4 * a.v[i].size())) << i;
  {
    const PrecisionScope outer(Precision::bf16);
    EXPECT_EQ(precision(), Precision::bf16);
    {
      const PrecisionScope inner(Precision::fp32);
      EXPECT_EQ(precision(), Precision::fp32);
    }
    EXPECT_EQ(precision(), Precision::bf16);
  }
  EXPECT_EQ(precision(), Precision::fp32);
}

// The cached bf16 weights give the same bits as rounding while packing, each weight is converted
// once per cache, and a new cache sees weights changed in between.
TEST(Bf16Ops, WeightCacheConvertsOncePerScope) {
  if (!tensor::bf16_gemm_available()) GTEST_SKIP() << "no AVX512_BF16 on this CPU";
  auto f = [](In x) {
    Var h = linear(x[0], x[1], x[2]);
    Var h2 = linear(h, x[1], x[2]);  // the same weight twice
    return conv1d(reshape(h2, {4, 2, 64}), x[3], Var(), {1, 1, 1});
  };
  const std::vector<Shape> shapes{{8, 64}, {64, 64}, {64}, {16, 2, 3}};
  const Result a = run(f, shapes, Precision::bf16, false, false);
  const Result b = run(f, shapes, Precision::bf16, false, true);
  for (size_t i = 0; i < a.v.size(); ++i)
    EXPECT_EQ(0, std::memcmp(a.v[i].data(), b.v[i].data(), 4 * a.v[i].size())) << i;
  Rng rng(3);
  Var x = Var::param(Tensor::randn({8, 64}, rng)), w = Var::param(Tensor::randn({64, 64}, rng));
  const PrecisionScope scope(Precision::bf16);
  std::vector<float> y1;
  {
    Bf16WeightCache wc;
    linear(x, w, Var());
    y1 = linear(x, w, Var()).data().to_vector();
    EXPECT_EQ(wc.conversions(), 1);
    EXPECT_EQ(wc.bytes(), 2 * 64 * 64);
    EXPECT_THROW({ Bf16WeightCache second; }, m2c::Error);
  }
  for (int64_t j = 0; j < w.numel(); ++j) w.data().data()[j] *= 2.f;  // an optimizer step
  Bf16WeightCache wc;
  const std::vector<float> y2 = linear(x, w, Var()).data().to_vector();
  for (size_t j = 0; j < y1.size(); ++j) EXPECT_EQ(y2[j], 2.f * y1[j]) << j;  // x2 is exact in bf16
  EXPECT_EQ(wc.conversions(), 1);
  // Under fp32 the cache is not used.
  const PrecisionScope fp(Precision::fp32);
  linear(x, Var::param(Tensor::randn({32, 64}, rng)), Var());
  EXPECT_EQ(wc.conversions(), 1);
}

TEST(Bf16Ops, ThreadCountDoesNotChangeBits) {
  auto both = [](const char* what, const std::function<Var(In)>& f, const std::vector<Shape>& shapes) {
    const int prev = num_threads();
    set_num_threads(1);
    const Result a = run(f, shapes, Precision::bf16, false, true);
    set_num_threads(2);
    const Result b = run(f, shapes, Precision::bf16, false, true);
    set_num_threads(prev);
    for (size_t i = 0; i < a.v.size(); ++i)
      EXPECT_EQ(0, std::memcmp(a.v[i].data(), b.v[i].data(), 4 * a.v[i].size())) << what << " " << i;
  };
  both("matmul", [](In x) { return matmul(x[0], x[1]); }, {{300, 256}, {256, 520}});
  both("linear", [](In x) { return linear(x[0], x[1], x[2]); }, {{4, 87, 128}, {512, 128}, {512}});
  Conv1dParams cnt{1, 3, 3};
  cnt.layout = ConvLayout::kCNT;
  both("conv1d_cnt", [cnt](In x) { return conv1d(x[0], x[1], x[2], cnt); },
       {{64, 8, 100}, {64, 64, 3}, {64}});
  both("conv_transpose1d", [](In x) { return conv_transpose1d(x[0], x[1], x[2], {2, 1, 0, 1}); },
       {{8, 32, 60}, {32, 48, 4}, {48}});
}

}  // namespace
}  // namespace m2c::ops
