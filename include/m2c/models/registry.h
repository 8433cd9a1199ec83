// The model registry (STYLE C11): the ONE list mapping a config's "type" string to its config
// struct and factory. Types: "pose_vqvae" (SepVQVAE / SepVQVAER), "m2c" (music VQ-VAE),
// "smgpt" (CrossCondGPT2 / SM-GPT). An unknown type is an error listing the known ones.
//
// A model config is a JSON object {"type": "<type>", <fields of that type's config struct>};
// unknown keys are errors naming the key and the allowed ones (io::from_json).
//
// Weights files (save_model / load_model_weights) are safetensors with PyTorch state-dict names
// and the metadata "m2c.model_type" and "m2c.model_config" (the resolved config JSON). Loading
// checks the type first (a checkpoint of another model type is one clear error), then every
// name and shape (strict). Training checkpoints written by optim::save_checkpoint are accepted
// too: their type is read from the metadata "config" (key "model.type" or "type").
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "m2c/io/config.h"
#include "m2c/models/gpt.h"
#include "m2c/models/m2c_vqvae.h"
#include "m2c/models/pose_vqvae.h"
#include "m2c/nn/module.h"

namespace m2c::models {

// The registered type names, in registry order.
std::vector<std::string> model_types();
// Throws "unknown model type 'x'; known: pose_vqvae, m2c, smgpt" for anything else.
void check_model_type(const std::string& type);

struct ModelConfig {
  std::string type;
  PoseVqvaeConfig pose_vqvae;
  M2cConfig m2c;
  GptConfig smgpt;
};
// {"type": ..., fields...} -> ModelConfig. `path` prefixes key names in errors ("model").
ModelConfig model_config_from_json(const io::Json& j, const std::string& path = "model");
io::Json model_config_to_json(const ModelConfig& c);
// Help text of the fields of `type`.
std::string model_config_help(const std::string& type);

// A model of any registered type: exactly one of the pointers is set.
struct Model {
  std::string type;
  std::unique_ptr<PoseVqvae> pose_vqvae;
  std::unique_ptr<M2cVqvae> m2c;
  std::unique_ptr<CrossCondGpt> smgpt;

  nn::ParamList params();  // every parameter and buffer, by state-dict name
  void train(bool on = true);
  void eval() { train(false); }
  // Training state that is not a parameter (the pose VQ-VAE's EMA statistics), keys without
  // "state."; and its restore (missing entries: codebooks restore()d).
  std::map<std::string, io::NdArray> extra_state() const;
  void load_extra_state(const std::map<std::string, io::NdArray>& st);
};

Model create_model(const ModelConfig& c, Rng& rng);

void save_model(const std::string& path, Model& m, const ModelConfig& c);
// Loads the weights of `path` into m (see the file comment). strict false allows missing names
// (e.g. a stage-1 pose VQ-VAE into a stage-2 model: decoders_root stays as initialised).
void load_model_weights(const std::string& path, Model& m, bool strict = true);
// The model type recorded in a weights/checkpoint file's metadata, or "" if none.
std::string file_model_type(const std::map<std::string, std::string>& metadata);

}  // namespace m2c::models
