// The generic training loop on a toy task (a 2-layer MLP with dropout regressing a fixed random
// linear map, plus an extra "EMA" state): learning, metrics lines, checkpoint files, samplers,
// schedules, the bit-identical resume (stop after N steps, resume, compare after N + 5 with
// an uninterrupted run), kept snapshots restored on resume, temp files of killed writers removed,
// and the resume of a finished run.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "common/test_util.h"
#include "m2c/io/file.h"
#include "m2c/nn/layers.h"
#include "m2c/nn/state_dict.h"
#include "m2c/ops/ops.h"
#include "m2c/optim/checkpoint.h"
#include "m2c/train/loop.h"

namespace m2c::train {
namespace {

using tensor::Tensor;

class ToyTask : public Task {
 public:
  explicit ToyTask(int64_t seed) {
    Rng rng(static_cast<uint64_t>(seed));
    l1_ = nn::Linear(4, 16, rng);
    l2_ = nn::Linear(16, 2, rng);
    Rng data_rng(777);  // the data do not depend on the init seed
    x_ = Tensor::randn({40, 4}, data_rng, 0.f, 1.f);
    Tensor w = Tensor::randn({2, 4}, data_rng, 0.f, 1.f);
    y_ = Tensor::zeros({40, 2});
    for (int i = 0; i < 40; ++i)
      for (int o = 0; o < 2; ++o) {
        float s = 0;
        for (int k = 0; k < 4; ++k) s += x_.data()[i * 4 + k] * w.data()[o * 4 + k];
        y_.data()[i * 2 + o] = s;
      }
  }
  std::string type() const override { return "toy"; }
  nn::ParamList params() override {
    nn::ParamList p;
    l1_.visit_params([&](const std::string& n, autograd::Var& v) { p.push_back({n, v}); }, "l1");
    l2_.visit_params([&](const std::string& n, autograd::Var& v) { p.push_back({n, v}); }, "l2");
    return p;
  }
  int64_t train_size() const override { return 32; }
  int64_t val_size() const override { return 8; }
  std::pair<autograd::Var, autograd::Var> batch(std::span<const int64_t> idx, int64_t offset) {
    const int64_t b = static_cast<int64_t>(idx.size());
    Tensor xb = Tensor::zeros({b, 4}), yb = Tensor::zeros({b, 2});
    for (int64_t i = 0; i < b; ++i) {
      std::memcpy(xb.data() + i * 4, x_.data() + (idx[i] + offset) * 4, 16);
      std::memcpy(yb.data() + i * 2, y_.data() + (idx[i] + offset) * 2, 8);
    }
    return {autograd::Var(xb), autograd::Var(yb)};
  }
  StepOutput train_step(std::span<const int64_t> idx, const StepInfo& info, Rng& rng) override {
    auto [x, y] = batch(idx, 0);
    auto h = ops::dropout(ops::relu(l1_.forward(x)), 0.1f, rng, true);
    auto loss = ops::mse_loss(l2_.forward(h), y);
    ema_ = 0.9 * ema_ + 0.1 * loss.item();
    steps_seen_.push_back(info.step);
    return {loss, {{"ema", ema_}}};
  }
  LossTerms val_step(std::span<const int64_t> idx, Rng&) override {
    autograd::NoGradGuard g;
    auto [x, y] = batch(idx, 32);
    return {{"loss", ops::mse_loss(l2_.forward(ops::relu(l1_.forward(x))), y).item()}};
  }
  std::map<std::string, io::NdArray> save_state() override {
    return {{"toy.ema", io::make_f64({1}, &ema_)}};
  }
  void load_state(const std::map<std::string, io::NdArray>& extra) override {
    ema_ = extra.at("toy.ema").to_f64().at(0);
  }
  std::vector<int64_t> steps_seen_;
  double ema_ = 0;

