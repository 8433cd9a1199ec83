// `m2c train` killed between the kept snapshot checkpoint_e<N> and checkpoint.safetensors (the
// test-only hook M2C_TEST_KILL_AFTER=snapshot:<N> makes it SIGKILL itself there), at every kept
// epoch, and resumed each time: every kept snapshot, the final checkpoint and the metrics are
// byte-identical to an uninterrupted run's. --resume removes the temp files of killed writers
// (not a live one's) and says so; --resume of a finished run says it is complete and changes
// nothing.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <sstream>

#include "common/test_util.h"
#include "m2c/io/file.h"
#include "m2c/io/safetensors.h"
#include "m2c/train/loop.h"
#include "train/synth_runs.h"

namespace m2c::train {
namespace {

namespace fs = std::filesystem;
using testing::run_m2c;

// Micro pose VQ-VAE: 4 epochs, a checkpoint every epoch, kept snapshots at epochs 1, 2 and 4.
std::string write_config(const std::string& dir) {
  const io::Json j = {
      {"model", {{"type", "pose_vqvae"}, {"width", 16}, {"emb_width", 16}, {"l_bins", 32}, {"depth", 1}}},
      {"data", {{"cache", testing::synth_cache()}, {"windows", {{"window", 240}, {"stride", 80}}}}},
      {"train",
       {{"epochs", 4}, {"batch_size", 4}, {"seed", 5}, {"log_every", 1}, {"keep_every", 2},
        {"checkpoint_every", 1}, {"val_every", 2}, {"optim", {{"lr", 1e-3}, {"beta1", 0.5}}}}}};
  const std::string p = dir + "/pose.json";
  io::atomic_write_text(p, j.dump(2));
  return p;
}

testing::CliResult train(const std::string& config, const std::string& out, bool resume,
                         const std::string& kill_after = "") {
  if (!kill_after.empty()) ::setenv("M2C_TEST_KILL_AFTER", kill_after.c_str(), 1);
  std::vector<std::string> args = {"train", "--config", config, "--out", out};
  if (resume) args.push_back("--resume");
  testing::CliResult r = run_m2c(args);
  ::unsetenv("M2C_TEST_KILL_AFTER");
  return r;
}

// The bytes of every checkpoint*.safetensors of a run dir, by name.
std::map<std::string, std::vector<uint8_t>> checkpoint_files(const std::string& dir) {
  std::map<std::string, std::vector<uint8_t>> out;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    if (name.rfind("checkpoint", 0) == 0 && name.ends_with(".safetensors"))
      out[name] = io::read_file(e.path().string());
  }
  return out;
}

std::vector<io::Json> metrics_without_timing(const std::string& dir) {
  std::istringstream in(io::read_text_file(metrics_path(dir)));
  std::vector<io::Json> out;
  std::string l;
  while (std::getline(in, l)) {
    if (l.empty()) continue;
    io::Json j = io::Json::parse(l);
    j.erase("items_per_s");
    out.push_back(j);
  }
  return out;
}

int64_t checkpoint_epoch(const std::string& dir) {
  return io::read_safetensors(checkpoint_path(dir)).tensors.at("state.epoch").to_i64().at(0);
}

TEST(CliTrainResume, KillsBetweenSnapshotAndCheckpointKeepEverySnapshot) {
  const std::string root = testing::scratch_dir("cli_kill");
  const std::string cfg = write_config(root);
  const std::string ref = root + "/ref", run = root + "/run";
  auto r = train(cfg, ref, false);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto want = checkpoint_files(ref);
  for (const char* f : {"checkpoint.safetensors", "checkpoint_e1.safetensors", "checkpoint_e2.safetensors",
                        "checkpoint_e4.safetensors"})
    ASSERT_TRUE(want.count(f)) << f;
  ASSERT_EQ(want.size(), 4u);

  // A kill after every kept snapshot, each before its checkpoint.safetensors.
  int kills = 0;
  for (int epoch : {1, 2, 4}) {
    const bool resume = io::file_exists(checkpoint_path(run));
    r = train(cfg, run, resume, str_cat("snapshot:", epoch));
    ASSERT_EQ(r.exit_code, 128 + SIGKILL) << "epoch " << epoch << ": " << r.err;
    ++kills;
    ASSERT_TRUE(io::file_exists(epoch_checkpoint_path(run, epoch))) << "killed after checkpoint_e" << epoch
                                                                    << " was written, it is missing";
    EXPECT_EQ(io::read_file(epoch_checkpoint_path(run, epoch)),
              want.at(str_cat("checkpoint_e", epoch, ".safetensors")))
        << epoch;
    if (epoch == 1) {
      EXPECT_FALSE(io::file_exists(checkpoint_path(run))) << "the first checkpoint comes after the snapshot";
    } else {
      EXPECT_EQ(checkpoint_epoch(run), epoch - 1) << "killed before the checkpoint of epoch " << epoch;
    }
  }
  r = train(cfg, run, true);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto got = checkpoint_files(run);
  EXPECT_EQ(got.size(), want.size());
  for (const auto& [name, bytes] : want) {
    ASSERT_TRUE(got.count(name)) << name << " is missing after " << kills << " kills";
    EXPECT_TRUE(got.at(name) == bytes) << name << " differs from the uninterrupted run's";
  }
  EXPECT_EQ(metrics_without_timing(run), metrics_without_timing(ref));
  std::printf("[kill] %d kills between a kept snapshot and checkpoint.safetensors; %zu checkpoint files "
              "byte-identical to the uninterrupted run\n",
              kills, got.size());
}

TEST(CliTrainResume, RemovesStaleTempFilesAndResumesAFinishedRunWithoutChange) {
  const std::string root = testing::scratch_dir("cli_done");
  const std::string cfg = write_config(root);
  const std::string run = root + "/run";
  auto r = train(cfg, run, false);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  // The temp files of a killed writer (a child that has exited and been waited for) and of a
  // live one (a child that sleeps until the end of the test).
  const int dead = testing::reaped_child_pid();
  testing::SleepingChild child;
  const int live = child.pid();
  const std::string stale1 = str_cat(run, "/checkpoint.safetensors.tmp.", dead);
  const std::string stale2 = str_cat(run, "/checkpoint_e4.safetensors.tmp.", dead);
  const std::string busy = str_cat(run, "/checkpoint.safetensors.tmp.", live);
  io::atomic_write_text(stale1, std::string(1000, 'x'));
  io::atomic_write_text(stale2, std::string(234, 'x'));
  io::atomic_write_text(busy, "x");
  const auto metrics = io::read_file(metrics_path(run));
  const auto before = checkpoint_files(run);
  struct stat st0 {};
  ASSERT_EQ(::stat(checkpoint_path(run).c_str(), &st0), 0);

  r = train(cfg, run, true);
  child.stop();
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find(str_cat("run '", run, "' is complete (epoch 4 of 4); nothing to train")), std::string::npos)
      << r.err;
  EXPECT_NE(r.out.find("is complete"), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find("loss"), std::string::npos) << r.out;
  EXPECT_NE(r.err.find("removed 2 temp files of killed writes (1234 bytes)"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find(str_cat("left '", busy, "': its writer, process ", live, ", is running")), std::string::npos)
      << r.err;
  EXPECT_FALSE(io::file_exists(stale1));
  EXPECT_FALSE(io::file_exists(stale2));
  EXPECT_TRUE(io::file_exists(busy));
  fs::remove(busy);
  EXPECT_EQ(io::read_file(metrics_path(run)), metrics);
  EXPECT_TRUE(checkpoint_files(run) == before);
  struct stat st1 {};
  ASSERT_EQ(::stat(checkpoint_path(run).c_str(), &st1), 0);
  EXPECT_EQ(st1.st_mtim.tv_sec, st0.st_mtim.tv_sec);
  EXPECT_EQ(st1.st_mtim.tv_nsec, st0.st_mtim.tv_nsec);
}

}  // namespace
}  // namespace m2c::train
