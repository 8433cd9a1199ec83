// End-to-end training of every model type on a small synthetic cache (synth + prepare), resume
// bit-identity on the real tasks (EMA codebook statistics, residual-sampling RNG), the run
// directory contract, and bad input (unknown type/key, a run of another type, another feature
// preset, absurd sizes).
#include <gtest/gtest.h>

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "m2c/io/safetensors.h"
#include "train/synth_runs.h"

namespace m2c::train {
namespace {

using testing::micro_config;
using testing::synth_cache;
using testing::trained_run;

std::vector<io::Json> metric_lines(const std::string& dir) {
  std::istringstream in(io::read_text_file(metrics_path(dir)));
  std::vector<io::Json> out;
  std::string l;
  while (std::getline(in, l))
    if (!l.empty()) out.push_back(io::Json::parse(l));
  return out;
}

void expect_run_dir(const std::string& dir, const std::string& type) {
  SCOPED_TRACE(type);
  ASSERT_TRUE(io::file_exists(run_config_path(dir)));
  ASSERT_TRUE(io::file_exists(checkpoint_path(dir)));
  RunConfig c = load_run_dir_config(dir);
  EXPECT_EQ(c.type(), type);
  auto lines = metric_lines(dir);
  ASSERT_FALSE(lines.empty());
  int train_lines = 0, val_lines = 0;
  for (auto& j : lines) {
    if (j.contains("split")) {
      ++val_lines;
      EXPECT_TRUE(j.contains("val_loss")) << j.dump();
    } else {
      ++train_lines;
      for (const char* k : {"step", "epoch", "loss", "lr", "grad_norm", "items_per_s"})
        EXPECT_TRUE(j.contains(k)) << k << " missing in " << j.dump();
      EXPECT_TRUE(std::isfinite(j["loss"].get<double>()));
      EXPECT_GT(j["grad_norm"].get<double>(), 0.0) << j.dump();
    }
  }
  EXPECT_GT(train_lines, 0);
  EXPECT_EQ(val_lines, c.train.epochs);
  io::Safetensors st = io::read_safetensors(checkpoint_path(dir));
  EXPECT_EQ(models::file_model_type(st.metadata), type);
}

TEST(TrainE2E, EveryModelTypeTrainsAndWritesItsRunDir) {
  expect_run_dir(trained_run("pose_vqvae"), "pose_vqvae");
  expect_run_dir(trained_run("pose_vqvae_root"), "pose_vqvae");
  expect_run_dir(trained_run("m2c"), "m2c");
  expect_run_dir(trained_run("smgpt"), "smgpt");
  expect_run_dir(trained_run("motion_gpt"), "smgpt");
  // Stage 2 trained only the root decoder: every other weight equals stage 1's.
  io::Safetensors s1 = io::read_safetensors(checkpoint_path(trained_run("pose_vqvae")));
  io::Safetensors s2 = io::read_safetensors(checkpoint_path(trained_run("pose_vqvae_root")));
  int same = 0, root = 0;
  for (auto& [n, a] : s2.tensors) {
    if (n.rfind("state.", 0) == 0) continue;
    if (n.find("decoders_root") != std::string::npos) {
      ++root;
      continue;
    }
    ASSERT_TRUE(s1.tensors.count(n)) << n;
    EXPECT_EQ(a.bytes, s1.tensors.at(n).bytes) << n << " changed in stage 2";
    ++same;
  }
  EXPECT_GT(root, 0);
  EXPECT_GT(same, 10);
  // The stage-2 windows: root velocity, stride 8 by default (Bailando's move_train).
  io::Json j = micro_config("pose_vqvae_root", {{"pose_vqvae", "x"}});
  j["data"].erase("windows");
  EXPECT_EQ(run_config_from_json(j).pose_data.windows.stride, 8);
}

// Stop after N steps, resume, compare every tensor of the checkpoint after N + 5 steps with an
// uninterrupted run's (weights, Adam moments, EMA statistics, RNG).
void check_resume(const std::string& kind, int n_stop) {
  SCOPED_TRACE(kind);
  std::map<std::string, std::string> runs;
  if (kind == "smgpt") {
    runs["pose_vqvae_root"] = trained_run("pose_vqvae_root");
    runs["m2c"] = trained_run("m2c");
  }
  RunConfig c = run_config_from_json(micro_config(kind, runs));
  c.train.epochs = 4;
  const std::string da = testing::scratch_dir("resume_a"), db = testing::scratch_dir("resume_b");
  RunConfig ca = c;
  ca.train.max_steps = n_stop + 5;
  train_run(ca, da, false);
  RunConfig cb = c;
  cb.train.max_steps = n_stop;
  EXPECT_TRUE(train_run(cb, db, false).loop.stopped_early);
  cb.train.max_steps = n_stop + 5;
  EXPECT_EQ(train_run(cb, db, true).loop.steps, n_stop + 5);
  io::Safetensors a = io::read_safetensors(checkpoint_path(da));
  io::Safetensors b = io::read_safetensors(checkpoint_path(db));
  ASSERT_EQ(a.tensors.size(), b.tensors.size());
  int n = 0;
  for (auto& [name, t] : a.tensors) {
    ASSERT_TRUE(b.tensors.count(name)) << name;
    EXPECT_EQ(t.bytes, b.tensors.at(name).bytes) << name << " differs after resume";
    ++n;
  }
  EXPECT_GT(n, 10);
  if (kind == "pose_vqvae") {  // the EMA statistics are part of the compared state
    int ema = 0;
    for (auto& [name, t] : a.tensors) ema += name.rfind("state.", 0) == 0 && name.find("k_sum") != std::string::npos;
    EXPECT_EQ(ema, 2);
  }
}

TEST(TrainE2E, ResumeIsBitIdenticalPoseVqvae) { check_resume("pose_vqvae", 7); }
TEST(TrainE2E, ResumeIsBitIdenticalSmgpt) { check_resume("smgpt", 9); }

TEST(TrainE2E, BadInputIsAClearError) {
  auto expect_error = [](const io::Json& j, const std::string& needle) {
    try {
      RunConfig c = run_config_from_json(j);
      train_run(c, testing::scratch_dir("bad"), false);
      ADD_FAILURE() << "expected an error containing '" << needle << "'";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  std::map<std::string, std::string> runs = {{"pose_vqvae", trained_run("pose_vqvae")}};
  io::Json j = micro_config("pose_vqvae", runs);
  j["model"]["type"] = "pose_vae";
  expect_error(j, "unknown model type 'pose_vae'");
  j = micro_config("pose_vqvae", runs);
  j["train"]["epocs"] = 3;
  expect_error(j, "epocs");
  j = micro_config("pose_vqvae", runs);
  j["data"]["windows"]["strid"] = 3;
  expect_error(j, "strid");
  j = micro_config("pose_vqvae", runs);
  j["optimizer"] = {};
  expect_error(j, "unknown key 'optimizer'");
  // A run of another type where a pose VQ-VAE is expected.
  runs["pose_vqvae_root"] = trained_run("m2c");
  runs["m2c"] = trained_run("m2c");
  expect_error(micro_config("smgpt", runs), "is a m2c run; expected a pose_vqvae run");
  // init_from a checkpoint of another type.
  j = micro_config("pose_vqvae", runs);
  j["train"]["init_from"] = trained_run("m2c");
  expect_error(j, "m2c");
  // A cache without the needed feature preset.
  j = micro_config("m2c", runs);
  j["data"]["preset"] = "bailando60";
  expect_error(j, "was built with feature presets [bailando7.5]");
  // Music shorter than one window (the songs are 6 s = 46 frames).
  j = micro_config("m2c", runs);
  j["model"]["window"] = 60;
  expect_error(j, "shorter than one window");
  // An absurd size is refused before allocating, naming the estimate.
  runs["pose_vqvae_root"] = trained_run("pose_vqvae_root");
  j = micro_config("motion_gpt", runs);
  j["model"]["n_embd"] = 65536;
  j["model"]["n_head"] = 1;
  expect_error(j, "estimated");
}

// One trainer per run folder: a second one (another process, or another lock in this one)
// stops with a clear error before it writes anything; once the first is gone the folder trains.
TEST(TrainE2E, ARunFolderInTrainingIsNotTrainedTwice) {
  const std::string dir = testing::scratch_dir("run_locked");
  std::filesystem::remove_all(dir);
  io::make_dirs(dir);
  const RunConfig c = run_config_from_json(micro_config("pose_vqvae", {}));
  {
    const io::FileLock held(dir + "/.train.lock", "run folder '" + dir + "'");
    try {
      train_run(c, dir, false);
      ADD_FAILURE() << "trained into a locked run folder";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("in use by process " + std::to_string(::getpid())), std::string::npos)
          << e.what();
    }
    EXPECT_FALSE(io::file_exists(dir + "/config.json")) << "the second trainer wrote into the folder";
  }
  train_run(c, dir, false);  // the lock released: it trains
  EXPECT_TRUE(io::file_exists(dir + "/checkpoint.safetensors"));
}

TEST(TrainE2E, ResourceEstimateMatchesParameterCounts) {
  // The formula counts equal the allocated models' counts.
  for (const char* kind : {"pose_vqvae", "m2c", "smgpt", "motion_gpt"}) {
    std::map<std::string, std::string> runs = {{"pose_vqvae", "p"}, {"pose_vqvae_root", "p"}, {"m2c", "m"}};
    RunConfig c = run_config_from_json(micro_config(kind, runs));
    Rng rng(0);
    models::Model m = models::create_model(c.model, rng);
    EXPECT_EQ(estimate_resources(c).params, nn::param_count(m.params(), false)) << kind;
  }
  // Bailando's full sizes (REFERENCE §2.2: 51.7 M for the SepVQVAE halves; §3.1: 87.0 M GPT).
  RunConfig p = load_run_config(std::string(M2C_SOURCE_DIR) + "/configs/paper/pose_vqvae.json", {});
  EXPECT_NEAR(estimate_resources(p).params, 12424192 + 13449773 + 12387328 + 13422107 + 2 * 512 * 512, 1000);
  RunConfig g = load_run_config(std::string(M2C_SOURCE_DIR) + "/configs/paper/motion_gpt.json", {});
  EXPECT_NEAR(estimate_resources(g).params / 1e6, 87.0, 0.2);
}

TEST(TrainE2E, ShippedConfigsParse) {
  for (const char* set : {"paper", "tiny"})
    for (const char* name : {"pose_vqvae", "pose_vqvae_root", "m2c", "smgpt", "motion_gpt"}) {
      const std::string p = str_cat(M2C_SOURCE_DIR, "/configs/", set, "/", name, ".json");
      RunConfig c = load_run_config(p, {});
      io::Json back = run_config_to_json(c);
      EXPECT_EQ(run_config_to_json(run_config_from_json(back)), back) << p;
      if (std::string(name) == "smgpt") {
        EXPECT_EQ(c.model.smgpt.music_entry, "codes") << p;
        EXPECT_TRUE(c.model.smgpt.res_sampling) << p;
      }
      if (std::string(name) == "motion_gpt") {
        EXPECT_EQ(c.model.smgpt.music_entry, "dense") << p;
        EXPECT_FALSE(c.model.smgpt.res_sampling) << p;
        EXPECT_FALSE(c.gpt_data.new_norm) << p;
      }
      if (std::string(name) == "pose_vqvae_root") {
        EXPECT_EQ(c.model.pose_vqvae.stage, 2) << p;
      }
    }
  RunConfig r = load_run_config(str_cat(M2C_SOURCE_DIR, "/configs/paper/pose_vqvae_root.json"), {});
  EXPECT_EQ(r.pose_data.windows.stride, 8);
  EXPECT_EQ(r.train.batch_size, 8);
  EXPECT_DOUBLE_EQ(r.train.optim.lr, 5e-5);
  EXPECT_DOUBLE_EQ(r.train.optim.beta1, 0.9);
  RunConfig s = load_run_config(str_cat(M2C_SOURCE_DIR, "/configs/paper/smgpt.json"),
                                {"train.epochs=3", "model.n_embd=64"});
  EXPECT_EQ(s.train.epochs, 3);
  EXPECT_EQ(s.model.smgpt.n_embd, 64);
  EXPECT_EQ(s.train.schedule.milestones, (std::vector<int>{250, 400}));
  EXPECT_THROW(load_run_config(str_cat(M2C_SOURCE_DIR, "/configs/paper/smgpt.json"), {"train.nope=1"}),
               Error);
}

}  // namespace
}  // namespace m2c::train
