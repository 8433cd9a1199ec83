// Each fused op equals its composition of primitives (STYLE C5), values and gradients:
// layer_norm, softmax, cross_entropy, gelu, attention, conv1d / conv_transpose1d, vector
// quantisation. Also checks that the gradcheck helper itself catches broken backward functions.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "common/gradcheck.h"
#include "common/test_util.h"
#include "m2c/ops/ops.h"

namespace m2c::ops {
namespace {

using In = std::span<const Var>;

Var rnd(const Shape& s, uint64_t seed, float scale = 1.f) {
  Rng rng(seed);
  return Var::param(Tensor::randn(s, rng, 0.f, scale));
}

Var fresh(const Var& v) { return Var::param(v.data().clone()); }

// Runs f on fresh copies of the inputs, backprops dy, returns {output, grads...}.
std::vector<std::vector<float>> run(const std::function<Var(In)>& f, const std::vector<Var>& xs,
                                    uint64_t dy_seed) {
  std::vector<Var> in;
  for (const Var& x : xs) in.push_back(fresh(x));
  Var y = f(in);
  Rng rng(dy_seed);
  y.backward(Tensor::randn(y.shape(), rng));
  std::vector<std::vector<float>> r{y.data().to_vector()};
  for (const Var& x : in) r.push_back(x.grad().to_vector());
  return r;
}

void expect_same(const std::function<Var(In)>& fused, const std::function<Var(In)>& composed,
                 const std::vector<Var>& xs, double atol, double rtol, const char* what) {
  auto a = run(fused, xs, 99), b = run(composed, xs, 99);
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i)
    EXPECT_TRUE(m2c::testing::all_close(
        a[i], b[i], atol, rtol,
        std::string(what) + (i ? " grad " + std::to_string(i - 1) : " value")));
}

TEST(Fused, LayerNormEqualsComposition) {
  const float eps = 1e-5f;
  expect_same([eps](In x) { return layer_norm(x[0], x[1], x[2], eps); },
              [eps](In x) {
                Var mu = mean(x[0], -1, true);
                Var xc = x[0] - mu;
                Var var = mean(square(xc), -1, true);
                return xc / sqrt(var + eps) * x[1] + x[2];
              },
              {rnd({3, 5, 16}, 1, 2.f), rnd({16}, 2), rnd({16}, 3)}, 2e-5, 1e-4, "layer_norm");
}

TEST(Fused, SoftmaxEqualsComposition) {
  expect_same([](In x) { return softmax(x[0]); },
              [](In x) {
                Var e = exp(x[0] - max(x[0], -1, true).detach());
                return e / sum(e, -1, true);
              },
              {rnd({4, 3, 10}, 1, 3.f)}, 1e-6, 1e-5, "softmax");
  expect_same([](In x) { return log_softmax(x[0]); }, [](In x) { return log(softmax(x[0])); },
              {rnd({4, 10}, 2, 3.f)}, 1e-5, 1e-5, "log_softmax");
}

TEST(Fused, CrossEntropyEqualsComposition) {
  const int64_t R = 12, C = 7;
  std::vector<int64_t> t(R);
  std::vector<float> onehot(R * C, 0.f);
  int64_t valid = 0;
  for (int64_t r = 0; r < R; ++r) {
    t[r] = r % 4 == 3 ? -1 : (r * 5) % C;
    if (t[r] >= 0) {
      onehot[r * C + t[r]] = 1.f;
      ++valid;
    }
  }
  const IndexTensor target({R}, t);
  const Var oh(Tensor::from_vector({R, C}, onehot));
  expect_same([target](In x) { return cross_entropy(x[0], target, -1); },
              [oh, valid](In x) { return sum(log_softmax(x[0]) * oh) * (-1.f / valid); },
              {rnd({R, C}, 1, 3.f)}, 1e-6, 1e-5, "cross_entropy");
  // All rows ignored: loss 0, zero gradient.
  Var x = rnd({2, 3}, 5);
  Var l = cross_entropy(x, IndexTensor({2}, {-100, -100}));
  EXPECT_EQ(l.item(), 0.f);
}

TEST(Fused, GeluMatchesErfFormulaInDouble) {
  Var x = rnd({1000}, 1, 3.f);
  Var y = gelu(x);
  y.backward(Tensor::ones({1000}));
  for (int64_t i = 0; i < 1000; ++i) {
    const double v = x.data().data()[i];
    const double want = 0.5 * v * (1 + std::erf(v / std::sqrt(2.0)));
    const double dwant =
        0.5 * (1 + std::erf(v / std::sqrt(2.0))) + v * std::exp(-0.5 * v * v) / std::sqrt(2 * M_PI);
    EXPECT_NEAR(y.data().data()[i], want, 1e-6 + 1e-6 * std::fabs(want)) << v;
    EXPECT_NEAR(x.grad().data()[i], dwant, 1e-6 + 1e-6 * std::fabs(dwant)) << v;
  }
}

// Attention by primitives: split heads with reshape/permute, matmul, mask add, softmax.
Var attention_composed(const Var& q, const Var& k, const Var& v, const Tensor& mask, int H) {
  const int64_t B = q.dim(0), Tq = q.dim(1), Tk = k.dim(1), C = q.dim(2), D = C / H;
  auto heads = [&](const Var& x, int64_t T) {
    return permute(reshape(x, {B, T, H, D}), {0, 2, 1, 3});
  };
  Var s = matmul(heads(q, Tq), transpose(heads(k, Tk), -1, -2)) * (1.f / std::sqrt(float(D)));
  if (mask.defined()) s = s + Var(mask);
  Var y = matmul(softmax(s), heads(v, Tk));
  return reshape(permute(y, {0, 2, 1, 3}), {B, Tq, C});
}

TEST(Fused, AttentionEqualsComposition) {
  const int64_t t = 5, T = 3 * t;
  const Tensor mask = block_causal_mask(t, 3);
  AttentionParams p;
  p.n_head = 4;
  expect_same([mask, p](In x) { return attention(x[0], x[1], x[2], mask, p); },
              [mask](In x) { return attention_composed(x[0], x[1], x[2], mask, 4); },
              {rnd({3, T, 16}, 1), rnd({3, T, 16}, 2), rnd({3, T, 16}, 3)}, 1e-5, 1e-4,
              "attention");
  // A batched (B, Tq, Tk) mask from booleans, cross-attention lengths.
  Tensor mb = Tensor::empty({2, 4, 6});
  for (int64_t i = 0; i < mb.numel(); ++i)
    mb.data()[i] = ((i * 7) % 3 != 0 || i % 6 == 0) ? 0.f : -std::numeric_limits<float>::infinity();
  EXPECT_EQ(mask_from_bool({1, 0}, 1, 2).at({0, 1}), -std::numeric_limits<float>::infinity());
  EXPECT_EQ(mask_from_bool({1, 0}, 1, 2).at({0, 0}), 0.f);
  AttentionParams p2;
  p2.n_head = 2;
  expect_same([mb, p2](In x) { return attention(x[0], x[1], x[2], mb, p2); },
              [mb](In x) {
                return attention_composed(x[0], x[1], x[2], mb.reshape({2, 1, 4, 6}), 2);
              },
              {rnd({2, 4, 8}, 4), rnd({2, 6, 8}, 5), rnd({2, 6, 8}, 6)}, 1e-5, 1e-4,
              "attention_bool_mask");
}

TEST(Fused, BlockCausalMaskPattern) {
  const Tensor m = block_causal_mask(2, 3);  // token i sees j iff j % 2 <= i % 2
  ASSERT_EQ(m.shape(), (Shape{6, 6}));
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 6; ++j) EXPECT_EQ(m.at({i, j}) == 0.f, (j % 2) <= (i % 2)) << i << "," << j;
  EXPECT_EQ(m.at({0, 1}), -std::numeric_limits<float>::infinity());
}

