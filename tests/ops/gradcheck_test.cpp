// Every op passes gradcheck (tests/common/gradcheck.h) against central finite differences, with
// the default GradcheckOptions unless a case says why it differs.
#include "common/gradcheck.h"

#include <gtest/gtest.h>

#include <cmath>

#include "m2c/ops/ops.h"

namespace m2c::ops {
namespace {

using m2c::testing::gradcheck;
using m2c::testing::GradcheckOptions;
using In = std::span<const Var>;

Var rnd(const Shape& s, uint64_t seed, float scale = 1.f, float shift = 0.f) {
  Rng rng(seed);
  return Var::param(Tensor::randn(s, rng, shift, scale));
}

GradcheckOptions named(const char* op) {
  GradcheckOptions o;
  o.op = op;
  return o;
}

// Positive inputs for log / sqrt / div denominators.
Var positive(const Shape& s, uint64_t seed) {
  Rng rng(seed);
  return Var::param(Tensor::uniform(s, rng, 0.5f, 2.f));
}

TEST(Gradcheck, BinaryBroadcasting) {
  for (auto [sa, sb] : {std::pair<Shape, Shape>{{3, 4}, {3, 4}},
                        {{2, 3, 4}, {4}},
                        {{2, 3, 4}, {3, 1}},
                        {{2, 1, 4}, {1, 3, 1}},
                        {{}, {2, 3}},
                        {{5, 1}, {}}}) {
    EXPECT_TRUE(
        gradcheck([](In x) { return add(x[0], x[1]); }, {rnd(sa, 1), rnd(sb, 2)}, named("add")));
    EXPECT_TRUE(
        gradcheck([](In x) { return sub(x[0], x[1]); }, {rnd(sa, 3), rnd(sb, 4)}, named("sub")));
    EXPECT_TRUE(
        gradcheck([](In x) { return mul(x[0], x[1]); }, {rnd(sa, 5), rnd(sb, 6)}, named("mul")));
    EXPECT_TRUE(gradcheck([](In x) { return div(x[0], x[1]); }, {rnd(sa, 7), positive(sb, 8)},
                          named("div")));
  }
  // The same Var on both sides (x * x) accumulates both contributions.
  EXPECT_TRUE(gradcheck([](In x) { return mul(x[0], x[0]); }, {rnd({3, 3}, 9)}, named("mul_self")));
}

TEST(Gradcheck, UnaryAndScalar) {
  const Shape s{4, 5};
  EXPECT_TRUE(gradcheck([](In x) { return neg(x[0]); }, {rnd(s, 1)}, named("neg")));
  EXPECT_TRUE(gradcheck([](In x) { return x[0] + 2.5f; }, {rnd(s, 2)}, named("add_scalar")));
  EXPECT_TRUE(gradcheck([](In x) { return x[0] * -1.5f; }, {rnd(s, 3)}, named("mul_scalar")));
  EXPECT_TRUE(gradcheck([](In x) { return 2.f - x[0]; }, {rnd(s, 4)}, named("rsub_scalar")));
  EXPECT_TRUE(gradcheck([](In x) { return 3.f / x[0]; }, {positive(s, 5)}, named("rdiv_scalar")));
  EXPECT_TRUE(gradcheck([](In x) { return exp(x[0]); }, {rnd(s, 6)}, named("exp")));
  EXPECT_TRUE(gradcheck([](In x) { return log(x[0]); }, {positive(s, 7)}, named("log")));
  EXPECT_TRUE(gradcheck([](In x) { return tanh(x[0]); }, {rnd(s, 8)}, named("tanh")));
  EXPECT_TRUE(gradcheck([](In x) { return sigmoid(x[0]); }, {rnd(s, 9)}, named("sigmoid")));
  EXPECT_TRUE(gradcheck([](In x) { return gelu(x[0]); }, {rnd(s, 10, 2.f)}, named("gelu")));
  EXPECT_TRUE(gradcheck([](In x) { return sqrt(x[0]); }, {positive(s, 11)}, named("sqrt")));
  EXPECT_TRUE(gradcheck([](In x) { return square(x[0]); }, {rnd(s, 12)}, named("square")));
  // Kinks at 0: skip entries within the finite-difference step of the kink.
  GradcheckOptions kink = named("relu");
  kink.skip = [](int, int64_t, float x) { return std::fabs(x) < 0.05f; };
  EXPECT_TRUE(gradcheck([](In x) { return relu(x[0]); }, {rnd(s, 13)}, kink));
  kink.op = "abs";
  EXPECT_TRUE(gradcheck([](In x) { return abs(x[0]); }, {rnd(s, 14)}, kink));
}

TEST(Gradcheck, Matmul) {
  EXPECT_TRUE(gradcheck([](In x) { return matmul(x[0], x[1]); }, {rnd({5, 7}, 1), rnd({7, 3}, 2)},
                        named("matmul")));
  EXPECT_TRUE(gradcheck([](In x) { return matmul(x[0], x[1]); },
                        {rnd({2, 3, 5, 4}, 3), rnd({2, 3, 4, 6}, 4)}, named("matmul_batched")));
  EXPECT_TRUE(gradcheck([](In x) { return matmul(x[0], x[1]); },
                        {rnd({2, 5, 4}, 5), rnd({4, 6}, 6)}, named("matmul_shared_b")));
  EXPECT_TRUE(gradcheck([](In x) { return linear(x[0], x[1], x[2]); },
                        {rnd({2, 3, 5}, 7), rnd({4, 5}, 8), rnd({4}, 9)}, named("linear")));
  EXPECT_TRUE(gradcheck([](In x) { return linear(x[0], x[1], Var()); },
                        {rnd({6, 5}, 10), rnd({4, 5}, 11)}, named("linear_nobias")));
}

TEST(Gradcheck, Reductions) {
  const Shape s{3, 4, 5};
  EXPECT_TRUE(gradcheck([](In x) { return sum(x[0]); }, {rnd(s, 1)}, named("sum")));
  EXPECT_TRUE(gradcheck([](In x) { return mean(x[0]); }, {rnd(s, 2)}, named("mean")));
  for (int axis : {0, 1, -1}) {
    EXPECT_TRUE(
        gradcheck([axis](In x) { return sum(x[0], axis); }, {rnd(s, 3)}, named("sum_axis")));
    EXPECT_TRUE(gradcheck([axis](In x) { return mean(x[0], axis, true); }, {rnd(s, 4)},
                          named("mean_axis")));
    // Random normals have no ties, and the gap between the top two entries is far above eps.
    EXPECT_TRUE(
        gradcheck([axis](In x) { return max(x[0], axis); }, {rnd(s, 5)}, named("max_axis")));
  }
  EXPECT_TRUE(gradcheck([](In x) { return max(x[0]); }, {rnd(s, 6)}, named("max")));
}

TEST(Gradcheck, SoftmaxAndLosses) {
  EXPECT_TRUE(
      gradcheck([](In x) { return softmax(x[0]); }, {rnd({3, 4, 6}, 1, 2.f)}, named("softmax")));
  EXPECT_TRUE(gradcheck([](In x) { return log_softmax(x[0]); }, {rnd({3, 4, 6}, 2, 2.f)},
                        named("log_softmax")));
  const IndexTensor t({2, 4}, {0, 5, 3, -100, 2, 2, 1, 4});
  EXPECT_TRUE(gradcheck([t](In x) { return cross_entropy(x[0], t); }, {rnd({2, 4, 6}, 3, 2.f)},
                        named("cross_entropy")));
  EXPECT_TRUE(gradcheck([](In x) { return mse_loss(x[0], x[1]); }, {rnd({3, 5}, 4), rnd({3, 5}, 5)},
                        named("mse_loss")));
  GradcheckOptions kink = named("l1_loss");
  Var a = rnd({3, 5}, 6), b = rnd({3, 5}, 7);
  const std::vector<float> av = a.data().to_vector(), bv = b.data().to_vector();
  kink.skip = [av, bv](int, int64_t i, float) { return std::fabs(av[i] - bv[i]) < 0.05f; };
  EXPECT_TRUE(gradcheck([](In x) { return l1_loss(x[0], x[1]); }, {a, b}, kink));
}

TEST(Gradcheck, LayerNorm) {
  EXPECT_TRUE(gradcheck([](In x) { return layer_norm(x[0], x[1], x[2]); },
                        {rnd({2, 3, 8}, 1), rnd({8}, 2, 0.5f, 1.f), rnd({8}, 3)},
                        named("layer_norm")));
  EXPECT_TRUE(gradcheck([](In x) { return layer_norm(x[0], Var(), Var(), 1e-3f); },
                        {rnd({4, 7}, 4)}, named("layer_norm_noaffine")));
}

TEST(Gradcheck, Embedding) {
  const IndexTensor idx({2, 3}, {1, 4, 1, 0, 4, 4});  // repeats test the scatter-add
  EXPECT_TRUE(gradcheck([idx](In x) { return embedding(x[0], idx); }, {rnd({5, 3}, 1)},
                        named("embedding")));
}

TEST(Gradcheck, ShapeOps) {
  EXPECT_TRUE(gradcheck(
      [](In x) {
        return reshape(x[0], {4, -1}) * x[1];
      },
      {rnd({2, 3, 2}, 1), rnd({4, 3}, 2)}, named("reshape")));
  EXPECT_TRUE(gradcheck(
      [](In x) {
        return concat({x[0], x[1], x[2]}, 1);
      },
      {rnd({2, 3, 2}, 3), rnd({2, 1, 2}, 4), rnd({2, 2, 2}, 5)}, named("concat")));
  EXPECT_TRUE(
      gradcheck([](In x) { return slice(x[0], 1, 1, 3); }, {rnd({2, 4, 3}, 6)}, named("slice")));
  EXPECT_TRUE(gradcheck(
      [](In x) {
        return permute(x[0], {2, 0, 1});
      },
      {rnd({2, 3, 4}, 7)}, named("permute")));
  EXPECT_TRUE(gradcheck([](In x) { return transpose(x[0], 0, -1); }, {rnd({2, 3, 4}, 8)},
                        named("transpose")));
  EXPECT_TRUE(
      gradcheck([](In x) { return pad(x[0], -1, 2, 1); }, {rnd({2, 3, 4}, 9)}, named("pad")));
}

TEST(Gradcheck, Conv1d) {
  struct Case {
    int64_t N, Cin, Cout, K, T;
    Conv1dParams p;
    bool bias;
  };
  for (const Case& c :
       {Case{2, 3, 4, 3, 9, {1, 1, 1}, true}, Case{1, 2, 3, 4, 10, {2, 1, 1}, true},
        Case{3, 2, 2, 3, 12, {1, 3, 3}, false}, Case{5, 3, 2, 1, 6, {1, 0, 1}, true},
        Case{2, 2, 3, 3, 11, {3, 2, 2}, true}}) {
    std::vector<Var> in{rnd({c.N, c.Cin, c.T}, 1), rnd({c.Cout, c.Cin, c.K}, 2, 0.5f)};
    if (c.bias) in.push_back(rnd({c.Cout}, 3));
    const Conv1dParams p = c.p;
    EXPECT_TRUE(gradcheck([p](In x) { return conv1d(x[0], x[1], x.size() > 2 ? x[2] : Var(), p); },
                          in, named("conv1d")))
        << "N" << c.N << " K" << c.K << " s" << p.stride << " p" << p.padding << " d" << p.dilation;
  }
}

TEST(Gradcheck, ConvTranspose1d) {
  struct Case {
    int64_t N, Cin, Cout, K, T;
    ConvTranspose1dParams p;
  };
  for (const Case& c : {Case{2, 3, 4, 4, 5, {2, 1, 0, 1}}, Case{1, 2, 3, 3, 6, {1, 1, 0, 1}},
                        Case{4, 2, 2, 3, 4, {2, 0, 1, 1}}, Case{2, 2, 3, 3, 5, {1, 2, 0, 2}}}) {
    std::vector<Var> in{rnd({c.N, c.Cin, c.T}, 1), rnd({c.Cin, c.Cout, c.K}, 2, 0.5f),
                        rnd({c.Cout}, 3)};
    const ConvTranspose1dParams p = c.p;
    EXPECT_TRUE(gradcheck([p](In x) { return conv_transpose1d(x[0], x[1], x[2], p); }, in,
                          named("conv_transpose1d")))
        << "N" << c.N << " K" << c.K << " s" << p.stride << " p" << p.padding;
  }
}

TEST(Gradcheck, Dropout) {
  EXPECT_TRUE(gradcheck([](In x) { return dropout(x[0], 0.3f, uint64_t{42}); }, {rnd({4, 6}, 1)},
                        named("dropout")));
}

TEST(Gradcheck, Attention) {
  const int64_t t = 3;
  const Tensor mask = block_causal_mask(t, 3);
  AttentionParams p;
  p.n_head = 2;
  EXPECT_TRUE(gradcheck([mask, p](In x) { return attention(x[0], x[1], x[2], mask, p); },
                        {rnd({2, 3 * t, 4}, 1), rnd({2, 3 * t, 4}, 2), rnd({2, 3 * t, 4}, 3)},
                        named("attention_masked")));
  // Cross-attention shapes, no mask, dropout on the weights.
  AttentionParams pd;
  pd.n_head = 2;
  pd.dropout_p = 0.25f;
  pd.dropout_key = 7;
  EXPECT_TRUE(gradcheck([pd](In x) { return attention(x[0], x[1], x[2], Tensor(), pd); },
                        {rnd({2, 3, 6}, 4), rnd({2, 5, 6}, 5), rnd({2, 5, 6}, 6)},
                        named("attention_dropout")));
  // Self-attention with one Var as q, k and v.
  EXPECT_TRUE(gradcheck([mask, p](In x) { return attention(x[0], x[0], x[0], mask, p); },
                        {rnd({1, 3 * t, 4}, 7)}, named("attention_self")));
}

TEST(Gradcheck, VectorQuantizeStraightThrough) {
  Rng rng(3);
  const Tensor cb = Tensor::randn({6, 4}, rng);
  // Finite differences of the piecewise-constant z_q are 0, so check the straight-through form
  // explicitly: the gradient of <dy, z_q> wrt z_e equals dy.
  Var z = rnd({2, 3, 4}, 1);
  VqResult r = vector_quantize(z, cb);
  Rng r2(5);
  Tensor dy = Tensor::randn(r.z_q.shape(), r2);
  r.z_q.backward(dy);
  EXPECT_EQ(z.grad().to_vector(), dy.to_vector());
  // Composed with a smooth op, gradcheck of z_e + sg(z_q - z_e) through mse (commitment loss).
  EXPECT_TRUE(gradcheck(
      [cb](In x) {
        VqResult q = vector_quantize(x[0], cb);
        return mse_loss(x[0], q.z_q.detach());
      },
      {rnd({3, 4}, 2)}, named("vq_commit")));
}

}  // namespace
}  // namespace m2c::ops