 private:
  nn::Linear l1_, l2_;
  Tensor x_, y_;
};

LoopConfig toy_config() {
  LoopConfig c;
  c.epochs = 6;
  c.batch_size = 5;  // 32 items -> 7 batches, the last one partial
  c.sampler = "replacement";
  c.optim.lr = 1e-2;
  c.optim.beta1 = 0.5;
  c.schedule.kind = "multistep";
  c.schedule.milestones = {4};
  c.keep_every = 2;
  return c;
}

std::vector<std::string> read_lines(const std::string& path) {
  std::istringstream in(io::read_text_file(path));
  std::vector<std::string> out;
  std::string l;
  while (std::getline(in, l))
    if (!l.empty()) out.push_back(l);
  return out;
}

std::map<std::string, std::vector<float>> weights(ToyTask& t) {
  std::map<std::string, std::vector<float>> w;
  for (auto& p : t.params()) w[p.name] = p.var.data().to_vector();
  return w;
}

TEST(Loop, EpochOrderIsAPureFunctionOfSeedAndEpoch) {
  auto a = epoch_order(50, "shuffle", 7, 3), b = epoch_order(50, "shuffle", 7, 3);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, epoch_order(50, "shuffle", 7, 4));
  std::vector<int64_t> s = a;
  std::sort(s.begin(), s.end());
  for (int i = 0; i < 50; ++i) EXPECT_EQ(s[i], i);  // a permutation
  auto r = epoch_order(50, "replacement", 7, 3);
  std::sort(r.begin(), r.end());
  EXPECT_NE(std::unique(r.begin(), r.end()), r.end());  // with replacement: repeats (50 of 50)
  EXPECT_EQ(epoch_order(3, "sequential", 1, 9), (std::vector<int64_t>{0, 1, 2}));
  EXPECT_THROW(epoch_order(3, "bogus", 1, 0), Error);
  EXPECT_EQ(batches_per_epoch(32, 5, false), 7);
  EXPECT_EQ(batches_per_epoch(32, 5, true), 6);
}

TEST(Loop, LrFollowsTheEpochSchedule) {
  LoopConfig c = toy_config();
  c.optim.lr = 3e-4;
  c.schedule.milestones = {250, 400};
  EXPECT_DOUBLE_EQ(lr_at(c, 0, 0), 3e-4);
  EXPECT_DOUBLE_EQ(lr_at(c, 249, 99999), 3e-4);
  EXPECT_NEAR(lr_at(c, 250, 0), 3e-5, 1e-18);
  EXPECT_NEAR(lr_at(c, 400, 0), 3e-6, 1e-19);
  c.schedule_unit = "step";
  EXPECT_NEAR(lr_at(c, 0, 250), 3e-5, 1e-18);
}

TEST(Loop, LearnsWritesMetricsAndCheckpoints) {
  const std::string dir = testing::scratch_dir("loop_learn");
  ToyTask task(1);
  LoopConfig c = toy_config();
  c.epochs = 30;
  c.keep_every = 10;
  c.schedule.milestones = {25};
  const io::Json cfg = {{"type", "toy"}, {"train", io::to_json(c)}};
  LoopResult r = run_loop(task, c, cfg, dir, false);
  EXPECT_EQ(r.steps, 30 * 7);
  EXPECT_FALSE(r.stopped_early);
  ASSERT_GE(r.last_val_loss, 0);
  // metrics: one line per step + one val line per epoch, with the documented keys.
  auto lines = read_lines(metrics_path(dir));
  ASSERT_EQ(lines.size(), 30u * 7 + 30);
  io::Json first = io::Json::parse(lines[0]);
  for (const char* k : {"step", "epoch", "loss", "ema", "lr", "grad_norm", "items_per_s"})
    EXPECT_TRUE(first.contains(k)) << k << " in " << lines[0];
  EXPECT_EQ(first["step"], 1);
  EXPECT_EQ(first["epoch"], 1);
  io::Json val = io::Json::parse(lines[7]);
  EXPECT_EQ(val["split"], "val");
  EXPECT_TRUE(val.contains("val_loss"));
  const double loss0 = first["loss"].get<double>();
  EXPECT_LT(r.last_val_loss, 0.1 * loss0) << "the MLP should fit a linear map";
  // Checkpoints: latest + epochs 1, 10, 20, 30.
  EXPECT_TRUE(io::file_exists(checkpoint_path(dir)));
  for (int e : {1, 10, 20, 30}) EXPECT_TRUE(io::file_exists(epoch_checkpoint_path(dir, e))) << e;
  EXPECT_FALSE(io::file_exists(epoch_checkpoint_path(dir, 2)));
  // The stored checkpoint restores the trained weights into a fresh task.
  ToyTask fresh(99);
  optim::TrainState ts;
  io::Json stored = optim::load_checkpoint(checkpoint_path(dir), fresh.params(), nullptr, &ts);
  EXPECT_EQ(stored["type"], "toy");
  EXPECT_EQ(ts.step, 30 * 7);
  EXPECT_EQ(ts.epoch, 30);
  EXPECT_EQ(weights(fresh), weights(task));
}

// Resume bit-identity, stopping mid-epoch (step 10 = epoch 2, batch 3) and at an epoch boundary.
class LoopResume : public ::testing::TestWithParam<int> {};

TEST_P(LoopResume, ContinuesBitIdentically) {
  const int n_stop = GetParam();
  LoopConfig c = toy_config();  // 6 epochs x 7 batches, a milestone at epoch 4
  const io::Json cfg = {{"type", "toy"}, {"train", io::to_json(c)}};

  // Uninterrupted: N + 5 steps, and the whole run.
  const std::string da = testing::scratch_dir("loop_a");
  ToyTask a(3);
  LoopConfig ca = c;
  ca.max_steps = n_stop + 5;
  run_loop(a, ca, cfg, da, false);
  // Interrupted at N, then resumed by a fresh process-like task up to N + 5.
  const std::string db = testing::scratch_dir("loop_b");
  {
    ToyTask b(3);
    LoopConfig cb = c;
    cb.max_steps = n_stop;
    LoopResult r = run_loop(b, cb, cfg, db, false);
    EXPECT_TRUE(r.stopped_early);
    EXPECT_EQ(r.steps, n_stop);
  }
  ToyTask b2(12345);  // different init: everything must come from the checkpoint
  LoopConfig cb2 = c;
  cb2.max_steps = n_stop + 5;
  run_loop(b2, cb2, cfg, db, true);
  EXPECT_EQ(weights(b2), weights(a));
  EXPECT_EQ(b2.ema_, a.ema_);
  ASSERT_EQ(b2.steps_seen_.size(), 5u);
  EXPECT_EQ(b2.steps_seen_.front(), n_stop);
  // The metrics of the two runs agree line for line (but items/s).
  auto la = read_lines(metrics_path(da)), lb = read_lines(metrics_path(db));
  ASSERT_EQ(la.size(), lb.size());
  for (size_t i = 0; i < la.size(); ++i) {
    io::Json ja = io::Json::parse(la[i]), jb = io::Json::parse(lb[i]);
    ja.erase("items_per_s");
    jb.erase("items_per_s");
    EXPECT_EQ(ja, jb) << "line " << i;
  }
  // And both finish the whole run identically.
  LoopConfig full = c;
  ToyTask a3(3), b3(3);
  run_loop(a3, full, cfg, da, true);
  run_loop(b3, full, cfg, db, true);
  EXPECT_EQ(weights(a3), weights(b3));
}

INSTANTIATE_TEST_SUITE_P(StopPoints, LoopResume, ::testing::Values(10, 14));

TEST(Loop, ResumeRejectsAChangedConfigOrMissingCheckpoint) {
  const std::string dir = testing::scratch_dir("loop_bad");
  ToyTask t(1);
  LoopConfig c = toy_config();
  c.max_steps = 3;
  io::Json cfg = {{"type", "toy"}, {"train", io::to_json(c)}};
  EXPECT_THROW(run_loop(t, c, cfg, dir, true), Error);  // nothing to resume
  run_loop(t, c, cfg, dir, false);
  LoopConfig c2 = c;
  c2.batch_size = 4;
  io::Json cfg2 = {{"type", "toy"}, {"train", io::to_json(c2)}};
  try {
    run_loop(t, c2, cfg2, dir, true);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("train.batch_size"), std::string::npos) << e.what();
  }
  // epochs / max_steps may change.
  LoopConfig c3 = c;
  c3.max_steps = 5;
  c3.epochs = 8;
  io::Json cfg3 = {{"type", "toy"}, {"train", io::to_json(c3)}};
  EXPECT_EQ(run_loop(t, c3, cfg3, dir, true).steps, 5);
}