TEST(Fused, AttentionFullyMaskedRowGivesZeros) {
  Var q = rnd({1, 2, 4}, 1), k = rnd({1, 3, 4}, 2), v = rnd({1, 3, 4}, 3);
  Tensor mask = mask_from_bool({0, 0, 0, 1, 1, 0}, 2, 3);
  AttentionParams p;
  Var y = attention(q, k, v, mask, p);
  for (int c = 0; c < 4; ++c) EXPECT_EQ(y.data().at({0, 0, c}), 0.f);
  EXPECT_FALSE(std::isnan(y.data().at({0, 1, 0})));
}

// conv1d by primitives for stride 1: sum over taps of x_pad[..., k d : k d + To] @ W_k^T.
Var conv1d_composed(const Var& x, const Var& w, const Var& b, int pad_, int dil) {
  const int64_t Cout = w.dim(0), Cin = w.dim(1), K = w.dim(2);
  Var xp = pad(x, 2, pad_, pad_);
  const int64_t To = xp.dim(2) - dil * (K - 1);
  Var acc;
  for (int64_t k = 0; k < K; ++k) {
    Var xs = transpose(slice(xp, 2, k * dil, k * dil + To), 1, 2);          // (N, To, Cin)
    Var wk = transpose(reshape(slice(w, 2, k, k + 1), {Cout, Cin}), 0, 1);  // (Cin, Cout)
    Var term = matmul(xs, wk);                                              // (N, To, Cout)
    acc = acc.defined() ? acc + term : term;
  }
  return transpose(acc + b, 1, 2);
}

