// Learning: tiny models fit small batches with Adam, so the whole forward/backward/update path
// works end to end: a tiny GPT memorises 4 windows (CE_up + CE_down < 0.05); a tiny pose
// VQ-VAE and a tiny M2C cut their reconstruction loss by 10x.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "m2c/models/gpt.h"
#include "m2c/models/m2c_vqvae.h"
#include "m2c/models/pose_vqvae.h"
#include "m2c/optim/optim.h"

namespace m2c::models {
namespace {

template <class M>
optim::Adam make_adam(M& m, double lr) {
  optim::AdamConfig a;
  a.lr = lr;
  return optim::Adam(nn::trainable(nn::named_params(m)), a);
}

TEST(Learning, TinyGptMemorisesFourWindows) {
  GptConfig c;
  c.block_size = 8;
  c.n_embd = 64;
  c.n_head = 4;
  c.n_layer_base = c.n_layer_head = 1;
  c.vocab_up = c.vocab_down = 32;
  c.embd_pdrop = c.attn_pdrop = c.resid_pdrop = 0.f;
  Rng rng(1);
  CrossCondGpt m(c, rng);
  m.train();
  GptBatch b;
  const int B = 4, t = 8;
  std::vector<int64_t> up(B * (t + 1)), down(B * (t + 1));
  for (auto& v : up) v = static_cast<int64_t>(rng.randint(32));
  for (auto& v : down) v = static_cast<int64_t>(rng.randint(32));
  auto take = [&](const std::vector<int64_t>& s, int off) {
    std::vector<int64_t> o;
    for (int i = 0; i < B; ++i)
      for (int j = 0; j < t; ++j) o.push_back(s[i * (t + 1) + j + off]);
    return IndexTensor(Shape{B, t}, o);
  };
  b.x_up = take(up, 0);
  b.y_up = take(up, 1);
  b.x_down = take(down, 0);
  b.y_down = take(down, 1);
  b.music = Tensor::randn(Shape{B, t, 438}, rng);
  optim::Adam opt = make_adam(m, 3e-3);
  double first = 0, ce = 0;
  for (int step = 0; step < 300; ++step) {
    opt.zero_grad();
    GptOutput o = m.forward(b, rng);
    o.losses.total.backward();
    opt.step();
    ce = o.losses.term("ce_up") + o.losses.term("ce_down");
    if (step == 0) first = ce;
    if (ce < 0.02) break;
  }
  std::printf("[gpt] CE %.4f -> %.4f\n", first, ce);
  EXPECT_LT(ce, 0.05);
  // greedy decoding of the memorised windows reproduces the targets
  m.eval();
  GptBatch s = b;
  s.y_up = s.y_down = IndexTensor();
  const StepLogits l = m.step_logits(s, rng);
  const IndexTensor nu = sample_next(l.up, 0.f, rng);
  for (int i = 0; i < B; ++i) EXPECT_EQ(nu.data()[i], b.y_up.data()[i * t + t - 1]);
}

TEST(Learning, TinyPoseVqvaeCutsReconstructionTenfold) {
  PoseVqvaeConfig c;
  c.width = c.emb_width = 32;
  c.l_bins = 32;
  c.depth = 2;
  c.down_t = 2;
  Rng rng(2);
  PoseVqvae m(c, rng);
  m.train();
  // two smooth random motions (B, 32, 72), root dims zero (stage 1)
  Tensor x = Tensor::zeros(Shape{2, 32, 72});
  for (int b = 0; b < 2; ++b)
    for (int j = 3; j < 72; ++j) {
      const double f = 0.05 + 0.3 * rng.uniform(), ph = 6.28 * rng.uniform(), a = 0.2 + 0.3 * rng.uniform();
      for (int t = 0; t < 32; ++t) x.data()[(b * 32 + t) * 72 + j] = static_cast<float>(a * std::sin(f * t + ph));
    }
  optim::Adam opt = make_adam(m, 2e-3);
  double first = 0, rec = 0;
  for (int step = 0; step < 1200; ++step) {
    opt.zero_grad();
    PoseVqvaeOutput o = m.forward(PoseBatch{x}, rng);
    o.losses.total.backward();
    opt.step();
    rec = 0.5 * (o.losses.term("up.recons") + o.losses.term("down.recons"));
    if (step == 0) first = rec;
    if (rec < first / 12) break;
  }
  std::printf("[pose_vqvae] L1 recons %.4f -> %.4f\n", first, rec);
  EXPECT_LT(rec, first / 10);
}

TEST(Learning, TinyM2cCutsReconstructionTenfold) {
  M2cConfig c;
  c.width = 64;
  c.window = 8;
  Rng rng(3);
  M2cVqvae m(c, rng);
  m.train();
  // smooth "music": a few slow sinusoids per dimension, raw scale varies by dimension
  Tensor x = Tensor::zeros(Shape{2, 8, 438});
  for (int b = 0; b < 2; ++b)
    for (int f = 0; f < 438; ++f) {
      const double fr = 0.2 + 0.6 * rng.uniform(), ph = 6.28 * rng.uniform(), sc = 1.0 + 50.0 * (f % 7 == 0);
      for (int t = 0; t < 8; ++t) x.data()[(b * 8 + t) * 438 + f] = static_cast<float>(sc * std::sin(fr * t + ph));
    }
  m.set_norm_stats(compute_norm_stats({x.select0(0).clone(), x.select0(1).clone()}));
  optim::Adam opt = make_adam(m, 1e-3);
  double first = 0, rec = 0;
  for (int step = 0; step < 600; ++step) {
    opt.zero_grad();
    M2cOutput o = m.forward(x);
    o.losses.total.backward();
    opt.step();
    rec = o.losses.term("recons");
    if (step == 0) first = rec;
    if (rec < first / 12) break;
  }
  std::printf("[m2c] L1 recons %.4f -> %.4f\n", first, rec);
  EXPECT_LT(rec, first / 10);
}

}  // namespace
}  // namespace m2c::models
