// conv1d / conv_transpose1d in ConvLayout::kCNT (C, N, T) must compute what kNCT (N, C, T) does:
// values and the gradients of x, w and b bit for bit (with the packed AVX-512 GEMM, whose sums do
// not depend on an element's position; to 1e-5 with Eigen), on 1 and 2 threads, over strided, dilated,
// padded and 1-tap (no im2col) geometries, batches that split into several GEMM groups, and an
// input used twice (gradients accumulate into a non-zero buffer). The one documented exception,
// an accumulated 1-tap gradient whose GEMM sums more than one 512-deep chunk, is checked to float
// rounding.
#include <gtest/gtest.h>

#include <cstring>
#include <functional>
#include <string>

#include "common/test_util.h"
#include "m2c/base/parallel.h"
#include "m2c/ops/ops.h"

namespace m2c::ops {
namespace {

struct Out {
  std::vector<float> y, dx, dw, db;
};

// (N, C, T) <-> (C, N, T) on plain tensors.
Tensor swap01(const Tensor& a) {
  const int64_t A = a.dim(0), B = a.dim(1), T = a.dim(2);
  Tensor r = Tensor::empty(Shape{B, A, T});
  for (int64_t i = 0; i < A; ++i)
    for (int64_t j = 0; j < B; ++j)
      std::memcpy(r.data() + (j * A + i) * T, a.data() + (i * B + j) * T, sizeof(float) * T);
  return r;
}

using ConvFn = std::function<Var(const Var&, const Var&, const Var&, ConvLayout)>;

// Runs f in the given layout on x (N, C, T) and returns everything in NCT order. twice: the
// input feeds two identical convs whose outputs are added.
Out run(const ConvFn& f, ConvLayout l, const Tensor& x, const Tensor& w, const Tensor& b,
        const Tensor& dy, bool twice, int threads) {
  const int prev = num_threads();
  set_num_threads(threads);
  const bool cnt = l == ConvLayout::kCNT;
  Var vx = Var::param(cnt ? swap01(x) : x.clone()), vw = Var::param(w.clone()),
      vb = Var::param(b.clone());
  Var y = f(vx, vw, vb, l);
  if (twice) y = add(y, f(vx, vw, vb, l));
  y.backward(cnt ? swap01(dy) : dy.clone());
  Out o{(cnt ? swap01(y.data()) : y.data()).to_vector(),
        (cnt ? swap01(vx.grad()) : vx.grad()).to_vector(), vw.grad().to_vector(),
        vb.grad().to_vector()};
  set_num_threads(prev);
  return o;
}

void expect_same_bits(const std::string& what, const std::vector<float>& a,
                      const std::vector<float>& b) {
  ASSERT_EQ(a.size(), b.size()) << what;
#if defined(__AVX512F__)
  EXPECT_EQ(0, std::memcmp(a.data(), b.data(), sizeof(float) * a.size())) << what;
#else
  EXPECT_TRUE(m2c::testing::all_close(b, a, 1e-5, 1e-5, what.c_str()));
#endif
}

// exact_dx false: dx only to float rounding (the documented exception).
void expect_layouts_agree(const std::string& what, const ConvFn& f, Shape xs, Shape ws, int64_t nb,
                          bool twice = false, bool exact_dx = true) {
  Rng rng(11);
  const Tensor x = Tensor::randn(xs, rng), w = Tensor::randn(ws, rng, 0.f, 0.2f),
               b = Tensor::randn({nb}, rng);
  Var probe = f(Var(x), Var(w), Var(b), ConvLayout::kNCT);
  const Tensor dy = Tensor::randn(probe.shape(), rng);
  for (int threads : {1, 2}) {
    const std::string at = what + " (" + std::to_string(threads) + " threads)";
    const Out a = run(f, ConvLayout::kNCT, x, w, b, dy, twice, threads);
    const Out c = run(f, ConvLayout::kCNT, x, w, b, dy, twice, threads);
    expect_same_bits(at + " y", a.y, c.y);
    if (exact_dx)
      expect_same_bits(at + " dx", a.dx, c.dx);
    else
      EXPECT_TRUE(m2c::testing::all_close(c.dx, a.dx, 1e-6, 1e-6, (at + " dx").c_str()));
    expect_same_bits(at + " dw", a.dw, c.dw);
    expect_same_bits(at + " db", a.db, c.db);
  }
}

ConvFn conv(int s, int p, int d) {
  return [=](const Var& x, const Var& w, const Var& b, ConvLayout l) {
    return conv1d(x, w, b, {s, p, d, l});
  };
}
ConvFn convt(int s, int p, int op, int d) {
  return [=](const Var& x, const Var& w, const Var& b, ConvLayout l) {
    return conv_transpose1d(x, w, b, {s, p, op, d, l});
  };
}

TEST(ConvLayout, Conv1dCntEqualsNct) {
  // The M2C music VQ-VAE's convs (30 frames): k3 p1, the dilated res-stack taps, the 1-tap mix.
  expect_layouts_agree("k3 p1", conv(1, 1, 1), {32, 24, 30}, {20, 24, 3}, 20);
  expect_layouts_agree("k3 d9 p9", conv(1, 9, 9), {16, 12, 30}, {12, 12, 3}, 12);
  expect_layouts_agree("k1", conv(1, 0, 1), {32, 40, 30}, {36, 40, 1}, 36);
  // Strided, and padded 1-tap (im2col is not the identity there).
  expect_layouts_agree("k4 s2 p1", conv(2, 1, 1), {9, 16, 30}, {8, 16, 4}, 8);
  expect_layouts_agree("k1 p1", conv(1, 1, 1), {5, 8, 12}, {6, 8, 1}, 6);
  expect_layouts_agree("k1 s2", conv(2, 0, 1), {5, 8, 12}, {6, 8, 1}, 6);
  // Long rows: several forward groups (<= 4 M floats of columns) and weight-gradient groups.
  expect_layouts_agree("k3 p1 long", conv(1, 1, 1), {12, 200, 1100}, {16, 200, 3}, 16);
  // An input used twice: its gradient accumulates.
  expect_layouts_agree("k3 p1 twice", conv(1, 1, 1), {8, 10, 30}, {6, 10, 3}, 6, true);
  expect_layouts_agree("k1 twice", conv(1, 0, 1), {8, 10, 30}, {6, 10, 1}, 6, true);
  // 1-tap, accumulated, 700 output channels (two GEMM chunks added straight into dx).
  expect_layouts_agree("k1 twice deep", conv(1, 0, 1), {4, 10, 30}, {700, 10, 1}, 700, true, false);
}

TEST(ConvLayout, ConvTranspose1dCntEqualsNct) {
  expect_layouts_agree("k4 s2 p1", convt(2, 1, 0, 1), {32, 16, 15}, {16, 10, 4}, 10);
  expect_layouts_agree("k3 p1", convt(1, 1, 0, 1), {50, 6, 9}, {6, 7, 3}, 7);
  expect_layouts_agree("k1", convt(1, 0, 0, 1), {20, 6, 9}, {6, 7, 1}, 7);
  expect_layouts_agree("k4 s2 p1 op1 d2", convt(2, 1, 1, 2), {6, 5, 11}, {5, 4, 4}, 4);
  expect_layouts_agree("k4 s2 p1 twice", convt(2, 1, 0, 1), {6, 8, 15}, {8, 5, 4}, 5, true);
}

TEST(ConvLayout, Shapes) {
  Rng rng(3);
  const Var x(Tensor::randn({7, 5, 30}, rng));  // (C, N, T)
  const Var w(Tensor::randn({4, 7, 3}, rng)), b(Tensor::randn({4}, rng));
  EXPECT_EQ(conv1d(x, w, b, {1, 1, 1, ConvLayout::kCNT}).shape(), (Shape{4, 5, 30}));
  const Var wt(Tensor::randn({7, 4, 4}, rng));
  EXPECT_EQ(conv_transpose1d(x, wt, b, {2, 1, 0, 1, ConvLayout::kCNT}).shape(), (Shape{4, 5, 60}));
}

}  // namespace
}  // namespace m2c::ops
