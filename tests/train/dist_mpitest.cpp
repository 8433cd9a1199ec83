// Data-parallel training end to end (issue #8): `mpirun -np 2 build/m2c train` on the tiny pose
// VQ-VAE, the tiny M2C and the tiny SM-GPT (configs/tiny, a few steps on the small synthetic cache of
// synth_runs.h) gives the loss trajectory, the validation losses and the final weights (and EMA
// statistics, Adam moments) of the single-process run with the same global batch, to float
// round-off; --resume continues a run with another number of ranks.
//
// Batch sizes are chosen so the shards are uneven (9 = 5 + 4, 7 = 4 + 3) and the last pose batch
// of the epoch has one item (rank 1 then runs the weight-0 stand-in). The sharded sums differ from
// the single-process ones by float round-off only (another summation order: <= 2e-7 relative in
// one step, dist_shard_test.cpp), so the bounds are round-off grown over a few Adam steps:
//   losses and every logged term: |a - b| <= 1e-6 max(1, |a|);
//   weights, EMA statistics, Adam moments: per tensor ||a - b||_2 <= 1e-5 ||a||_2, and every
//   element |a - b| <= 1e-5;
//   the attention key biases (and their moments) have an exact gradient of 0 (softmax ignores a
//   per-row shift): they move by Adam-normalised round-off in both runs (update = lr m / sqrt(v)
//   is scale-free), so they are only bounded by Adam's step size, 2 lr steps.
// Every validation figure (val_*, the prenorm and code statistics included) is also compared
// relative to its own size, |a - b| <= 1e-6 |a| (batch statistics are formed from sums reduced
// over the ranks, so they are the one-process figures to round-off): on the trained pose VQ-VAE
// runs, and on M2C and SM-GPT runs with lr 0 (identical weights). Trained, the SM-GPT's val_kl (a
// small difference of O(1) terms) carries the weights' 2e-6 round-off as 1.5e-5 of itself, and
// M2C weights drift apart by 1e-4 relative within 3 steps although one step from the same
// weights agrees to 3e-7: its second step amplifies the first step's round-off about 1000x.
// The measured maxima are printed as [dist] lines.
#include <gtest/gtest.h>

#include <cmath>
#include <sstream>

#include "dist/mpi_launch.h"
#include "m2c/io/safetensors.h"
#include "train/synth_runs.h"