TEST(Fused, Conv1dEqualsComposition) {
  for (int dil : {1, 2}) {
    for (int64_t N : {2, 5}) {  // both the serial-GEMM and the per-sample parallel paths
      Conv1dParams p{1, 2, dil};
      expect_same([p](In x) { return conv1d(x[0], x[1], x[2], p); },
                  [dil](In x) { return conv1d_composed(x[0], x[1], x[2], 2, dil); },
                  {rnd({N, 6, 20}, 1), rnd({5, 6, 3}, 2), rnd({5}, 3)}, 1e-5, 1e-4, "conv1d");
    }
  }
}

// Naive double-precision conv1d for strided cases.
std::vector<double> conv1d_naive(const Tensor& x, const Tensor& w, Conv1dParams p, int64_t To) {
  const int64_t N = x.dim(0), Cin = x.dim(1), T = x.dim(2), Cout = w.dim(0), K = w.dim(2);
  std::vector<double> y(N * Cout * To, 0.0);
  for (int64_t n = 0; n < N; ++n)
    for (int64_t co = 0; co < Cout; ++co)
      for (int64_t t = 0; t < To; ++t)
        for (int64_t ci = 0; ci < Cin; ++ci)
          for (int64_t k = 0; k < K; ++k) {
            const int64_t i = t * p.stride - p.padding + k * p.dilation;
            if (i >= 0 && i < T)
              y[(n * Cout + co) * To + t] += double(x.at({n, ci, i})) * w.at({co, ci, k});
          }
  return y;
}

TEST(Fused, Conv1dStridedMatchesNaive) {
  Conv1dParams p{2, 1, 1};  // Bailando's down-sampling conv: k 4, stride 2, pad 1
  Var x = rnd({3, 4, 16}, 1), w = rnd({5, 4, 4}, 2);
  Var y = conv1d(x, w, Var(), p);
  ASSERT_EQ(y.shape(), (Shape{3, 5, 8}));
  const auto want = conv1d_naive(x.data(), w.data(), p, 8);
  const std::vector<float> yv = y.data().to_vector();
  const std::vector<double> got(yv.begin(), yv.end());
  EXPECT_TRUE(m2c::testing::all_close(got, want, 1e-5, 1e-5, "conv1d stride 2"));
}

TEST(Fused, ConvTranspose1dIsTheAdjointOfConv1d) {
  // <convT(x; w), y> == <x, conv1d(y; w)> for output_padding 0, w (Cin, Cout, K) read as a conv
  // weight (Cout_conv = Cin, Cin_conv = Cout, K).
  for (auto [s, pd, d] : {std::tuple<int, int, int>{2, 1, 1}, {1, 1, 1}, {3, 0, 2}}) {
    Var x = rnd({2, 3, 7}, 1), w = rnd({3, 4, 4}, 2);
    Var yt = conv_transpose1d(x, w, Var(), {s, pd, 0, d});
    Var y = rnd(yt.shape(), 3);
    Var cy = conv1d(y, w, Var(), {s, pd, d});
    ASSERT_EQ(cy.shape(), x.shape()) << s << pd << d;
    double lhs = 0, rhs = 0;
    for (int64_t i = 0; i < yt.numel(); ++i)
      lhs += double(yt.data().data()[i]) * y.data().data()[i];
    for (int64_t i = 0; i < x.numel(); ++i) rhs += double(x.data().data()[i]) * cy.data().data()[i];
    EXPECT_NEAR(lhs, rhs, 1e-4 * (std::fabs(lhs) + 1)) << "s" << s << " p" << pd << " d" << d;
  }
  // PyTorch's output length: (T - 1) s - 2 p + d (K - 1) + output_padding + 1.
  Var x = rnd({1, 2, 10}, 4), w = rnd({2, 3, 4}, 5);
  EXPECT_EQ(conv_transpose1d(x, w, Var(), {2, 1, 0, 1}).dim(2), 20);
  EXPECT_EQ(conv_transpose1d(x, w, Var(), {2, 1, 1, 1}).dim(2), 21);
}

TEST(Fused, VectorQuantizeMatchesBruteForce) {
  Rng rng(1);
  Tensor cb = Tensor::randn({16, 5}, rng);
  // Code 9 duplicates code 3: ties go to the lowest index.
  for (int d = 0; d < 5; ++d) cb.data()[9 * 5 + d] = cb.data()[3 * 5 + d];
  Var z = rnd({4, 6, 5}, 2);
  for (int d = 0; d < 5; ++d) z.data().data()[d] = cb.data()[9 * 5 + d];  // row 0 == code 3 == 9
  VqResult r = vector_quantize(z, cb);
  ASSERT_EQ(r.codes.shape(), (Shape{4, 6}));
  EXPECT_EQ(r.codes.data()[0], 3);
  for (int64_t i = 0; i < 24; ++i) {
    int64_t best = 0;
    double bd = 1e300;
    for (int64_t k = 0; k < 16; ++k) {
      double dist = 0;
      for (int d = 0; d < 5; ++d) {
        const double e = double(z.data().data()[i * 5 + d]) - cb.data()[k * 5 + d];
        dist += e * e;
      }
      if (dist < bd - 1e-9) {
        bd = dist;
        best = k;
      }
    }
    EXPECT_EQ(r.codes.data()[i], best) << i;
    for (int d = 0; d < 5; ++d) EXPECT_EQ(r.z_q.data().data()[i * 5 + d], cb.data()[best * 5 + d]);
  }
}