TEST(Loop, ResumeWritesAMissingKeptSnapshot) {
  LoopConfig c = toy_config();  // 6 epochs x 7 batches; kept snapshots at epochs 1, 2, 4, 6
  const io::Json cfg = {{"type", "toy"}, {"train", io::to_json(c)}};
  const std::string da = testing::scratch_dir("loop_keep_a");
  ToyTask a(3);
  run_loop(a, c, cfg, da, false);
  for (int e : {1, 2, 4, 6}) EXPECT_TRUE(io::file_exists(epoch_checkpoint_path(da, e))) << e;
  EXPECT_EQ(io::read_file(epoch_checkpoint_path(da, 6)), io::read_file(checkpoint_path(da)));

  // A run of an older m2c killed after checkpoint.safetensors of epoch 4 and before its copy to
  // checkpoint_e4: here stopped at the start of epoch 5 (max_steps) and the snapshot removed.
  const std::string db = testing::scratch_dir("loop_keep_b");
  {
    ToyTask b(3);
    LoopConfig cb = c;
    cb.max_steps = 4 * 7;
    run_loop(b, cb, cfg, db, false);
  }
  std::filesystem::remove(epoch_checkpoint_path(db, 4));
  ToyTask b2(3);
  run_loop(b2, c, cfg, db, true);
  for (int e : {1, 2, 4, 6}) {
    ASSERT_TRUE(io::file_exists(epoch_checkpoint_path(db, e))) << e;
    EXPECT_EQ(io::read_file(epoch_checkpoint_path(db, e)), io::read_file(epoch_checkpoint_path(da, e))) << e;
  }
  EXPECT_EQ(weights(b2), weights(a));

  // The same at the last epoch: the run is complete, the snapshot is written, nothing trained.
  std::filesystem::remove(epoch_checkpoint_path(da, 6));
  ToyTask a2(3);
  const LoopResult r = run_loop(a2, c, cfg, da, true);
  EXPECT_TRUE(r.already_complete);
  EXPECT_TRUE(a2.steps_seen_.empty());
  EXPECT_EQ(io::read_file(epoch_checkpoint_path(da, 6)), io::read_file(checkpoint_path(da)));
}

