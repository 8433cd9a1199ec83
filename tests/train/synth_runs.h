// Test helpers shared by tests/train and tests/generate: a small synthetic cache (m2c synth +
// m2c prepare through the data layer: 2 genres x 2 songs x 6 s, 2 dancers x 2 choreographies,
// 7.5 fps features only) and micro-sized run configs of every model type, trained once per
// test process.
#pragma once

#include <gtest/gtest.h>

#include <map>
#include <string>

#include "common/test_util.h"
#include "m2c/data/cache.h"
#include "m2c/data/synth.h"
#include "m2c/io/file.h"
#include "m2c/train/run.h"

namespace m2c::testing {

// The cache directory (built on first use).
inline const std::string& synth_cache() {
  static const std::string dir = [] {
    const std::string root = scratch_dir("synth_runs");
    data::SynthConfig sc;
    sc.genres = {"BR", "PO"};
    sc.songs_per_genre = 2;
    sc.seconds = 6.0;
    sc.dancers_per_genre = 2;
    sc.choreos_per_song = 2;
    data::write_synth_corpus(root + "/corpus", sc, 7);
    data::PrepareConfig pc;
    pc.presets = {"bailando7.5"};
    data::prepare_aistpp(root + "/corpus", "", root + "/cache", pc);
    return root + "/cache";
  }();
  return dir;
}

// Micro configs (JSON, as a user would write them). `runs` maps run names to their dirs.
inline io::Json micro_config(const std::string& kind, const std::map<std::string, std::string>& runs) {
  io::Json train = {{"epochs", 2}, {"batch_size", 4}, {"seed", 5}, {"log_every", 1},
                    {"keep_every", 0}, {"optim", {{"lr", 1e-3}, {"beta1", 0.5}}},
                    {"schedule", {{"kind", "multistep"}, {"milestones", {1}}, {"gamma", 0.5}}}};
  const io::Json pose_model = {{"type", "pose_vqvae"}, {"width", 16}, {"emb_width", 16},
                               {"l_bins", 32}, {"depth", 1}};
  if (kind == "pose_vqvae" || kind == "pose_vqvae_root") {
    io::Json j = {{"model", pose_model},
                  {"data", {{"cache", synth_cache()}, {"windows", {{"window", 240}, {"stride", 40}}}}},
                  {"train", train}};
    if (kind == "pose_vqvae_root") {
      j["model"]["stage"] = 2;
      j["train"]["epochs"] = 1;
      j["train"]["init_from"] = runs.at("pose_vqvae");
    }
    return j;
  }
  if (kind == "m2c") {
    train["batch_size"] = 8;
    return {{"model", {{"type", "m2c"}, {"width", 16}, {"depth", 1}}},
            {"data", {{"cache", synth_cache()}, {"stride", 2}}},
            {"train", train}};
  }
  // smgpt (M2C codes + residual sampling) or motion_gpt (dense, no residual sampling).
  io::Json model = {{"type", "smgpt"}, {"n_embd", 32}, {"n_head", 2}, {"n_layer_base", 1},
                    {"n_layer_head", 1}, {"vocab_up", 32}, {"vocab_down", 32}};
  io::Json data = {{"cache", synth_cache()}, {"pose_vqvae_run", runs.at("pose_vqvae_root")}};
  if (kind == "smgpt") {
    model["music_entry"] = "codes";
    model["res_sampling"] = true;
    data["m2c_run"] = runs.at("m2c");
  } else {
    model["music_entry"] = "dense";
    model["res_sampling"] = false;
    data["new_norm"] = kind == "motion_gpt_norm";
  }
  train["batch_size"] = 8;
  train["sampler"] = "shuffle";
  return {{"model", model}, {"data", data}, {"train", train}};
}

// Trains (once per process) the micro run `kind` and the runs it depends on; returns its dir.
inline std::string trained_run(const std::string& kind) {
  static std::map<std::string, std::string> runs;
  auto it = runs.find(kind);
  if (it != runs.end()) return it->second;
  if (kind == "pose_vqvae_root") trained_run("pose_vqvae");
  if (kind == "smgpt" || kind.rfind("motion_gpt", 0) == 0) {
    trained_run("pose_vqvae_root");
    if (kind == "smgpt") trained_run("m2c");
  }
  const std::string dir = scratch_dir("run_" + kind);
  train::train_run(train::run_config_from_json(micro_config(kind, runs)), dir, false);
  runs[kind] = dir;
  return dir;
}

}  // namespace m2c::testing