// The gradcheck helper must reject a backward that assigns instead of accumulating, and one with
// a wrong derivative.
TEST(GradcheckSelfTest, CatchesBrokenBackward) {
  auto assigns = [](In x) {
    Tensor out = x[0].data().clone();
    return autograd::make_result(out, "assigning_identity", {x[0]},
                                 [](const Tensor& g, std::span<const Var> in) {
                                   float* gx = autograd::grad_ref(in[0]).data();
                                   for (int64_t i = 0; i < g.numel(); ++i) gx[i] = g.data()[i];
                                 });
  };
  EXPECT_FALSE(m2c::testing::gradcheck(assigns, {rnd({5}, 1)}));
  auto wrong = [](In x) {
    Tensor out = x[0].data().clone();
    for (int64_t i = 0; i < out.numel(); ++i) out.data()[i] *= out.data()[i];
    const Tensor xs = x[0].data();
    return autograd::make_result(out, "bad_square", {x[0]},
                                 [xs](const Tensor& g, std::span<const Var> in) {
                                   float* gx = autograd::grad_ref(in[0]).data();
                                   for (int64_t i = 0; i < g.numel(); ++i)
                                     gx[i] += 1.9f * xs.data()[i] * g.data()[i];  // should be 2
                                 });
  };
  EXPECT_FALSE(m2c::testing::gradcheck(wrong, {rnd({50}, 2)}));
}

}  // namespace
}  // namespace m2c::ops

namespace m2c::ops {
namespace {

TEST(Dropout, MaskStatisticsScalingAndEval) {
  Var x(Tensor::ones({100000}), true);
  Var y = dropout(x, 0.3f, uint64_t{5});
  int64_t kept = 0;
  for (float v : y.data().to_vector()) {
    if (v != 0.f) {
      EXPECT_FLOAT_EQ(v, 1.f / 0.7f);
      ++kept;
    }
  }
  EXPECT_NEAR(kept / 1e5, 0.7, 0.01);
  // Same key, same mask; another key, another mask.
  EXPECT_EQ(dropout(x, 0.3f, uint64_t{5}).data().to_vector(), y.data().to_vector());
  EXPECT_NE(dropout(x, 0.3f, uint64_t{6}).data().to_vector(), y.data().to_vector());
  // Eval mode and p = 0 are the identity (same storage).
  EXPECT_EQ(dropout(x, 0.3f, uint64_t{5}, false).data().data(), x.data().data());
  EXPECT_EQ(dropout(x, 0.f, uint64_t{5}).data().data(), x.data().data());
  Rng rng(1);
  Var a = dropout(x, 0.5f, rng), b = dropout(x, 0.5f, rng);
  EXPECT_NE(a.data().to_vector(), b.data().to_vector());  // the Rng advances
}

TEST(Pool, SteadyStateStepAllocatesNothingNew) {
  Rng rng(3);
  Var w = Var::param(Tensor::randn({64, 32}, rng)), b = Var::param(Tensor::zeros({64}));
  Var g = Var::param(Tensor::ones({64})), be = Var::param(Tensor::zeros({64}));
  const Tensor x = Tensor::randn({8, 10, 32}, rng);
  const IndexTensor t({80}, std::vector<int64_t>(80, 2));
  auto step = [&] {
    Var h = gelu(layer_norm(linear(Var(x), w, b), g, be));
    Var loss = cross_entropy(reshape(h, {80, 64}), t);
    loss.backward();
  };
  // Step 1 allocates the activations; step 2 may add blocks for buckets shared with the
  // parameter grads that now stay alive; from then on the pool is in steady state.
  step();
  step();
  tensor::reset_pool_peak();
  const tensor::PoolStats s1 = tensor::pool_stats();
  step();
  const tensor::PoolStats s2 = tensor::pool_stats();
  EXPECT_EQ(s2.n_alloc, s1.n_alloc);  // every storage of step 3 came from the free lists
  EXPECT_GT(s2.n_reuse, s1.n_reuse);
  EXPECT_GT(s2.peak_bytes_in_use, s1.bytes_in_use);  // the step's activations were counted
}

}  // namespace
}  // namespace m2c::ops
