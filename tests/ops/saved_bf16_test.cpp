// Saved activations in bf16 (ops::saved_bf16(), issue 18): every route that keeps a bf16 copy
// (linear, matmul and its transposed uses, attention, conv1d and conv_transpose1d in each GEMM
// path) and relu's bit mask give the same value and gradients, bit for bit, with the copies on
// and off, and the copies are really made. The inputs hold exact ties (which truncation would
// round the other way) and lines of denormals just below 2^-126 meeting partners >= 1 (which
// the scalar to_bf16 would round up to 2^-126 where the packer makes them 0), so a copy rounded
// any other way than the GEMM packer rounds would change the gradients.
#include <gtest/gtest.h>

#include <bit>
#include <cstring>
#include <functional>
#include <optional>
#include <string>

#include "m2c/ops/ops.h"

namespace m2c::ops {
namespace {

using In = std::span<const Var>;
using tensor::Precision;

// randn values: about 3 in 8 made exact ties (low half 0x8000); every element with a 0 index
// along some axis (row 0, column 0, sample 0, channel 0, ...) a denormal of random sign that
// to_bf16 rounds up to 2^-126.
Tensor tricky(const Shape& s, uint64_t seed) {
  Rng rng(seed);
  Tensor t = Tensor::randn(s, rng);
  const uint32_t tiny[3] = {0x007fffffu, 0x007f8000u, 0x007fc123u};
  for (int64_t i = 0; i < t.numel(); ++i) {
    uint32_t u;
    std::memcpy(&u, t.data() + i, sizeof u);
    if (rng.randint(8) < 3) u = (u & 0xffff0000u) | 0x8000u;
    bool edge = false;
    for (int64_t r = i, d = s.size() - 1; d >= 0; r /= s[static_cast<int>(d)], --d)
      edge = edge || r % s[static_cast<int>(d)] == 0;
    if (edge) u = tiny[rng.randint(3)] | (rng.randint(2) ? 0x80000000u : 0u);
    t.data()[i] = std::bit_cast<float>(u);
  }
  return t;
}

struct RunResult {
  std::vector<std::vector<float>> v;  // value, then each input's gradient
  SavedBf16Stats delta;               // copies and masks made during the run
};

// f on the inputs, each passed through mul_scalar(., 1) so it arrives as an op result (leaves
// keep their fp32 tensors); upstream gradient randn x 256, so the denormals' products are normal.
RunResult run(const std::function<Var(In)>& f, const std::vector<Shape>& shapes, bool copies, bool cache) {
  const PrecisionScope scope(Precision::bf16);
  const SavedBf16Scope saved(copies);
  std::optional<Bf16WeightCache> wc;
  if (cache) wc.emplace();
  std::vector<Var> leaves;
  for (size_t i = 0; i < shapes.size(); ++i) leaves.push_back(Var::param(tricky(shapes[i], 100 + i)));
  const SavedBf16Stats before = saved_bf16_stats();
  Var y;
  {
    std::vector<Var> in;
    for (const Var& l : leaves) in.push_back(mul_scalar(l, 1.f));
    y = f(in);
  }
  Tensor g = tricky(y.shape(), 7);
  for (int64_t j = 0; j < g.numel(); ++j) g.data()[j] *= 256.f;
  y.backward(g);
  RunResult r;
  const SavedBf16Stats after = saved_bf16_stats();
  r.delta = {after.copies - before.copies, after.bytes - before.bytes, after.relu_masks - before.relu_masks};
  r.v.push_back(y.data().to_vector());
  for (const Var& l : leaves) r.v.push_back(l.grad().to_vector());
  return r;
}

// Off, on, and on with the weight cache (whose copies round the same way): all the same bits.
// Returns the "on" run's counts.
SavedBf16Stats expect_identical(const std::string& what, const std::function<Var(In)>& f,
                                const std::vector<Shape>& shapes) {
  const RunResult off = run(f, shapes, false, false), on = run(f, shapes, true, false);
  const RunResult cached = run(f, shapes, true, true);
  EXPECT_EQ(off.delta.copies, 0) << what;
  EXPECT_EQ(off.delta.relu_masks, 0) << what;
  for (size_t i = 0; i < off.v.size(); ++i) {
    const std::string part = i ? "grad of input " + std::to_string(i - 1) : "value";
    EXPECT_EQ(off.v[i].size(), on.v[i].size());
    if (off.v[i].size() != on.v[i].size()) continue;
    EXPECT_EQ(0, std::memcmp(off.v[i].data(), on.v[i].data(), 4 * off.v[i].size())) << what << " " << part;
    EXPECT_EQ(0, std::memcmp(off.v[i].data(), cached.v[i].data(), 4 * off.v[i].size()))
        << what << " " << part << " (weight cache)";
  }
  return on.delta;
}

TEST(SavedBf16, LinearAndMatmulBitIdentical) {
  if (!tensor::bf16_gemm_available()) GTEST_SKIP() << "no AVX512_BF16 on this CPU";
  auto s = expect_identical("linear", [](In x) { return linear(x[0], x[1], x[2]); },
                            {{3, 37, 64}, {48, 64}, {48}});
  EXPECT_EQ(s.copies, 1);  // x only: the weight is a product's operand but not a saved input
  EXPECT_EQ(s.bytes, 2 * 3 * 37 * 64);
  // Three projections of one value (attention's query, key, value): one copy.
  s = expect_identical(
      "linear_shared_input",
      [](In x) { return linear(x[0], x[1], Var()) + linear(x[0], x[2], Var()) + linear(x[0], x[3], Var()); },
      {{50, 40}, {40, 40}, {40, 40}, {40, 40}});
  EXPECT_EQ(s.copies, 1);
  s = expect_identical("matmul", [](In x) { return matmul(x[0], x[1]); }, {{40, 64}, {64, 56}});
  EXPECT_EQ(s.copies, 2);
  expect_identical("matmul_batched", [](In x) { return matmul(x[0], x[1]); }, {{3, 20, 32}, {3, 32, 24}});
  expect_identical("matmul_shared_b", [](In x) { return matmul(x[0], x[1]); }, {{3, 20, 32}, {32, 24}});
  // Transposed operands: the products read a^T / b^T from a transpose's fresh result.
  s = expect_identical("matmul_a_transposed", [](In x) { return matmul(transpose(x[0], 0, 1), x[1]); },
                       {{64, 40}, {64, 56}});
  EXPECT_EQ(s.copies, 2);
  expect_identical("matmul_b_transposed", [](In x) { return matmul(x[0], transpose(x[1], 1, 2)); },
                   {{3, 20, 32}, {3, 24, 32}});
  // A leaf's (a parameter's) fp32 tensor stays: a copy would only add memory.
  const PrecisionScope scope(Precision::bf16);
  const SavedBf16Stats before = saved_bf16_stats();
  Rng rng(1);
  Var a = Var::param(Tensor::randn({8, 16}, rng)), b = Var::param(Tensor::randn({16, 4}, rng));
  matmul(a, b);
  // An op result that something else holds (here a second handle's view) keeps its tensor too.
  Var c = mul_scalar(a, 2.f);
  const Tensor held = c.data();
  matmul(c, b);
  EXPECT_EQ(saved_bf16_stats().copies, before.copies);
}

// gelu_linear recomputes GELU's output in the backward: the same bits as linear(gelu(z)).
TEST(SavedBf16, GeluLinearBitIdentical) {
  if (!tensor::bf16_gemm_available()) GTEST_SKIP() << "no AVX512_BF16 on this CPU";
  const std::vector<Shape> shapes{{3, 29, 96}, {64, 96}, {64}};
  expect_identical("gelu_linear", [](In x) { return gelu_linear(x[0], x[1], x[2]); }, shapes);
  expect_identical("gelu_linear_no_bias", [](In x) { return gelu_linear(x[0], x[1], Var()); },
                   {{40, 96}, {64, 96}});
  const RunResult fused = run([](In x) { return gelu_linear(x[0], x[1], x[2]); }, shapes, true, true);
  const RunResult plain = run([](In x) { return linear(gelu(x[0]), x[1], x[2]); }, shapes, false, true);
  for (size_t i = 0; i < fused.v.size(); ++i)
    EXPECT_EQ(0, std::memcmp(fused.v[i].data(), plain.v[i].data(), 4 * fused.v[i].size())) << i;
}

TEST(SavedBf16, AttentionBitIdentical) {
  if (!tensor::bf16_gemm_available()) GTEST_SKIP() << "no AVX512_BF16 on this CPU";
  Tensor mask = Tensor::zeros(Shape{21, 21});
  for (int i = 0; i < 21; ++i)
    for (int j = i + 1; j < 21; ++j) mask.data()[i * 21 + j] = -1e9f;
  AttentionParams p;
  p.n_head = 4;
  auto s = expect_identical("attention", [&](In x) { return attention(x[0], x[1], x[2], mask, p); },
                            {{3, 21, 64}, {3, 21, 64}, {3, 21, 64}});
  EXPECT_EQ(s.copies, 3);
  AttentionParams pd = p;
  pd.dropout_p = 0.25f;
  pd.dropout_key = 99;
  expect_identical("attention_dropout_cross",
                   [&](In x) { return attention(x[0], x[1], x[2], Tensor(), pd); },
                   {{2, 13, 32}, {2, 21, 32}, {2, 21, 32}});
  // One value as q, k and v: one copy.
  s = expect_identical("attention_self", [&](In x) { return attention(x[0], x[0], x[0], mask, p); },
                       {{3, 21, 64}});
  EXPECT_EQ(s.copies, 1);
}

TEST(SavedBf16, ConvolutionsBitIdenticalInEveryGemmPath) {
  if (!tensor::bf16_gemm_available()) GTEST_SKIP() << "no AVX512_BF16 on this CPU";
  auto conv = [](Conv1dParams p) { return [p](In x) { return conv1d(x[0], x[1], x[2], p); }; };
  Conv1dParams nct{2, 1, 1};  // strided: im2col materialised, samples gathered
  auto s = expect_identical("conv1d_nct_strided", conv(nct), {{5, 16, 40}, {24, 16, 4}, {24}});
  EXPECT_EQ(s.copies, 1);
  expect_identical("conv1d_nct_same", conv({1, 2, 2}), {{40, 8, 30}, {12, 8, 3}, {12}});
  Conv1dParams cnt{1, 3, 3};  // CNT, stride 1, length kept: the GEMM's implicit im2col
  cnt.layout = ConvLayout::kCNT;
  expect_identical("conv1d_cnt_implicit", conv(cnt), {{16, 6, 30}, {16, 16, 3}, {16}});
  Conv1dParams one{1, 0, 1};  // CNT 1 tap: the activations themselves
  one.layout = ConvLayout::kCNT;
  expect_identical("conv1d_cnt_1tap", conv(one), {{16, 6, 30}, {8, 16, 1}, {8}});
  Conv1dParams down{2, 1, 1};
  down.layout = ConvLayout::kCNT;
  expect_identical("conv1d_cnt_strided", conv(down), {{16, 6, 30}, {8, 16, 4}, {8}});
  auto convt = [](ConvTranspose1dParams p) {
    return [p](In x) { return conv_transpose1d(x[0], x[1], x[2], p); };
  };
  s = expect_identical("conv_transpose1d_nct", convt({2, 1, 0, 1}), {{6, 16, 20}, {16, 12, 4}, {12}});
  EXPECT_EQ(s.copies, 1);
  ConvTranspose1dParams tc{2, 1, 0, 1};
  tc.layout = ConvLayout::kCNT;
  expect_identical("conv_transpose1d_cnt", convt(tc), {{16, 6, 20}, {16, 12, 4}, {12}});
}

// relu keeps its bits of y > 0, and the conv after it then copies y (the residual block's order).
TEST(SavedBf16, ReluMaskBitIdentical) {
  if (!tensor::bf16_gemm_available()) GTEST_SKIP() << "no AVX512_BF16 on this CPU";
  Conv1dParams cnt{1, 1, 1};
  cnt.layout = ConvLayout::kCNT;
  auto s = expect_identical("relu_conv", [cnt](In x) { return conv1d(relu(x[0]), x[1], x[2], cnt); },
                            {{16, 5, 70}, {16, 16, 3}, {16}});
  EXPECT_EQ(s.relu_masks, 1);
  EXPECT_EQ(s.copies, 1);
  // Lengths around the 64-bit words.
  for (int64_t n : {1, 63, 64, 65, 200}) {
    s = expect_identical("relu_" + std::to_string(n), [](In x) { return relu(x[0]); }, {{n}});
    EXPECT_EQ(s.relu_masks, 1);
  }
}

}  // namespace
}  // namespace m2c::ops
