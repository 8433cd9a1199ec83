// The model registry (STYLE C11): the single explicit list of model types, their configs and
// factories, plus type-checked weight files.
#include "m2c/models/registry.h"

#include "m2c/base/error.h"
#include "m2c/io/safetensors.h"
#include "m2c/nn/state_dict.h"

namespace m2c::models {

namespace {

struct Entry {
  const char* type;
  const char* summary;
};

// THE list of model types.
const std::vector<Entry>& registry() {
  static const std::vector<Entry> kEntries = {
      {"pose_vqvae", "Bailando's SepVQVAE (stage 1) / SepVQVAER root-velocity decoder (stage 2)"},
      {"m2c", "M2C music VQ-VAE: two 55-entry codebooks over the 438-d 7.5 fps feature"},
      {"smgpt", "CrossCondGPT2 / SM-GPT: dense or M2C-code music entry, optional residual sampling"},
  };
  return kEntries;
}

std::string known_types() {
  std::string s;
  for (const auto& e : registry()) s += (s.empty() ? "" : ", ") + std::string(e.type);
  return s;
}

}  // namespace

std::vector<std::string> model_types() {
  std::vector<std::string> out;
  for (const auto& e : registry()) out.emplace_back(e.type);
  return out;
}

void check_model_type(const std::string& type) {
  for (const auto& e : registry())
    if (type == e.type) return;
  throw io::ConfigError(str_cat("unknown model type '", type, "'; known: ", known_types()));
}

ModelConfig model_config_from_json(const io::Json& j, const std::string& path) {
  M2C_CHECK(j.is_object(), "config '", path, "' must be an object with a \"type\"");
  auto it = j.find("type");
  if (it == j.end() || !it->is_string())
    throw io::ConfigError(str_cat("config '", path, "' needs a string \"type\"; known: ", known_types()));
  ModelConfig c;
  c.type = it->get<std::string>();
  check_model_type(c.type);
  io::Json rest = j;
  rest.erase("type");
  if (c.type == "pose_vqvae") io::from_json(c.pose_vqvae, rest, path);
  if (c.type == "m2c") io::from_json(c.m2c, rest, path);
  if (c.type == "smgpt") io::from_json(c.smgpt, rest, path);
  return c;
}

io::Json model_config_to_json(const ModelConfig& c) {
  check_model_type(c.type);
  io::Json j = c.type == "pose_vqvae" ? io::to_json(c.pose_vqvae)
               : c.type == "m2c"      ? io::to_json(c.m2c)
                                      : io::to_json(c.smgpt);
  j["type"] = c.type;
  return j;
}

std::string model_config_help(const std::string& type) {
  check_model_type(type);
  if (type == "pose_vqvae") return io::config_help(PoseVqvaeConfig{});
  if (type == "m2c") return io::config_help(M2cConfig{});
  return io::config_help(GptConfig{});
}

Model create_model(const ModelConfig& c, Rng& rng) {
  check_model_type(c.type);
  Model m;
  m.type = c.type;
  if (c.type == "pose_vqvae") m.pose_vqvae = std::make_unique<PoseVqvae>(c.pose_vqvae, rng);
  if (c.type == "m2c") m.m2c = std::make_unique<M2cVqvae>(c.m2c, rng);
  if (c.type == "smgpt") m.smgpt = std::make_unique<CrossCondGpt>(c.smgpt, rng);
  return m;
}

nn::ParamList Model::params() {
  if (pose_vqvae) return nn::named_params(*pose_vqvae);
  if (m2c) return nn::named_params(*m2c);
  M2C_CHECK(smgpt, "Model: empty (no model of type '", type, "')");
  return nn::named_params(*smgpt);
}

void Model::train(bool on) {
  if (pose_vqvae) pose_vqvae->train(on);
  if (m2c) m2c->train(on);
  if (smgpt) smgpt->train(on);
}

std::map<std::string, io::NdArray> Model::extra_state() const {
  if (pose_vqvae) return pose_vqvae->ema_state();
  return {};
}

void Model::load_extra_state(const std::map<std::string, io::NdArray>& st) {
  if (pose_vqvae) pose_vqvae->load_ema_state(st);
}

std::string file_model_type(const std::map<std::string, std::string>& metadata) {
  auto it = metadata.find("m2c.model_type");
  if (it != metadata.end()) return it->second;
  it = metadata.find("config");
  if (it == metadata.end()) return "";
  io::Json j;
  try {
    j = io::Json::parse(it->second);
  } catch (const std::exception&) {
    return "";
  }
  if (j.is_object() && j.contains("model") && j["model"].is_object() && j["model"].contains("type") &&
      j["model"]["type"].is_string())
    return j["model"]["type"].get<std::string>();
  if (j.is_object() && j.contains("type") && j["type"].is_string()) return j["type"].get<std::string>();
  return "";
}

void save_model(const std::string& path, Model& m, const ModelConfig& c) {
  M2C_CHECK(c.type == m.type, "save_model: config type '", c.type, "' but model type '", m.type, "'");
  nn::save_weights(path, m.params(), {{"m2c.model_type", m.type}, {"m2c.model_config", model_config_to_json(c).dump()}});
}

void load_model_weights(const std::string& path, Model& m, bool strict) {
  const io::Safetensors st = io::read_safetensors(path);
  const std::string t = file_model_type(st.metadata);
  M2C_CHECK(t.empty() || t == m.type, "'", path, "' holds a '", t, "' model, expected '", m.type, "'");
  io::NameCheckOptions opt;
  opt.allow_missing = !strict;
  nn::load_state_dict(st.tensors, path, m.params(), opt);
  std::map<std::string, io::NdArray> extra;
  for (const auto& [n, a] : st.tensors)
    if (n.rfind("state.", 0) == 0) extra[n.substr(6)] = a;
  m.load_extra_state(extra);
}

}  // namespace m2c::models
