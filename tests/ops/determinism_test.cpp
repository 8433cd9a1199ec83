// Thread-count independence (STYLE C14): the same inputs give bit-identical values and gradients
// with 1 and 2 OpenMP threads, for the parallel kernels (GEMM-backed ops, conv, softmax,
// layer_norm, attention, cross-entropy, reductions, dropout).
#include <gtest/gtest.h>

#include <cstring>

#include "m2c/base/parallel.h"
#include "m2c/ops/ops.h"

namespace m2c::ops {
namespace {

using In = std::span<const Var>;

std::vector<std::vector<float>> run_with_threads(int threads, const std::function<Var(In)>& f,
                                                 const std::vector<Shape>& shapes) {
  const int prev = num_threads();
  set_num_threads(threads);
  std::vector<Var> in;
  for (size_t i = 0; i < shapes.size(); ++i) {
    Rng rng(100 + i);
    in.push_back(Var::param(Tensor::randn(shapes[i], rng)));
  }
  Var y = f(in);
  Rng rng(7);
  y.backward(Tensor::randn(y.shape(), rng));
  std::vector<std::vector<float>> r{y.data().to_vector()};
  for (const Var& x : in) r.push_back(x.grad().to_vector());
  set_num_threads(prev);
  return r;
}

void expect_bit_identical(const char* what, const std::function<Var(In)>& f,
                          const std::vector<Shape>& shapes) {
  const auto a = run_with_threads(1, f, shapes), b = run_with_threads(2, f, shapes);
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    ASSERT_EQ(a[i].size(), b[i].size());
    EXPECT_EQ(0, std::memcmp(a[i].data(), b[i].data(), sizeof(float) * a[i].size()))
        << what << (i ? " grad of input " + std::to_string(i - 1) : " value");
  }
}

TEST(Determinism, OneVsTwoThreads) {
  expect_bit_identical("matmul", [](In x) { return matmul(x[0], x[1]); }, {{300, 256}, {256, 520}});
  expect_bit_identical("matmul_batched", [](In x) { return matmul(x[0], x[1]); },
                       {{8, 40, 32}, {8, 32, 50}});
  expect_bit_identical("linear", [](In x) { return linear(x[0], x[1], x[2]); },
                       {{4, 87, 128}, {512, 128}, {512}});
  expect_bit_identical("conv1d_b8",
                       [](In x) {
                         return conv1d(x[0], x[1], x[2], {2, 1, 1});
                       },
                       {{8, 32, 64}, {48, 32, 4}, {48}});
  expect_bit_identical("conv1d_b2",
                       [](In x) {
                         return conv1d(x[0], x[1], x[2], {1, 3, 3});
                       },
                       {{2, 64, 100}, {64, 64, 3}, {64}});
  expect_bit_identical("conv_transpose1d",
                       [](In x) {
                         return conv_transpose1d(x[0], x[1], x[2], {2, 1, 0, 1});
                       },
                       {{6, 32, 40}, {32, 24, 4}, {24}});
  expect_bit_identical("softmax", [](In x) { return softmax(x[0]); }, {{64, 87, 87}});
  expect_bit_identical("layer_norm", [](In x) { return layer_norm(x[0], x[1], x[2]); },
                       {{16, 87, 256}, {256}, {256}});
  const Tensor mask = block_causal_mask(29, 3);
  expect_bit_identical("attention",
                       [mask](In x) {
                         AttentionParams p;
                         p.n_head = 4;
                         p.dropout_p = 0.1f;
                         p.dropout_key = 3;
                         return attention(x[0], x[1], x[2], mask, p);
                       },
                       {{4, 87, 64}, {4, 87, 64}, {4, 87, 64}});
  const IndexTensor t({2000}, std::vector<int64_t>(2000, 3));
  expect_bit_identical("cross_entropy", [t](In x) { return cross_entropy(x[0], t); }, {{2000, 64}});
  expect_bit_identical("sum", [](In x) { return sum(x[0]) + mean(sum(x[0], 1)); }, {{300, 500}});
  expect_bit_identical("dropout+gelu", [](In x) { return gelu(dropout(x[0], 0.2f, uint64_t{11})); },
                       {{300, 500}});
  expect_bit_identical("embedding",
                       [](In x) {
                         std::vector<int64_t> ids(4000);
                         for (size_t i = 0; i < ids.size(); ++i) ids[i] = (i * 37) % 100;
                         return embedding(x[0], IndexTensor({4000}, ids));
                       },
                       {{100, 64}});
}

}  // namespace
}  // namespace m2c::ops