TEST(Loop, ResumeOfAFinishedRunChangesNothing) {
  LoopConfig c = toy_config();
  const io::Json cfg = {{"type", "toy"}, {"train", io::to_json(c)}};
  const std::string dir = testing::scratch_dir("loop_done");
  ToyTask a(3);
  run_loop(a, c, cfg, dir, false);
  const auto metrics = io::read_file(metrics_path(dir));
  const auto ck = io::read_file(checkpoint_path(dir));
  const auto mtime = std::filesystem::last_write_time(checkpoint_path(dir));
  ToyTask b(12345);
  const LoopResult r = run_loop(b, c, cfg, dir, true);
  EXPECT_TRUE(r.already_complete);
  EXPECT_FALSE(r.stopped_early);
  EXPECT_EQ(r.steps, 6 * 7);
  EXPECT_EQ(r.epoch, 6);
  EXPECT_TRUE(b.steps_seen_.empty());
  EXPECT_EQ(weights(b), weights(a)) << "the finished weights are loaded";
  EXPECT_EQ(io::read_file(metrics_path(dir)), metrics);
  EXPECT_EQ(io::read_file(checkpoint_path(dir)), ck);
  EXPECT_EQ(std::filesystem::last_write_time(checkpoint_path(dir)), mtime);
  // More epochs: not complete any more, training goes on.
  LoopConfig more = c;
  more.epochs = 7;
  ToyTask b2(3);
  const LoopResult r2 = run_loop(b2, more, {{"type", "toy"}, {"train", io::to_json(more)}}, dir, true);
  EXPECT_FALSE(r2.already_complete);
  EXPECT_EQ(r2.steps, 7 * 7);
}

TEST(Loop, ResumeRemovesTheTempFilesOfKilledWriters) {
  LoopConfig c = toy_config();
  c.max_steps = 3;
  const io::Json cfg = {{"type", "toy"}, {"train", io::to_json(c)}};
  const std::string dir = testing::scratch_dir("loop_temps");
  ToyTask a(3);
  run_loop(a, c, cfg, dir, false);
  // Writers that are gone: a child that exited (and was waited for), and this process (a pid of
  // an earlier process reused); one that runs: a child that sleeps until the end of the test.
  const int dead = testing::reaped_child_pid();
  testing::SleepingChild child;
  const int live = child.pid();
  const std::vector<std::string> gone = {str_cat(dir, "/checkpoint.safetensors.tmp.", dead),
                                         str_cat(dir, "/checkpoint_e2.safetensors.tmp.", dead),
                                         str_cat(dir, "/metrics.jsonl.tmp.", ::getpid())};
  const std::vector<std::string> kept = {str_cat(dir, "/checkpoint.safetensors.tmp.", live),
                                         dir + "/checkpoint.safetensors.tmp.12ab", dir + "/notes.txt"};
  for (const auto& p : gone) io::atomic_write_text(p, std::string(100, 'x'));
  for (const auto& p : kept) io::atomic_write_text(p, "x");
  ::testing::internal::CaptureStderr();
  LoopConfig c2 = c;
  c2.max_steps = 5;
  ToyTask b(3);
  run_loop(b, c2, cfg, dir, true);
  const std::string err = ::testing::internal::GetCapturedStderr();
  child.stop();
  for (const auto& p : gone) EXPECT_FALSE(io::file_exists(p)) << p;
  for (const auto& p : kept) EXPECT_TRUE(io::file_exists(p)) << p;
  EXPECT_NE(err.find(str_cat("removed 3 temp files of killed writes (300 bytes) from '", dir, "'")),
            std::string::npos)
      << err;
  EXPECT_NE(err.find(str_cat("left '", kept[0], "': its writer, process ", live, ", is running")),
            std::string::npos)
      << err;
}

}  // namespace
}  // namespace m2c::train
