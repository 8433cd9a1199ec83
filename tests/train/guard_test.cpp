// Reliability guards of the trainer (issue 7): a non-finite loss or gradient stops training with
// an error naming the step and the first non-finite tensor and writes nothing over the last good
// checkpoint; an absurd config (huge width, batch, sequence) is refused by the resource check
// before anything is allocated, with the estimated memory in the message.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>

#include "common/test_util.h"
#include "m2c/io/file.h"
#include "m2c/nn/layers.h"
#include "m2c/ops/ops.h"
#include "m2c/optim/checkpoint.h"
#include "m2c/train/loop.h"
#include "m2c/train/run.h"

namespace m2c::train {
namespace {

using tensor::Tensor;

// y = x W^T regression with a 2-layer MLP; at step `poison_step` the loss (kind "loss") or only
// the gradient of l2.weight (kind "grad": + sum(sqrt(0 * l2.weight)), value 0, gradient NaN)
// becomes non-finite.
class PoisonTask : public Task {
 public:
  PoisonTask(std::string kind, int64_t poison_step) : kind_(std::move(kind)), poison_step_(poison_step) {
    Rng rng(11);
    l1_ = nn::Linear(4, 8, rng);
    l2_ = nn::Linear(8, 2, rng);
    Rng data_rng(5);
    x_ = Tensor::randn({16, 4}, data_rng, 0.f, 1.f);
    y_ = Tensor::randn({16, 2}, data_rng, 0.f, 1.f);
  }
  std::string type() const override { return "poison"; }
  nn::ParamList params() override {
    nn::ParamList p;
    l1_.visit_params([&](const std::string& n, autograd::Var& v) { p.push_back({n, v}); }, "l1");
    l2_.visit_params([&](const std::string& n, autograd::Var& v) { p.push_back({n, v}); }, "l2");
    return p;
  }
  int64_t train_size() const override { return 16; }
  int64_t val_size() const override { return 0; }
  StepOutput train_step(std::span<const int64_t> idx, const StepInfo& info, Rng&) override {
    const int64_t b = static_cast<int64_t>(idx.size());
    Tensor xb = Tensor::zeros({b, 4}), yb = Tensor::zeros({b, 2});
    for (int64_t i = 0; i < b; ++i) {
      std::memcpy(xb.data() + i * 4, x_.data() + idx[i] * 4, 16);
      std::memcpy(yb.data() + i * 2, y_.data() + idx[i] * 2, 8);
    }
    autograd::Var loss = ops::mse_loss(l2_.forward(ops::relu(l1_.forward(autograd::Var(xb)))), autograd::Var(yb));
    if (info.step == poison_step_) {
      if (kind_ == "loss") {
        loss = ops::add_scalar(loss, std::numeric_limits<float>::quiet_NaN());
      } else {
        autograd::Var w;
        for (auto& p : params())
          if (p.name == "l2.weight") w = p.var;
        loss = ops::add(loss, ops::sum(ops::sqrt(ops::mul_scalar(w, 0.f))));
      }
    }
    return {loss, {}};
  }
  LossTerms val_step(std::span<const int64_t>, Rng&) override { return {{"loss", 0.0}}; }

