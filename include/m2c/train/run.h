// `m2c train`: run configs, the per-type tasks (pose VQ-VAE stages 1-2, M2C, SM-GPT / Motion GPT)
// on the cache of `m2c prepare`, and the resource check.
//
// A run config (JSON, "extends" allowed, every key strict):
//   {"model": {"type": "pose_vqvae" | "m2c" | "smgpt", <that type's model fields>},
//    "data":  {<the data fields of that type, below>},
//    "train": {<LoopConfig fields: epochs, batch_size, sampler, optim, schedule, ...>}}
// The resolved config (every field) is written to RUN_DIR/config.json and into each checkpoint.
//
// Data per type (REFERENCE §1.4-1.5, §3.2):
//   pose_vqvae: 240-frame windows of the train motions with stride 40 (stage 1) / 8 (stage 2),
//     root dims zeroed (stage 1) or the root velocity (stage 2); RandomSampler with replacement.
//   m2c: 30-frame windows (stride data.stride) of the 7.5 fps features of the train songs, each
//     song once; the new-norm statistics are computed from the train songs and stored.
//   smgpt: Bailando's GPT windows (dance 240 frames at 60 fps, music 30 frames at 7.5 fps, stride
//     8, the start-bound quirk behind data.windows.reference_start_bound); the frozen pose VQ-VAE
//     of data.pose_vqvae_run encodes each dance window into 30 up + 30 down codes; the music entry
//     reads the raw (or, data.new_norm, z-scored) features, or the M2C codes of data.m2c_run
//     (extracted per whole song); input codes[0:29], targets codes[1:30], music[1:30].
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "m2c/io/config.h"
#include "m2c/models/registry.h"
#include "m2c/motion/representation.h"
#include "m2c/train/loop.h"

