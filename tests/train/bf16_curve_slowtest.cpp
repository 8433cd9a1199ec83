// train.precision bf16 (issue 18) against fp32 on the configs/tiny model sizes, trained for the
// same steps on the test corpus: the bf16 run's loss stays within 2 % (GPT cross-entropy) / 5 %
// (pose VQ-VAE L1 reconstruction) of the fp32 run's, the checkpoints are fp32 files, and a run
// resumed at the other precision continues.
//
// The losses compared are the means over steps 21-100, the learning phase (the loss falls 2-10x
// over it). Measured on this 16-sequence corpus: there the two curves agree within 1 % (pose up),
// 4 % (pose down, steps 61-100), 0.6 % / 4 % (GPT up / down); later, once the micro corpus is
// being memorised and the codebooks reassign codes, they part by up to 15 % in either direction
// (bf16 lower on one half, higher on the other), which is not what this test is about.
#include <gtest/gtest.h>

#include <cmath>
#include <sstream>

#include "m2c/io/file.h"
#include "m2c/io/safetensors.h"
#include "m2c/tensor/gemm.h"
#include "synth_runs.h"

namespace m2c::train {
namespace {

using testing::micro_config;
using testing::trained_run;

// Mean of `key` over the train lines of metrics.jsonl with step in (from, to].
double mean_metric(const std::string& run, const std::string& key, int64_t from, int64_t to) {
  std::istringstream in(io::read_text_file(metrics_path(run)));
  std::string line;
  double s = 0;
  int n = 0;
  while (std::getline(in, line)) {
    const io::Json j = io::Json::parse(line);
    if (j.value("split", "train") != "train" || !j.contains(key)) continue;
    const int64_t st = j["step"].get<int64_t>();
    if (st > from && st <= to) {
      s += j[key].get<double>();
      ++n;
    }
  }
  EXPECT_GT(n, 0) << key << " in " << run;
  return n ? s / n : 0;
}

// The model section of a configs/tiny file over a micro config's data and train sections.
RunConfig tiny_sized(const std::string& kind, const std::string& tiny_file,
                     const std::map<std::string, std::string>& runs, int64_t steps) {
  io::Json j = micro_config(kind, runs);
  const io::Json t = io::parse_json_text(
      io::read_text_file(std::string(M2C_SOURCE_DIR) + "/configs/tiny/" + tiny_file), tiny_file);
  for (auto it = t["model"].begin(); it != t["model"].end(); ++it) j["model"][it.key()] = it.value();
  j["train"]["epochs"] = 1000;
  j["train"]["max_steps"] = steps;
  j["train"]["batch_size"] = 16;
  j["train"]["val_every"] = 0;
  j["train"]["schedule"] = {{"kind", "multistep"}, {"milestones", {1000}}, {"gamma", 0.1}};
  return run_config_from_json(j);
}

struct Pair {
  std::string fp32, bf16;
};

Pair train_both(const std::string& name, RunConfig c) {
  Pair p{testing::scratch_dir(name + "_fp32"), testing::scratch_dir(name + "_bf16")};
  c.train.precision = "fp32";
  train_run(c, p.fp32, false);
  c.train.precision = "bf16";
  train_run(c, p.bf16, false);
  return p;
}

void expect_fp32_checkpoint(const std::string& run) {
  const io::Safetensors s = io::read_safetensors(checkpoint_path(run));
  int n = 0;
  for (const auto& [name, a] : s.tensors) {  // no reduced-precision float anywhere
    n += a.dtype == io::DType::kF32;
    EXPECT_TRUE(a.dtype != io::DType::kBF16 && a.dtype != io::DType::kF16 && a.dtype != io::DType::kF64)
        << name;
  }
  EXPECT_GT(n, 10);
}

TEST(Bf16Training, PoseVqvaeTinyL1Within5Percent) {
  if (!tensor::bf16_gemm_available()) GTEST_SKIP() << "no AVX512_BF16 on this CPU";
  const int64_t steps = 100, last = 80;
  const Pair p = train_both("bf16_pose", tiny_sized("pose_vqvae", "pose_vqvae.json", {}, steps));
  for (const char* key : {"up.recons", "down.recons"}) {
    const double a = mean_metric(p.fp32, key, steps - last, steps);
    const double b = mean_metric(p.bf16, key, steps - last, steps);
    const double first = mean_metric(p.fp32, key, 0, 5);
    std::printf("[bf16] pose VQ-VAE %s over steps %ld-%ld: fp32 %.5f, bf16 %.5f (%.2f %%; first steps %.4f)\n",
                key, static_cast<long>(steps - last + 1), static_cast<long>(steps), a, b, 100 * (b - a) / a, first);
    EXPECT_LT(a, 0.7 * first) << key << ": the fp32 run did not learn; the comparison means nothing";
    EXPECT_LE(std::fabs(b - a), 0.05 * a) << key;
  }
  expect_fp32_checkpoint(p.bf16);
}

TEST(Bf16Training, SmgptTinyCrossEntropyWithin2PercentAndResumeSwitchesPrecision) {
  if (!tensor::bf16_gemm_available()) GTEST_SKIP() << "no AVX512_BF16 on this CPU";
  const int64_t steps = 100, last = 80;
  const std::map<std::string, std::string> runs{{"pose_vqvae_root", trained_run("pose_vqvae_root")},
                                                {"m2c", trained_run("m2c")}};
  RunConfig c = tiny_sized("smgpt", "smgpt.json", runs, steps);
  const Pair p = train_both("bf16_gpt", c);
  for (const char* key : {"ce_up", "ce_down"}) {
    const double a = mean_metric(p.fp32, key, steps - last, steps);
    const double b = mean_metric(p.bf16, key, steps - last, steps);
    const double first = mean_metric(p.fp32, key, 0, 5);
    std::printf("[bf16] SM-GPT %s over steps %ld-%ld: fp32 %.4f, bf16 %.4f (%.2f %%; first steps %.3f)\n", key,
                static_cast<long>(steps - last + 1), static_cast<long>(steps), a, b, 100 * (b - a) / a, first);
    EXPECT_LT(a, 0.8 * first) << key << ": the fp32 run did not learn; the comparison means nothing";
    EXPECT_LE(std::fabs(b - a), 0.02 * a) << key;
  }
  expect_fp32_checkpoint(p.bf16);
  // Resume the fp32 run in bf16 for 20 more steps: allowed, and it trains on.
  c.train.precision = "bf16";
  c.train.max_steps = steps + 20;
  const TrainRunResult r = train_run(c, p.fp32, true);
  EXPECT_EQ(r.loop.steps, steps + 20);
  const double after = mean_metric(p.fp32, "ce_up", steps, steps + 20);
  EXPECT_LT(after, mean_metric(p.fp32, "ce_up", 0, 20)) << "the resumed run lost what it had learned";
}

}  // namespace
}  // namespace m2c::train
