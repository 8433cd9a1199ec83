// autograd::grad_slot: a backward kernel that finds its input's gradient untouched assigns
// instead of accumulating into zeros (no zero-fill, no read of the zeros). Every op that does so
// must give the bits that accumulating into zeros gives, -0 included (0 + -0 is +0): each op is
// run twice on the same inputs, once with its inputs' gradients untouched (fresh) and once with
// them zero-filled first (grad_ref, so the kernel accumulates), and the gradients compared bit for
// bit. The upstream gradient holds -0 entries and negative values so that -0 products occur
// (relu's zero derivative times a negative gradient, a dropped element's -0).
#include <gtest/gtest.h>

#include <cstring>
#include <functional>
#include <string>
#include <utility>
#include <vector>

#include "m2c/autograd/var.h"
#include "m2c/ops/ops.h"

namespace m2c::ops {
namespace {

using In = std::span<const Var>;
using tensor::Precision;

std::vector<std::vector<float>> grads(const std::function<Var(In)>& f, const std::vector<Shape>& shapes,
                                      bool pre_touch, Precision prec, bool saved) {
  const PrecisionScope scope(prec);
  const SavedBf16Scope keep(saved);
  std::vector<Var> leaves;
  for (size_t i = 0; i < shapes.size(); ++i) {
    Rng rng(100 + i);
    Tensor t = Tensor::randn(shapes[i], rng);
    for (int64_t j = 0; j < t.numel(); j += 7) t.data()[j] = 0.f;  // relu / gelu at 0
    leaves.push_back(Var::param(t));
    if (pre_touch) autograd::grad_ref(leaves.back());
  }
  const Var y = f(leaves);
  Rng rng(7);
  Tensor g = Tensor::randn(y.shape(), rng);
  for (int64_t j = 0; j < g.numel(); j += 5) g.data()[j] = -0.f;
  y.backward(g);
  std::vector<std::vector<float>> r;
  for (const Var& l : leaves) r.push_back(l.grad().to_vector());
  return r;
}

void expect_fresh_equals_zeros(const std::string& what, const std::function<Var(In)>& f,
                               const std::vector<Shape>& shapes) {
  for (Precision prec : {Precision::fp32, Precision::bf16}) {
    for (bool saved : {false, true}) {
      if (prec == Precision::fp32 && saved) continue;
      const auto fresh = grads(f, shapes, false, prec, saved);
      const auto zeros = grads(f, shapes, true, prec, saved);
      for (size_t i = 0; i < fresh.size(); ++i) {
        ASSERT_EQ(fresh[i].size(), zeros[i].size());
        EXPECT_EQ(0, std::memcmp(fresh[i].data(), zeros[i].data(), 4 * fresh[i].size()))
            << what << " grad of input " << i << (prec == Precision::bf16 ? " bf16" : " fp32")
            << (saved ? " saved bf16" : "");
      }
    }
  }
}

TEST(GradSlot, FreshGradientsEqualAccumulatingIntoZeros) {
  expect_fresh_equals_zeros("linear", [](In x) { return linear(x[0], x[1], x[2]); },
                            {{3, 37, 64}, {48, 64}, {48}});
  expect_fresh_equals_zeros("linear_no_bias", [](In x) { return linear(x[0], x[1], Var()); },
                            {{50, 40}, {24, 40}});
  expect_fresh_equals_zeros("gelu_linear", [](In x) { return gelu_linear(x[0], x[1], x[2]); },
                            {{2, 30, 96}, {40, 96}, {40}});
  expect_fresh_equals_zeros("matmul", [](In x) { return matmul(x[0], x[1]); }, {{40, 64}, {64, 56}});
  expect_fresh_equals_zeros("matmul_batched", [](In x) { return matmul(x[0], x[1]); },
                            {{3, 20, 32}, {3, 32, 24}});
  expect_fresh_equals_zeros("matmul_shared_b", [](In x) { return matmul(x[0], x[1]); },
                            {{3, 20, 32}, {32, 24}});
  expect_fresh_equals_zeros("add", [](In x) { return add(x[0], x[1]); }, {{4, 33}, {4, 33}});
  expect_fresh_equals_zeros("add_self", [](In x) { return add(x[0], x[0]); }, {{70}});
  expect_fresh_equals_zeros("add_broadcast", [](In x) { return add(x[0], x[1]); }, {{4, 33}, {33}});
  expect_fresh_equals_zeros("sub", [](In x) { return sub(x[0], x[1]); }, {{5, 17}, {5, 17}});
  expect_fresh_equals_zeros("relu", [](In x) { return relu(x[0]); }, {{3, 100}});
  expect_fresh_equals_zeros("gelu", [](In x) { return gelu(x[0]); }, {{1000}});
  expect_fresh_equals_zeros("tanh", [](In x) { return tanh(x[0]); }, {{77}});
  expect_fresh_equals_zeros("mul_scalar", [](In x) { return mul_scalar(x[0], -2.f); }, {{77}});
  AttentionParams ap;
  ap.n_head = 4;
  ap.dropout_p = 0.2f;
  ap.dropout_key = 5;
  const Tensor mask = block_causal_mask(5, 3);
  expect_fresh_equals_zeros("attention", [&](In x) { return attention(x[0], x[1], x[2], mask, ap); },
                            {{3, 15, 16}, {3, 15, 16}, {3, 15, 16}});
  expect_fresh_equals_zeros("attention_self", [&](In x) { return attention(x[0], x[0], x[0], mask, ap); },
                            {{2, 15, 16}});
  expect_fresh_equals_zeros("attention_q_is_v", [&](In x) { return attention(x[0], x[1], x[0], Tensor(), ap); },
                            {{2, 6, 8}, {2, 6, 8}});
  for (ConvLayout layout : {ConvLayout::kNCT, ConvLayout::kCNT}) {
    const bool cnt = layout == ConvLayout::kCNT;  // x is (C, N, T) instead of (N, C, T)
    const std::string l = cnt ? "_cnt" : "_nct";
    const Conv1dParams same{1, 1, 1, layout}, strided{2, 1, 1, layout}, dilated{1, 2, 2, layout};
    for (auto [name, p] : {std::pair{"conv1d", same}, {"conv1d_strided", strided}, {"conv1d_dilated", dilated}})
      expect_fresh_equals_zeros(name + l, [p](In x) { return conv1d(relu(x[0]), x[1], x[2], p); },
                                {cnt ? Shape{6, 4, 40} : Shape{4, 6, 40}, {8, 6, 3}, {8}});
    const ConvTranspose1dParams up{2, 1, 1, 1, layout};
    expect_fresh_equals_zeros("conv_transpose1d" + l, [up](In x) { return conv_transpose1d(x[0], x[1], x[2], up); },
                              {cnt ? Shape{8, 4, 20} : Shape{4, 8, 20}, {8, 6, 4}, {6}});
  }
  expect_fresh_equals_zeros("dropout", [](In x) { return dropout(x[0], 0.3f, uint64_t{99}, true); },
                            {{1003}});
}

}  // namespace
}  // namespace m2c::ops
