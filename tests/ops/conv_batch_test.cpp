// conv1d / conv_transpose1d batch samples into one GEMM when T is short (h8). A batched call must
// equal the same op run one sample at a time: values and input gradients bit for bit with the
// packed AVX-512 GEMM (its sums do not depend on an element's position), close otherwise;
// weight / bias gradients (summed over samples in groups) to float rounding.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <functional>

#include "common/test_util.h"
#include "m2c/ops/ops.h"

namespace m2c::ops {
namespace {

struct Grads {
  std::vector<float> y, dx, dw, db;
};

// f(x, w, b) on x (N, C, T) at once (per_sample false) or sample by sample.
Grads run(const std::function<Var(const Var&, const Var&, const Var&)>& f, const Tensor& x,
          const Tensor& w, const Tensor& b, const Tensor& dy, bool per_sample) {
  Var vw = Var::param(w.clone()), vb = Var::param(b.clone());
  Grads g;
  const int64_t N = x.dim(0);
  std::vector<float> dx;
  for (int64_t n0 = 0; n0 < N; n0 += per_sample ? 1 : N) {
    const int64_t n1 = per_sample ? n0 + 1 : N;
    Var vx = Var::param(x.slice0(n0, n1).clone());
    Var y = f(vx, vw, vb);
    y.backward(dy.slice0(n0, n1).clone());
    const auto yv = y.data().to_vector(), dxv = vx.grad().to_vector();
    g.y.insert(g.y.end(), yv.begin(), yv.end());
    g.dx.insert(g.dx.end(), dxv.begin(), dxv.end());
  }
  g.dw = vw.grad().to_vector();
  g.db = vb.grad().to_vector();
  return g;
}

void expect_batched_equals_per_sample(
    const char* what, const std::function<Var(const Var&, const Var&, const Var&)>& f,
    Shape xs, Shape ws, int64_t nb, Shape ys) {
  Rng rng(5);
  const Tensor x = Tensor::randn(xs, rng), w = Tensor::randn(ws, rng, 0.f, 0.2f),
               b = Tensor::randn({nb}, rng), dy = Tensor::randn(ys, rng);
  const Grads a = run(f, x, w, b, dy, false), s = run(f, x, w, b, dy, true);
  ASSERT_EQ(a.y.size(), s.y.size()) << what;
#if defined(__AVX512F__)
  EXPECT_EQ(0, std::memcmp(a.y.data(), s.y.data(), sizeof(float) * a.y.size())) << what << " y";
  EXPECT_EQ(0, std::memcmp(a.dx.data(), s.dx.data(), sizeof(float) * a.dx.size())) << what
                                                                                    << " dx";
#else
  EXPECT_TRUE(m2c::testing::all_close(a.y, s.y, 1e-5, 1e-5, what));
  EXPECT_TRUE(m2c::testing::all_close(a.dx, s.dx, 1e-5, 1e-5, what));
#endif
  EXPECT_TRUE(m2c::testing::all_close(a.dw, s.dw, 1e-4, 1e-5, what));
  EXPECT_TRUE(m2c::testing::all_close(a.db, s.db, 1e-4, 1e-5, what));
}

TEST(ConvBatch, Conv1dShortT) {
  // M2C's music VQ-VAE shapes in small: 30 frames, k 3 pad 1, and the k 4 s 2 down-sampler.
  expect_batched_equals_per_sample(
      "conv1d k3p1", [](const Var& x, const Var& w, const Var& b) {
        return conv1d(x, w, b, {1, 1, 1});
      },
      {32, 24, 30}, {20, 24, 3}, 20, {32, 20, 30});
  expect_batched_equals_per_sample(
      "conv1d k4s2p1", [](const Var& x, const Var& w, const Var& b) {
        return conv1d(x, w, b, {2, 1, 1});
      },
      {9, 16, 30}, {8, 16, 4}, 8, {9, 8, 15});
  expect_batched_equals_per_sample(
      "conv1d k3d3p3", [](const Var& x, const Var& w, const Var& b) {
        return conv1d(x, w, b, {1, 3, 3});
      },
      {40, 8, 7}, {12, 8, 3}, 12, {40, 12, 7});
}

TEST(ConvBatch, ConvTranspose1dShortT) {
  expect_batched_equals_per_sample(
      "conv_transpose1d k4s2p1", [](const Var& x, const Var& w, const Var& b) {
        return conv_transpose1d(x, w, b, {2, 1, 0, 1});
      },
      {32, 16, 15}, {16, 10, 4}, 10, {32, 10, 30});
  expect_batched_equals_per_sample(
      "conv_transpose1d k3p1", [](const Var& x, const Var& w, const Var& b) {
        return conv_transpose1d(x, w, b, {1, 1, 0, 1});
      },
      {50, 6, 9}, {6, 7, 3}, 7, {50, 7, 9});
}

}  // namespace
}  // namespace m2c::ops
