// bf16 training steps of each model (tiny shapes) with saved activations in bf16 on and off
// (ops::SavedBf16Scope, issue 18): the same losses, gradients and, after two Adam steps, the same
// weights, bit for bit, while the copies and relu masks are really made.
#include <gtest/gtest.h>

#include <cstring>

#include "m2c/models/registry.h"
#include "m2c/ops/ops.h"
#include "m2c/optim/optim.h"
#include "m2c/train/estimate.h"

namespace m2c::train {
namespace {

struct Steps {
  std::vector<float> losses;
  std::vector<std::vector<float>> grads, weights;  // last step's gradients; weights after it
  ops::SavedBf16Stats delta;
};

Steps run_steps(const models::ModelConfig& cfg, int B, int T, bool copies) {
  const ops::PrecisionScope precision(tensor::Precision::bf16);
  const ops::SavedBf16Scope saved(copies);
  Rng rng(4);
  models::Model m = models::create_model(cfg, rng);
  m.train();
  const nn::ParamList ps = m.params();
  optim::AdamConfig ac;
  ac.lr = 1e-3;
  optim::Adam opt(nn::trainable(ps), ac);
  const RandomBatch batch = random_batch(cfg, B, T, rng);
  Steps s;
  const ops::SavedBf16Stats before = ops::saved_bf16_stats();
  for (int step = 0; step < 2; ++step) {
    const ops::Bf16WeightCache wc;  // as the trainer: weights converted once per step
    opt.zero_grad();
    autograd::Var loss = random_batch_losses(m, batch, rng).total;
    loss.backward();
    s.losses.push_back(loss.item());
    opt.step();
  }
  const ops::SavedBf16Stats after = ops::saved_bf16_stats();
  s.delta = {after.copies - before.copies, after.bytes - before.bytes, after.relu_masks - before.relu_masks};
  for (const auto& p : ps) {
    if (p.var.grad().defined()) s.grads.push_back(p.var.grad().to_vector());
    s.weights.push_back(p.var.data().to_vector());
  }
  return s;
}

void expect_identical(const char* what, const models::ModelConfig& cfg, int B, int T, bool relu) {
  if (!tensor::bf16_gemm_available()) GTEST_SKIP() << "no AVX512_BF16 on this CPU";
  const Steps off = run_steps(cfg, B, T, false), on = run_steps(cfg, B, T, true);
  EXPECT_EQ(off.delta.copies, 0) << what;
  EXPECT_GT(on.delta.copies, 0) << what;
  if (relu) {
    EXPECT_GT(on.delta.relu_masks, 0) << what;
  }
  std::printf("[saved bf16] %s: %lld copies (%.2f MB) and %lld relu masks in 2 steps\n", what,
              static_cast<long long>(on.delta.copies), on.delta.bytes / 1e6,
              static_cast<long long>(on.delta.relu_masks));
  ASSERT_EQ(off.losses.size(), on.losses.size());
  EXPECT_EQ(0, std::memcmp(off.losses.data(), on.losses.data(), 4 * off.losses.size())) << what << " losses";
  ASSERT_EQ(off.grads.size(), on.grads.size());
  ASSERT_FALSE(off.grads.empty());
  for (size_t i = 0; i < off.grads.size(); ++i)
    EXPECT_EQ(0, std::memcmp(off.grads[i].data(), on.grads[i].data(), 4 * off.grads[i].size()))
        << what << " gradient " << i;
  ASSERT_EQ(off.weights.size(), on.weights.size());
  for (size_t i = 0; i < off.weights.size(); ++i)
    EXPECT_EQ(0, std::memcmp(off.weights[i].data(), on.weights[i].data(), 4 * off.weights[i].size()))
        << what << " weight " << i;
}

TEST(SavedBf16Step, GptTinyBitIdentical) {
  models::ModelConfig c;
  c.type = "smgpt";
  c.smgpt.n_layer_base = c.smgpt.n_layer_head = 2;
  c.smgpt.n_head = 4;
  c.smgpt.n_embd = 128;
  expect_identical("smgpt", c, 4, c.smgpt.block_size, false);
}

TEST(SavedBf16Step, PoseVqvaeTinyBitIdentical) {
  models::ModelConfig c;
  c.type = "pose_vqvae";
  c.pose_vqvae.width = c.pose_vqvae.emb_width = 64;
  expect_identical("pose_vqvae", c, 4, 240, true);
}

TEST(SavedBf16Step, M2cTinyBitIdentical) {
  models::ModelConfig c;
  c.type = "m2c";
  c.m2c.width = 64;
  expect_identical("m2c", c, 8, 30, true);
}

}  // namespace
}  // namespace m2c::train
