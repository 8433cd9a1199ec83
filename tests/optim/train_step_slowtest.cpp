// A GPT-block-stack training step on the layers (the shape of the `train-step` bench, "tiny":
// 4 blocks, C 128, 4 heads, batch 16, 87 tokens, dropout 0.1, Adam): overfitting one fixed batch
// must drive the loss down, and the median step time and pool peak are printed (informative;
// the real comparison with PyTorch is bench/ `m2c_bench train-step`).
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>

#include "m2c/nn/transformer.h"
#include "m2c/ops/ops.h"
#include "m2c/optim/optim.h"

namespace m2c::optim {
namespace {

struct Stack : nn::Module {
  std::vector<nn::TransformerBlock> blocks;
  nn::LayerNorm ln_f;
  nn::Linear head;
  void visit_params(const nn::ParamVisitor& v, std::string_view p) {
    for (size_t i = 0; i < blocks.size(); ++i) blocks[i].visit_params(v, nn::index_name(p, "blocks", i));
    ln_f.visit_params(v, nn::join_name(p, "ln_f"));
    head.visit_params(v, nn::join_name(p, "head"));
  }
};

TEST(TrainStep, TinyGptStackLearnsAndIsTimed) {
  constexpr int kC = 128, kB = 16, kT = 87, kV = 64;
  Rng rng(1);
  Stack s;
  nn::TransformerBlockConfig cfg;
  cfg.n_embd = kC;
  cfg.n_head = 4;
  for (int i = 0; i < 4; ++i) s.blocks.emplace_back(cfg, rng);
  s.ln_f = nn::LayerNorm(kC);
  s.head = nn::Linear(kC, kV, rng, false);
  const nn::ParamList ps = nn::named_params(s);
  AdamConfig ac;
  ac.kind = "adamw";
  ac.lr = 1e-3;
  ac.beta1 = 0.5;
  Adam opt(ps, ac);
  const Tensor mask = ops::block_causal_mask(29, 3);
  const nn::Var x(Tensor::randn({kB, kT, kC}, rng));
  std::vector<int64_t> tv(kB * kT);
  for (auto& t : tv) t = int64_t(rng.randint(kV));
  const tensor::IndexTensor target({kB * kT}, tv);
  Rng drop(2);
  std::vector<double> ms;
  float first = 0, last = 0;
  for (int step = 0; step < 12; ++step) {
    const auto t0 = std::chrono::steady_clock::now();
    tensor::reset_pool_peak();
    opt.zero_grad();
    nn::Var h = x;
    for (const auto& b : s.blocks) h = b.forward(h, mask, s.ctx(drop));
    const nn::Var logits = s.head.forward(s.ln_f.forward(h));
    const nn::Var loss = ops::cross_entropy(ops::reshape(logits, {kB * kT, kV}), target);
    loss.backward();
    clip_grad_norm(ps, 1.0);
    opt.step();
    ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    if (step == 0) first = loss.item();
    last = loss.item();
  }
  std::sort(ms.begin(), ms.end());
  std::printf("[train-step tiny-like] params %lld, median %.1f ms/step, pool peak %.1f MB, loss %.3f -> %.3f\n",
              static_cast<long long>(nn::param_count(ps)), ms[ms.size() / 2],
              tensor::pool_stats().peak_bytes_in_use / 1e6, first, last);
  EXPECT_LT(last, first - 0.1f);
}

}  // namespace
}  // namespace m2c::optim