namespace m2c::train {
namespace {

using testing::LaunchResult;
using testing::quote_arg;
using testing::run_command;
using testing::run_mpi;
using testing::synth_cache;

struct Bound {
  double loss, weight, moment, element;
  double max_above_fraction = -1;  // >= 0: at most this fraction of elements may differ by > 1e-5
};
constexpr Bound kRoundOff{1e-6, 1e-5, 1e-5, 1e-5};

std::string m2c_bin() {
  const char* b = std::getenv("M2C_BUILD_DIR");
  if (!b) throw std::runtime_error("M2C_BUILD_DIR is not set (run through ctest)");
  const std::string p = std::string(b) + "/m2c";
  if (!io::file_exists(p)) throw std::runtime_error("'" + p + "' is missing: build the m2c target");
  return p;
}

// m2c train with `sets` overrides; ranks 0 = a plain process (no mpirun).
void train(int ranks, const std::string& config, const std::vector<std::string>& sets,
           const std::string& out, bool resume = false) {
  std::vector<std::string> argv = {m2c_bin(), "train", "--config", config, "--out", out};
  for (const auto& s : sets) {
    argv.push_back("--set");
    argv.push_back(s);
  }
  if (resume) argv.push_back("--resume");
  LaunchResult r;
  if (ranks == 0) {
    std::string cmd = "OMP_NUM_THREADS=2";
    for (const auto& a : argv) {
      cmd += ' ';
      cmd += quote_arg(a);
    }
    r = run_command(cmd);
  } else {
    r = run_mpi(ranks, argv);
  }
  ASSERT_EQ(r.exit_code, 0) << ranks << " ranks: " << r.output;
  if (ranks > 1) {
    EXPECT_NE(r.output.find(str_cat("data parallel over ", ranks, " ranks (mpi)")), std::string::npos)
        << r.output;
  }
}

std::vector<io::Json> metric_lines(const std::string& dir) {
  std::istringstream in(io::read_text_file(metrics_path(dir)));
  std::vector<io::Json> out;
  std::string l;
  while (std::getline(in, l))
    if (!l.empty()) out.push_back(io::Json::parse(l));
  return out;
}

struct Worst {
  double loss = 0;     // max |a - b| / max(1, |a|) over the metric lines
  double weight = 0;   // max over weight / EMA tensors of ||a - b|| / ||a||
  double moment = 0;   // the same over the Adam moments
  double element = 0;  // max |a - b| over every element except the key biases
  double key_bias = 0; // max |a - b| over the key biases and their moments
  int64_t above = 0;   // elements with |a - b| > 1e-5
  int64_t elements = 0;  // elements compared
  std::string loss_at, weight_at, moment_at, element_at;
};

// Every numeric metric (except timing) and every checkpoint tensor of run b against run a.
Worst compare_runs(const std::string& a, const std::string& b) {
  Worst w;
  const auto la = metric_lines(a), lb = metric_lines(b);
  EXPECT_EQ(la.size(), lb.size());
  for (size_t i = 0; i < la.size() && i < lb.size(); ++i) {
    EXPECT_EQ(la[i]["step"], lb[i]["step"]);
    for (auto it = la[i].begin(); it != la[i].end(); ++it) {
      if (it.key() == "items_per_s" || !it.value().is_number()) continue;
      EXPECT_TRUE(lb[i].contains(it.key())) << it.key();
      if (!lb[i].contains(it.key())) continue;
      const double x = it.value().get<double>(), y = lb[i][it.key()].get<double>();
      const double d = std::fabs(x - y) / std::max(1.0, std::fabs(x));
      if (d > w.loss || std::isnan(d)) {
        w.loss = d;
        w.loss_at = str_cat("line ", i + 1, " '", it.key(), "' ", x, " vs ", y);
      }
    }
  }
  const io::Safetensors ta = io::read_safetensors(checkpoint_path(a));
  const io::Safetensors tb = io::read_safetensors(checkpoint_path(b));
  EXPECT_EQ(ta.tensors.size(), tb.tensors.size());
  for (const auto& [name, arr] : ta.tensors) {
    auto it = tb.tensors.find(name);
    EXPECT_TRUE(it != tb.tensors.end()) << name;
    if (it == tb.tensors.end()) continue;
    const std::vector<double> x = arr.to_f64(), y = it->second.to_f64();
    EXPECT_EQ(x.size(), y.size()) << name;
    const bool key_bias = name.find(".attn.key.bias") != std::string::npos;
    double dd = 0, nn = 0;
    for (size_t i = 0; i < x.size() && i < y.size(); ++i) {
      const double d = std::fabs(x[i] - y[i]);
      dd += d * d;
      nn += x[i] * x[i];
      w.above += d > 1e-5;
      ++w.elements;
      if (key_bias) {
        w.key_bias = std::max(w.key_bias, d);
      } else if (d > w.element || std::isnan(d)) {
        w.element = d;
        w.element_at = str_cat("'", name, "'[", i, "] ", x[i], " vs ", y[i]);
      }
    }
    if (key_bias || nn == 0) continue;
    const double rel = std::sqrt(dd / nn);
    const bool moment = name.find(".exp_avg") != std::string::npos;
    double& worst = moment ? w.moment : w.weight;
    if (rel > worst || std::isnan(rel)) {
      worst = rel;
      (moment ? w.moment_at : w.weight_at) = str_cat("'", name, "'");
    }
  }
  return w;
}

// Every val_* key of the validation lines of run b against run a, relative to |a|.
void expect_same_validation(const std::string& a, const std::string& b, const std::string& what,
                            double bound = 1e-6) {
  const auto la = metric_lines(a), lb = metric_lines(b);
  double worst = 0;
  std::string at;
  int64_t lines = 0, keys = 0;
  for (size_t i = 0; i < la.size() && i < lb.size(); ++i) {
    if (la[i].value("split", "") != "val") continue;
    ++lines;
    EXPECT_EQ(lb[i].value("split", ""), "val") << what << ": line " << i + 1;
    for (const io::Json* j : {&la[i], &lb[i]}) {
      for (auto it = j->begin(); it != j->end(); ++it) {
        if (it.key().rfind("val_", 0) != 0) continue;
        EXPECT_TRUE(la[i].contains(it.key()) && lb[i].contains(it.key()))
            << what << ": line " << i + 1 << " has '" << it.key() << "' in one run only";
      }
    }
    for (auto it = la[i].begin(); it != la[i].end(); ++it) {
      if (it.key().rfind("val_", 0) != 0 || !lb[i].contains(it.key())) continue;
      ++keys;
      const double x = it.value().get<double>(), y = lb[i][it.key()].get<double>();
      const double d = x == y ? 0.0 : std::fabs(x - y) / std::fabs(x);
      if (d > worst || std::isnan(d)) {
        worst = d;
        at = str_cat("line ", i + 1, " '", it.key(), "' ", x, " vs ", y);
      }
    }
  }
  std::printf("[dist] %s: %lld val_* figures on %lld validation lines, max relative difference %.3g (%s)\n",
              what.c_str(), static_cast<long long>(keys), static_cast<long long>(lines), worst, at.c_str());
  EXPECT_GT(lines, 0) << what << ": no validation line";
  EXPECT_LE(worst, bound) << what << ": " << at;
}

void expect_same_run(const std::string& a, const std::string& b, const std::string& what, Bound bound) {
  const Worst w = compare_runs(a, b);
  const RunConfig c = load_run_dir_config(a);
  const double adam_bound = 2.0 * c.train.optim.lr * static_cast<double>(metric_lines(a).size());
  const double element_bound = bound.element;
  std::printf("[dist] %s: loss/metric %.3g (%s); weight rel L2 %.3g (%s); moment rel L2 %.3g (%s); "
              "element %.3g (%s), %lld of %lld elements > 1e-5; key biases %.3g\n",
              what.c_str(), w.loss, w.loss_at.c_str(), w.weight, w.weight_at.c_str(), w.moment,
              w.moment_at.c_str(), w.element, w.element_at.c_str(), static_cast<long long>(w.above),
              static_cast<long long>(w.elements), w.key_bias);
  EXPECT_LE(w.loss, bound.loss) << what << ": " << w.loss_at;
  EXPECT_LE(w.weight, bound.weight) << what << ": " << w.weight_at;
  EXPECT_LE(w.moment, bound.moment) << what << ": " << w.moment_at;
  EXPECT_LE(w.element, element_bound) << what << ": " << w.element_at;
  EXPECT_LE(w.key_bias, adam_bound) << what;
  if (bound.max_above_fraction >= 0) {
    EXPECT_LE(static_cast<double>(w.above), bound.max_above_fraction * static_cast<double>(w.elements))
        << what << ": " << w.above << " of " << w.elements << " elements differ by more than 1e-5";
  }
}

std::string tiny(const std::string& name) { return std::string(M2C_SOURCE_DIR) + "/configs/tiny/" + name; }

TEST(DistTrain, PoseVqvaeTwoRanksEqualsOneProcessAndResumesWithAnyRanks) {
  const std::string root = testing::scratch_dir("dist_pose");
  const std::string cfg = tiny("pose_vqvae.json");
  // 28 windows at stride 40 (pinned: the tiny config's own stride is sized for the demo corpus),
  // batch 9: batches 9, 9, 9, 1 (shards 5 + 4; the last one 1 + stand-in).
  const std::vector<std::string> sets = {"data.cache=" + synth_cache(), "data.windows.stride=40",
                                         "train.epochs=1", "train.batch_size=9",
                                         "train.log_every=1", "train.val_batches=2"};
  train(0, cfg, sets, root + "/one");
  ASSERT_EQ(metric_lines(root + "/one").size(), 5u) << "expected 4 steps + 1 validation";
  train(2, cfg, sets, root + "/two");
  expect_same_run(root + "/one", root + "/two", "pose_vqvae 1 process vs 2 ranks", kRoundOff);
  expect_same_validation(root + "/one", root + "/two", "pose_vqvae 1 process vs 2 ranks");
  // Stop mid-epoch on 2 ranks, finish in one process; and the other way round on 3 ranks.
  auto with = [&](const std::string& s) {
    auto v = sets;
    v.push_back(s);
    return v;
  };
  train(2, cfg, with("train.max_steps=2"), root + "/r21");
  train(0, cfg, with("train.max_steps=0"), root + "/r21", true);
  expect_same_run(root + "/one", root + "/r21", "pose_vqvae 2 ranks to step 2, resumed in 1 process", kRoundOff);
  expect_same_validation(root + "/one", root + "/r21", "pose_vqvae 2 ranks to step 2, resumed in 1 process");
  train(0, cfg, with("train.max_steps=2"), root + "/r13");
  train(3, cfg, with("train.max_steps=0"), root + "/r13", true);
  expect_same_run(root + "/one", root + "/r13", "pose_vqvae 1 process to step 2, resumed on 3 ranks", kRoundOff);
  expect_same_validation(root + "/one", root + "/r13", "pose_vqvae 1 process to step 2, resumed on 3 ranks");
}

TEST(DistTrain, M2cTwoRanksEqualsOneProcessOnEveryFigure) {
  const std::string root = testing::scratch_dir("dist_m2c");
  // Batches of 7 (shards 4 + 3); the code perplexities and dead counts are batch statistics.
  // lr 0: the figures of the same weights (see the file comment).
  const std::vector<std::string> sets = {"data.cache=" + synth_cache(), "train.epochs=1", "train.batch_size=7",
                                         "train.log_every=1", "train.val_batches=2", "train.optim.lr=0"};
  const std::string cfg = tiny("m2c.json");
  train(0, cfg, sets, root + "/one");
  train(2, cfg, sets, root + "/two");
  expect_same_run(root + "/one", root + "/two", "m2c (lr 0) 1 process vs 2 ranks", kRoundOff);
  expect_same_validation(root + "/one", root + "/two", "m2c (lr 0) 1 process vs 2 ranks");
}

TEST(DistTrain, SmGptTwoRanksEqualsOneProcess) {
  const std::string root = testing::scratch_dir("dist_smgpt");
  // Frozen inputs: the tiny pose VQ-VAE (stage 1 is enough for codes) and the tiny M2C, 2 steps each.
  const std::string cache = "data.cache=" + synth_cache();
  train(0, tiny("pose_vqvae.json"), {cache, "data.windows.stride=40", "train.max_steps=2"}, root + "/pose");
  train(0, tiny("m2c.json"), {cache, "train.max_steps=2"}, root + "/m2c");
  // The window stride and lr are pinned: the bounds below were measured with them, and Adam's
  // rounding-level step differences scale with lr (the tiny config's own are sized for the demo).
  const std::vector<std::string> sets = {cache, "data.pose_vqvae_run=" + root + "/pose",
                                         "data.m2c_run=" + root + "/m2c", "data.windows.stride=8",
                                         "train.optim.lr=3e-4", "train.epochs=1",
                                         "train.batch_size=7", "train.max_steps=6", "train.log_every=1",
                                         "train.val_batches=2",
                                         // Bailando's window bound keeps the epoch within max_steps,
                                         // so it ends and validates (tiny's windows cover whole dances).
                                         "data.windows.reference_start_bound=true"};
  const std::string cfg = tiny("smgpt.json");
  train(0, cfg, sets, root + "/one");
  train(2, cfg, sets, root + "/two");
  // Adam's update m / sqrt(v) does not shrink with the gradient, so an element whose gradient is
  // near zero can take a different step (up to about lr) when the two runs' sums round
  // differently: its bound is one step, 2 lr. A sharding error (a wrong dropout mask or noise
  // row) changes every gradient; the relative L2 bounds and "at most 1e-4 of the elements off
  // by more than 1e-5" catch it. Measured with the per-element M2C codes of issue 15: weight
  // rel L2 4.5e-6; 2 of 3.64 M elements (weights and moments) above 1e-5, the largest 2.3e-5.
  const double lr = load_run_dir_config(root + "/one").train.optim.lr;
  expect_same_run(root + "/one", root + "/two", "smgpt 1 process vs 2 ranks",
                  Bound{kRoundOff.loss, kRoundOff.weight, kRoundOff.moment, 2 * lr, 1e-4});
  expect_same_validation(root + "/one", root + "/two", "smgpt 1 process vs 2 ranks", 1e-4);
  auto frozen = sets;
  frozen.push_back("train.optim.lr=0");
  train(0, cfg, frozen, root + "/one_lr0");
  train(2, cfg, frozen, root + "/two_lr0");
  expect_same_validation(root + "/one_lr0", root + "/two_lr0", "smgpt (lr 0) 1 process vs 2 ranks");
  // A sharded run that ignored the global sample index would differ: the dropout masks and the
  // residual-sampling noise are per sample, so check they are really on (the test can fail).
  const RunConfig c = load_run_dir_config(root + "/one");
  EXPECT_GT(c.model.smgpt.attn_pdrop, 0.f);
  EXPECT_GT(c.model.smgpt.embd_pdrop, 0.f);
  EXPECT_TRUE(c.model.smgpt.res_sampling);
}

}  // namespace
}  // namespace m2c::train
