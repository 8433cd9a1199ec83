// PyTorch's default initialisations (distribution equality against the moments of torch's own
// init in tests/data/nn/init_stats.safetensors), Dropout behaviour, Module/ForwardCtx, and the
// visitor-driven helpers (zero_grad, param_count).
#include <gtest/gtest.h>

#include <cmath>

#include "golden_util.h"
#include "m2c/nn/layers.h"
#include "m2c/nn/transformer.h"
#include "m2c/ops/ops.h"

namespace m2c::nn {
namespace {

struct Moments {
  double absmax = 0, mean = 0, std = 0;
  int64_t n = 0;
};

Moments moments(const Var& v) {
  Moments m;
  const auto x = v.data().to_vector();
  m.n = static_cast<int64_t>(x.size());
  double s = 0, s2 = 0;
  for (float f : x) {
    s += f;
    m.absmax = std::max(m.absmax, double(std::fabs(f)));
  }
  m.mean = s / m.n;
  for (float f : x) s2 += (f - m.mean) * (f - m.mean);
  m.std = std::sqrt(s2 / m.n);
  return m;
}

double torch_stat(const std::string& key) {
  return golden::nd(golden::file("init_stats.safetensors"), key).to_f64()[0];
}

// Compares our init of one parameter with torch's: std and mean within ~8 standard errors of
// the difference of two sample estimates (a wrong fan_in changes the std by >= 20%), and for
// big uniforms the max |w| within 1% of torch's (both ~ the bound).
void expect_same_distribution(const std::string& key, const Var& v, bool uniform) {
  const Moments m = moments(v);
  const double t_std = torch_stat(key + ".std"), t_mean = torch_stat(key + ".mean");
  const double t_absmax = torch_stat(key + ".absmax");
  EXPECT_EQ(m.n, int64_t(golden::nd(golden::file("init_stats.safetensors"), key + ".numel").to_i64()[0])) << key;
  if (t_std == 0) {  // constant init (LayerNorm)
    EXPECT_EQ(m.std, 0.0) << key;
    EXPECT_EQ(m.mean, t_mean) << key;
    return;
  }
  const double se_std = 4.0 * t_std / std::sqrt(2.0 * m.n) * 2.0;
  EXPECT_NEAR(m.std, t_std, se_std) << key;
  EXPECT_NEAR(m.mean, t_mean, 4.0 * 2.0 * t_std / std::sqrt(double(m.n))) << key;
  // The max of n uniforms sits ~bound/n below the bound: comparable only for large n.
  if (uniform && m.n >= 2000) {
    EXPECT_NEAR(m.absmax, t_absmax, 0.01 * t_absmax) << key;
  }
}

TEST(Init, MatchesPyTorchDefaults) {
  Rng rng(7);
  Linear lin(300, 200, rng);
  expect_same_distribution("linear.weight", lin.weight, true);
  expect_same_distribution("linear.bias", lin.bias, true);
  EXPECT_LE(moments(lin.weight).absmax, default_bound(300));
  EXPECT_LE(moments(lin.bias).absmax, default_bound(300));
  Conv1d conv({40, 60, 5, 1, 0, 1, true}, rng);
  expect_same_distribution("conv1d.weight", conv.weight, true);
  expect_same_distribution("conv1d.bias", conv.bias, true);
  EXPECT_LE(moments(conv.weight).absmax, default_bound(40 * 5));
  ConvTranspose1d convt({40, 60, 4, 1, 0, 0, 1, true}, rng);
  expect_same_distribution("convt.weight", convt.weight, true);
  expect_same_distribution("convt.bias", convt.bias, true);
  EXPECT_LE(moments(convt.weight).absmax, default_bound(60 * 4));  // torch's fan_in quirk
  EXPECT_LE(moments(convt.bias).absmax, default_bound(60 * 4));
  EXPECT_NEAR(moments(convt.weight).absmax, default_bound(60 * 4), 0.01 * default_bound(60 * 4));
  Embedding emb({500, 64}, rng);
  expect_same_distribution("embedding.weight", emb.weight, false);
  LayerNorm ln(64);
  expect_same_distribution("layernorm.weight", ln.weight, false);
  expect_same_distribution("layernorm.bias", ln.bias, false);
}

TEST(Init, DeterministicPerSeed) {
  Rng a(3), b(3), c(4);
  Linear la(8, 8, a), lb(8, 8, b), lc(8, 8, c);
  EXPECT_EQ(la.weight.data().to_vector(), lb.weight.data().to_vector());
  EXPECT_NE(la.weight.data().to_vector(), lc.weight.data().to_vector());
}

TEST(DropoutLayer, EvalAndZeroAreIdentity) {
  Rng rng(1);
  const Var x(Tensor::randn({4, 50}, rng), true);
  Dropout d(0.3f);
  EXPECT_TRUE(d.forward(x, ForwardCtx{false, nullptr}).same(x));
  EXPECT_TRUE(Dropout(0.f).forward(x, ForwardCtx{true, &rng}).same(x));
  EXPECT_THROW(d.forward(x, ForwardCtx{true, nullptr}), Error);
  EXPECT_THROW(Dropout(1.f), Error);
}

TEST(DropoutLayer, TrainingDropsAndScales) {
  Rng rng(1), r1(99), r2(99);
  const Tensor xt = Tensor::randn({100, 100}, rng);
  const Var x(xt, true);
  Dropout d(0.3f);
  Var y = d.forward(x, ForwardCtx{true, &r1});
  const auto yv = y.data().to_vector(), xv = xt.to_vector();
  int64_t zeros = 0;
  for (size_t i = 0; i < yv.size(); ++i) {
    if (yv[i] == 0.f) {
      ++zeros;
    } else {
      EXPECT_NEAR(yv[i], xv[i] / 0.7f, 1e-6f * std::fabs(xv[i]) + 1e-7f);
    }
  }
  // 10,000 Bernoulli(0.3) draws: 3000 +- 4 sigma (sigma ~ 46).
  EXPECT_NEAR(double(zeros), 3000.0, 4 * 46.0);
  // Same rng state -> same mask; the gradient is the same mask and scale.
  EXPECT_EQ(d.forward(x, ForwardCtx{true, &r2}).data().to_vector(), yv);
  y.backward(Tensor::ones({100, 100}));
  const auto g = x.grad().to_vector();
  for (size_t i = 0; i < g.size(); ++i) EXPECT_FLOAT_EQ(g[i], yv[i] == 0.f ? 0.f : 1.f / 0.7f);
}

TEST(ModuleAndVisitor, TrainEvalFlagAndHelpers) {
  struct Net : Module {
    Linear a, b;
    void visit_params(const ParamVisitor& v, std::string_view prefix) {
      a.visit_params(v, join_name(prefix, "a"));
      b.visit_params(v, join_name(prefix, "b"));
    }
  };
  Rng rng(2);
  Net n;
  n.a = Linear(3, 4, rng);
  n.b = Linear(4, 2, rng, false);
  EXPECT_TRUE(n.training());
  n.eval();
  EXPECT_FALSE(n.ctx(rng).training);
  n.train();
  EXPECT_TRUE(n.ctx(rng).training);
  EXPECT_EQ(n.ctx(rng).rng, &rng);
  EXPECT_EQ(param_count(n), 3 * 4 + 4 + 4 * 2);
  const ParamList ps = named_params(n);
  ASSERT_EQ(ps.size(), 3u);
  EXPECT_EQ(ps[0].name, "a.weight");
  EXPECT_EQ(ps[2].name, "b.weight");
  // zero_grad through the one visitor.
  Var x(Tensor::randn({5, 3}, rng));
  ops::sum(n.b.forward(n.a.forward(x))).backward();
  ASSERT_TRUE(n.a.weight.grad().defined());
  zero_grad(n);
  for (const auto& p : ps)
    for (float g : p.var.grad().to_vector()) EXPECT_EQ(g, 0.f);
  // A buffer (requires_grad false) is visited but not trainable.
  n.b.weight.set_requires_grad(false);
  EXPECT_EQ(trainable(named_params(n)).size(), 2u);
  EXPECT_EQ(param_count(named_params(n), false), 3 * 4 + 4 + 4 * 2);
  // Duplicate names are an error.
  struct Dup {
    Linear a;
    void visit_params(const ParamVisitor& v, std::string_view) { a.visit_params(v, "x"); a.visit_params(v, "x"); }
  } dup{Linear(2, 2, rng)};
  EXPECT_THROW(named_params(dup), Error);
}

TEST(LayerErrors, ShapeMismatchNamesTheLayer) {
  Rng rng(1);
  Linear l(5, 4, rng);
  try {
    l.forward(Var(Tensor::zeros({2, 6})));
    ADD_FAILURE();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("Linear: input (2, 6)"), std::string::npos) << e.what();
  }
  Conv1d c({3, 4, 3, 1, 0, 1, true}, rng);
  EXPECT_THROW(c.forward(Var(Tensor::zeros({2, 4, 9}))), Error);
  TransformerBlockConfig bc;
  bc.n_embd = 10;
  bc.n_head = 3;
  EXPECT_THROW(TransformerBlock(bc, rng), Error);
}

}  // namespace
}  // namespace m2c::nn
