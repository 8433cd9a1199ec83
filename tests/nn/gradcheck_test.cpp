// Every layer passes the shared gradcheck (tests/common/gradcheck.h, STYLE C6) with respect to
// its input and all its parameters, with the default tolerances.
#include <gtest/gtest.h>

#include "common/gradcheck.h"
#include "m2c/nn/layers.h"
#include "m2c/nn/transformer.h"
#include "m2c/ops/ops.h"

namespace m2c::nn {
namespace {

using m2c::testing::GradcheckOptions;
using m2c::testing::gradcheck;

// inputs = {x (if any), every parameter of the layer}.
template <class L>
std::vector<Var> inputs_of(L& layer, const Var& x) {
  std::vector<Var> in;
  if (x.defined()) in.push_back(x);
  for (const auto& p : named_params(layer)) in.push_back(p.var);
  return in;
}

GradcheckOptions opts(const char* op) {
  GradcheckOptions o;
  o.op = op;
  return o;
}

TEST(LayerGradcheck, Linear) {
  Rng rng(11);
  Linear l(5, 3, rng);
  Var x(Tensor::randn({2, 4, 5}, rng), true);
  EXPECT_TRUE(gradcheck([&](std::span<const Var> in) { return l.forward(in[0]); }, inputs_of(l, x),
                        opts("Linear")));
}

TEST(LayerGradcheck, Embedding) {
  Rng rng(11);
  Embedding e({7, 3}, rng);
  const IndexTensor idx({2, 3}, std::vector<int64_t>{1, 6, 1, 0, 3, 1});
  EXPECT_TRUE(gradcheck([&](std::span<const Var>) { return e.forward(idx); }, inputs_of(e, Var()),
                        opts("Embedding")));
}

TEST(LayerGradcheck, LayerNorm) {
  Rng rng(11);
  LayerNorm ln(6);
  init_normal_(ln.weight, 1.f, 0.3f, rng);
  init_normal_(ln.bias, 0.f, 0.3f, rng);
  Var x(Tensor::randn({3, 6}, rng, 0.5f, 2.f), true);
  EXPECT_TRUE(gradcheck([&](std::span<const Var> in) { return ln.forward(in[0]); },
                        inputs_of(ln, x), opts("LayerNorm")));
}

TEST(LayerGradcheck, Conv1d) {
  Rng rng(11);
  Conv1d c({3, 4, 3, 2, 2, 2, true}, rng);
  Var x(Tensor::randn({2, 3, 9}, rng), true);
  EXPECT_TRUE(gradcheck([&](std::span<const Var> in) { return c.forward(in[0]); }, inputs_of(c, x),
                        opts("Conv1d")));
}

TEST(LayerGradcheck, ConvTranspose1d) {
  Rng rng(11);
  ConvTranspose1d c({3, 2, 4, 2, 1, 1, 1, true}, rng);
  Var x(Tensor::randn({2, 3, 5}, rng), true);
  EXPECT_TRUE(gradcheck([&](std::span<const Var> in) { return c.forward(in[0]); }, inputs_of(c, x),
                        opts("ConvTranspose1d")));
}

TEST(LayerGradcheck, DropoutInTrainingWithAFixedKey) {
  // The mask is a function of the rng state: reseeding per call makes f deterministic.
  Rng rng(11);
  Dropout d(0.25f);
  Var x(Tensor::randn({4, 8}, rng), true);
  EXPECT_TRUE(gradcheck(
      [&](std::span<const Var> in) {
        Rng r(5);
        return d.forward(in[0], ForwardCtx{true, &r});
      },
      {x}, opts("Dropout")));
}

TEST(LayerGradcheck, TransformerBlockWithTiledMaskAndDropout) {
  Rng rng(11);
  TransformerBlockConfig cfg;
  cfg.n_embd = 8;
  cfg.n_head = 2;
  cfg.attn_pdrop = 0.1f;
  cfg.resid_pdrop = 0.1f;
  TransformerBlock b(cfg, rng);
  init_normal_(b.ln1.weight, 1.f, 0.2f, rng);
  init_normal_(b.ln2.bias, 0.f, 0.2f, rng);
  const Tensor mask = ops::block_causal_mask(3, 3);
  Var x(Tensor::randn({2, 9, 8}, rng), true);
  // ~1000 checked entries x 2 evaluations per trial: one trial per mode keeps this ~1 s.
  GradcheckOptions block_opts = opts("TransformerBlock");
  block_opts.trials = 1;
  for (bool training : {false, true}) {
    SCOPED_TRACE(training);
    EXPECT_TRUE(gradcheck(
        [&](std::span<const Var> in) {
          Rng r(17);  // same dropout masks at every evaluation
          return b.forward(in[0], mask, ForwardCtx{training, &r});
        },
        inputs_of(b, x), block_opts));
  }
}

}  // namespace
}  // namespace m2c::nn