 private:
  std::string kind_;
  int64_t poison_step_;
  nn::Linear l1_, l2_;
  Tensor x_, y_;
};

LoopConfig poison_config() {
  LoopConfig c;
  c.epochs = 4;
  c.batch_size = 4;  // 16 items -> 4 steps per epoch
  c.sampler = "sequential";
  c.optim.lr = 1e-2;
  c.keep_every = 0;
  c.val_every = 0;
  return c;
}

void expect_guard(const std::string& kind, const std::string& tensor_name) {
  const std::string dir = testing::scratch_dir("guard_" + kind);
  const LoopConfig c = poison_config();
  const io::Json cfg = {{"type", "poison"}, {"train", io::to_json(c)}};
  // Epoch 1 (steps 0-3) is good and checkpointed; step 6 (epoch 2) is poisoned.
  PoisonTask t(kind, 6);
  std::vector<uint8_t> ck_before;
  try {
    run_loop(t, c, cfg, dir, false);
    FAIL() << kind << ": expected an error";
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("non-finite"), std::string::npos) << msg;
    EXPECT_NE(msg.find("at step 6 "), std::string::npos) << msg;
    EXPECT_NE(msg.find("first non-finite tensor '" + tensor_name + "'"), std::string::npos) << msg;
  }
  // The checkpoint on disk is the good one of epoch 1 (step 4), intact and loadable.
  const std::string ck = checkpoint_path(dir);
  ASSERT_TRUE(io::file_exists(ck));
  PoisonTask fresh(kind, -1);
  optim::Adam opt(fresh.trainable_params(), c.optim);
  optim::TrainState ts;
  optim::load_checkpoint(ck, fresh.params(), &opt, &ts);
  EXPECT_EQ(ts.step, 4);
  EXPECT_EQ(ts.epoch, 1);
  for (auto& p : fresh.params()) {
    const auto v = p.var.data().to_vector();
    for (float x : v) ASSERT_TRUE(std::isfinite(x)) << p.name;
  }
  // The weights of the stopped task were never stepped with the poisoned gradient.
  for (auto& p : t.params())
    for (float x : p.var.data().to_vector()) ASSERT_TRUE(std::isfinite(x)) << kind << " " << p.name;
}

TEST(Guard, NonFiniteLossStopsNamingStepAndTensor) { expect_guard("loss", "loss"); }
TEST(Guard, NonFiniteGradientStopsNamingStepAndTensor) { expect_guard("grad", "grad of l2.weight"); }

// Each absurd dimension alone is refused before allocation, with the estimate in the message.
TEST(Guard, AbsurdConfigsAreRefusedWithTheEstimate) {
  struct Case {
    io::Json model, data, train;
  };
  const io::Json base_train = {{"epochs", 1}, {"batch_size", 4}};
  const std::vector<std::pair<std::string, io::Json>> cases = {
      {"pose width", {{"model", {{"type", "pose_vqvae"}, {"width", 1 << 20}}}, {"train", base_train}}},
      {"pose batch", {{"model", {{"type", "pose_vqvae"}}}, {"train", {{"epochs", 1}, {"batch_size", 1 << 30}}}}},
      {"pose sequence",
       {{"model", {{"type", "pose_vqvae"}}}, {"data", {{"windows", {{"window", 1 << 30}}}}}, {"train", base_train}}},
      {"gpt width", {{"model", {{"type", "smgpt"}, {"n_embd", 1 << 16}}}, {"train", base_train}}},
      {"gpt sequence", {{"model", {{"type", "smgpt"}, {"block_size", 1 << 20}}}, {"train", base_train}}},
      {"m2c width", {{"model", {{"type", "m2c"}, {"width", 1 << 22}}}, {"train", base_train}}},
  };
  for (const auto& [what, j] : cases) {
    RunConfig c;
    try {
      c = run_config_from_json(j);
    } catch (const Error& e) {
      ADD_FAILURE() << what << ": config rejected by the parser, not the resource check: " << e.what();
      continue;
    }
    const double t0 = std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
    const std::string dir = testing::scratch_dir("guard_absurd");
    try {
      train_run(c, dir + "/run", false);
      ADD_FAILURE() << what << ": expected a refusal";
    } catch (const Error& e) {
      const std::string msg = e.what();
      EXPECT_NE(msg.find("config needs an estimated "), std::string::npos) << what << ": " << msg;
      EXPECT_NE(msg.find(" GB"), std::string::npos) << what << ": " << msg;
      EXPECT_NE(msg.find("above the limit"), std::string::npos) << what << ": " << msg;
    }
    const double dt =
        std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count() - t0;
    EXPECT_LT(dt, 5.0) << what << ": the refusal must come before allocating or loading data";
    EXPECT_FALSE(io::file_exists(dir + "/run/config.json")) << what << ": nothing is written for a refused run";
  }
  // The limit is the knob: a micro model under a 1 kB limit is refused, naming the estimate.
  RunConfig small = run_config_from_json(
      {{"model", {{"type", "pose_vqvae"}, {"width", 16}, {"emb_width", 16}, {"l_bins", 32}, {"depth", 1}}},
       {"train", {{"epochs", 1}, {"batch_size", 4}, {"max_memory_gb", 1e-6}}}});
  const ResourceEstimate e = estimate_resources(small);
  EXPECT_GT(e.bytes_total(), 1e3);
  EXPECT_THROW(check_resources(small), Error);
  small.train.max_memory_gb = 100;
  EXPECT_NO_THROW(check_resources(small));
}

}  // namespace
}  // namespace m2c::train