namespace m2c::train {

// Where a split's data come from (every data section has these three fields).
struct SplitSource {
  std::string cache = "data/cache";
  std::string train_split = "train";    // crossmodal_train minus the ignore list
  std::string val_split = "test_set";   // crossmodal_test + crossmodal_val (Bailando's 40)
};
template <class V>
void source_fields(V& v, SplitSource& s) {
  v(s.cache, "cache", "", "cache directory written by m2c prepare");
  v(s.train_split, "train_split", "{train,val,test,test_set,gt}", "split to train on");
  v(s.val_split, "val_split", "{train,val,test,test_set,gt,none}",
    "split of the per-epoch validation loss (none: no validation)");
}

struct PoseDataConfig {
  SplitSource source;
  motion::WindowConfig windows;  // 240 / 40 (stage 1), 240 / 8 (stage 2)
  template <class V>
  void fields(V& v) {
    source_fields(v, source);
    v(windows, "windows", "", "training windows (60 fps frames)");
  }
};

struct M2cDataConfig {
  SplitSource source;
  std::string preset = "bailando7.5";
  int stride = 1;  // window stride in 7.5 fps frames
  template <class V>
  void fields(V& v) {
    source_fields(v, source);
    v(preset, "preset", "{bailando7.5,bailando60}", "music feature preset of the cache");
    v(stride, "stride", "[1,inf)", "window stride in music frames (windows are model.window long)");
  }
};

struct GptDataConfig {
  SplitSource source;
  std::string preset = "bailando7.5";
  motion::GptWindowConfig windows;
  std::string pose_vqvae_run;  // required: the frozen pose VQ-VAE (stage 2) run dir
  std::string m2c_run;         // required with model.music_entry "codes"
  bool new_norm = false;       // dense entry: z-score the features with train-split statistics
  float norm_min_std = 1e-6f;
  float code_noise = 0.f;      // training only: P(an input pose code is replaced by a random one)
  template <class V>
  void fields(V& v) {
    source_fields(v, source);
    v(preset, "preset", "{bailando7.5,bailando60}", "music feature preset of the cache");
    v(windows, "windows", "", "GPT windows (Bailando's, with the start-bound quirk flag)");
    v(pose_vqvae_run, "pose_vqvae_run", "", "run dir of the frozen pose VQ-VAE that makes the pose codes");
    v(m2c_run, "m2c_run", "", "run dir of the frozen M2C (music_entry codes)");
    v(new_norm, "new_norm", "", "dense music entry: z-score features by the train split (paper eq. 1)");
    v(norm_min_std, "norm_min_std", "(0,inf)", "floor of a dimension's std for new_norm");
    v(code_noise, "code_noise", "[0,1)",
      "training only: each input up/down pose code (not the targets) is replaced by a uniformly random "
      "code with this probability (word dropout; 0: Bailando)");
  }
};

// The parsed run config.
struct RunConfig {
  models::ModelConfig model;
  PoseDataConfig pose_data;
  M2cDataConfig m2c_data;
  GptDataConfig gpt_data;
  LoopConfig train;
  const std::string& type() const { return model.type; }
};

// Parses a run config JSON (strict: unknown keys at any level are errors naming them).
RunConfig run_config_from_json(const io::Json& j);

// Run folders that can move (DESIGN §2): the fields that hold paths, data.cache,
// data.pose_vqvae_run, data.m2c_run and train.init_from. A relative path in a config file
// resolves against the folder holding that file (each file of an "extends" chain against its
// own); --set values against the working directory. RUN_DIR/config.json records them relative
// to RUN_DIR, so a whole runs/ tree (with the cache, when it is inside) can be moved or copied.
const std::vector<std::string>& run_config_path_keys();
// The resolved JSON with every relative-or-absolute path field written relative to `run_dir`.
io::Json run_config_json_for_dir(const RunConfig& c, const std::string& run_dir);
// Writes RUN_DIR/config.json (run_config_json_for_dir), atomically.
void write_run_dir_config(const RunConfig& c, const std::string& run_dir);
// The fully resolved JSON of a run config (every field).
io::Json run_config_to_json(const RunConfig& c);
// load_config_file(path) + each "a.b=v" override + parse. Errors name the file / key.
RunConfig load_run_config(const std::string& path, const std::vector<std::string>& overrides);
// Loads RUN_DIR/config.json (the resolved config of a run); its relative paths resolve against
// RUN_DIR (the result holds them joined onto run_dir).
RunConfig load_run_dir_config(const std::string& run_dir);
// Help text of the data + train sections of a type.
std::string run_config_help(const std::string& type);

// ---- resource check ----
struct ResourceEstimate {
  int64_t params = 0;            // trainable + buffers of the trained model
  int64_t frozen_params = 0;     // frozen models loaded next to it (smgpt)
  double bytes_state = 0;        // weights + grads + Adam moments
  double bytes_activations = 0;  // one training step, rough upper estimate
  double bytes_total() const { return bytes_state + bytes_activations; }
  std::string str() const;
};
// From the config alone (nothing allocated).
ResourceEstimate estimate_resources(const RunConfig& c);
// Throws when the estimate exceeds train.max_memory_gb (0: 90% of physical memory), naming the
// estimate and the limit.
void check_resources(const RunConfig& c);

// What a run may be given besides its config: nothing here changes what it trains, so none of it
// is in the run's config or stage key.
struct TrainRunOptions {
  // smgpt: the run whose pose VQ-VAE encodes the training windows, instead of data.pose_vqvae_run.
  // Only for a run whose encoder and codebook are bit for bit data.pose_vqvae_run's: the stage-1
  // run that stage 2 was trained from (stage 2 freezes both), before stage 2 has finished. The
  // codes, and so the trained GPT, are then the same; the caller checks the weights once both
  // exist (pipeline::check_same_encoder; m2c demo trains SM-GPT beside stage 2 this way).
  std::string pose_codes_run;
};

// Builds the task of c.type() (loads the cache and frozen models). `resume` skips init_from.
std::unique_ptr<Task> make_task(const RunConfig& c, bool resume, const TrainRunOptions& opts = {});

struct TrainRunResult {
  LoopResult loop;
  std::string run_dir;
};
// The whole of `m2c train`: resource check, RUN_DIR/config.json, the task, the loop.
TrainRunResult train_run(const RunConfig& c, const std::string& run_dir, bool resume,
                         const TrainRunOptions& opts = {});

// ---- shared with generate ----
// The music feature array of a cache entry (T, n_feat), float32; checks the preset is in the
// manifest ("cache built with another feature preset" is an error naming both).
std::vector<float> read_music_features(const std::string& cache_dir, const std::string& music_id,
                                       const std::string& preset, int64_t n_feat, int64_t* frames);
// Loads a trained model of `want_type` from a run dir (config.json + checkpoint.safetensors),
// eval mode; the type is checked before anything is allocated.
models::Model load_trained_model(const std::string& run_dir, const std::string& want_type,
                                 RunConfig* cfg_out = nullptr);

}  // namespace m2c::train
