// Run configs, the resource check, frozen-model loading and the `m2c train` driver.
#include "m2c/train/run.h"

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <optional>
#include <sstream>

#include "m2c/base/log.h"
#include "m2c/base/parallel.h"
#include "m2c/data/cache.h"
#include "m2c/dist/comm.h"
#include "m2c/io/file.h"
#include "m2c/io/npy.h"

namespace m2c::train {

namespace {

const char* kTopKeys = "model, data, train";

void check_top_keys(const io::Json& j) {
  M2C_CHECK(j.is_object(), "run config must be a JSON object with model, data, train");
  for (auto it = j.begin(); it != j.end(); ++it) {
    const std::string& k = it.key();
    if (k != "model" && k != "data" && k != "train")
      throw io::ConfigError(str_cat("unknown key '", k, "' in the run config; allowed: ", kTopKeys));
  }
  if (!j.contains("model"))
    throw io::ConfigError(str_cat("run config needs a \"model\" section with a \"type\" (",
                                  "pose_vqvae, m2c, smgpt)"));
}

double physical_memory_bytes() {
  const long pages = sysconf(_SC_PHYS_PAGES), page = sysconf(_SC_PAGE_SIZE);
  if (pages <= 0 || page <= 0) return 8e9;
  return static_cast<double>(pages) * static_cast<double>(page);
}

// Parameter counts by formula (nothing allocated). conv(i, o, k) = i o k + o.
double conv_p(double i, double o, double k) { return i * o * k + o; }
double resnet_p(double w, int depth, float m_conv) {
  const double s = std::floor(m_conv * w);
  return depth * (conv_p(w, s, 3) + conv_p(s, w, 1));
}
double pose_half_p(const models::PoseVqvaeConfig& c, double ch, bool root) {
  const double w = c.width, e = c.emb_width, k = 2.0 * c.stride_t;
  double enc = 0, dec = 0;
  for (int i = 0; i < c.down_t; ++i) enc += conv_p(i == 0 ? ch : w, w, k) + resnet_p(w, c.depth, c.m_conv);
  enc += conv_p(w, e, 3);
  auto decoder = [&](double out) {
    double d = conv_p(e, w, 3);
    for (int i = 0; i < c.down_t; ++i)
      d += resnet_p(w, c.depth, c.m_conv) + conv_p(w, i == c.down_t - 1 ? e : w, k);
    return d + conv_p(e, out, 3);
  };
  dec = decoder(ch);
  if (root) dec += decoder(3);
  return enc + dec + static_cast<double>(c.l_bins) * e;
}
double pose_p(const models::PoseVqvaeConfig& c) {
  return pose_half_p(c, 45, false) + pose_half_p(c, 27, c.stage == 2);
}
double gpt_p(const models::GptConfig& c) {
  const double C = c.n_embd;
  double p = (c.vocab_up + c.vocab_down) * C + 3.0 * c.block_size * C;
  p += c.music_entry == "dense" ? conv_p(c.n_music, C, 1) : 2.0 * c.n_codes * C;
  if (c.music_entry == "codes" && c.codes_combine == "concat") p += conv_p(2 * C, C, 1);
  if (c.res_sampling) p += 2 * conv_p(C, C, 1) + conv_p(C, 2 * C, 1) + conv_p(2 * C, 2 * C, 1);
  const double block = 4 * conv_p(C, C, 1) + conv_p(C, 4 * C, 1) + conv_p(4 * C, C, 1) + 4 * C +
                       static_cast<double>(c.block_size) * c.block_size;  // + the attn.mask buffer
  p += (c.n_layer_base + c.n_layer_head) * block + 2 * C + C * (c.vocab_up + c.vocab_down);
  return p;
}
double m2c_p(const models::M2cConfig& c) {
  const double w = c.width;
  return conv_p(c.n_feat, w, 3) + resnet_p(w, c.depth, c.m_conv) + 2 * conv_p(w, c.code_dim, 3) +
         2.0 * c.n_codes * c.code_dim + conv_p(2.0 * c.code_dim, w, 3) +
         resnet_p(w, c.depth, c.m_conv) + conv_p(w, c.n_feat, 3) + 2.0 * c.n_feat;
}

}  // namespace

// ---- configs ----

RunConfig run_config_from_json(const io::Json& j) {
  check_top_keys(j);
  RunConfig c;
  c.model = models::model_config_from_json(j.at("model"), "model");
  const io::Json data = j.contains("data") ? j.at("data") : io::Json::object();
  if (c.type() == "pose_vqvae") {
    if (c.model.pose_vqvae.stage == 2) c.pose_data.windows.stride = 8;  // Bailando's move_train
    io::from_json(c.pose_data, data, "data");
  } else if (c.type() == "m2c") {
    io::from_json(c.m2c_data, data, "data");
  } else {
    io::from_json(c.gpt_data, data, "data");
  }
  const io::Json tr = j.contains("train") ? j.at("train") : io::Json::object();
  io::from_json(c.train, tr, "train");
  return c;
}

io::Json run_config_to_json(const RunConfig& c) {
  io::Json j;
  j["model"] = models::model_config_to_json(c.model);
  if (c.type() == "pose_vqvae") j["data"] = io::to_json(c.pose_data);
  else if (c.type() == "m2c") j["data"] = io::to_json(c.m2c_data);
  else j["data"] = io::to_json(c.gpt_data);
  j["train"] = io::to_json(c.train);
  return j;
}

const std::vector<std::string>& run_config_path_keys() {
  static const std::vector<std::string> k = {"data.cache", "data.pose_vqvae_run", "data.m2c_run",
                                             "train.init_from"};
  return k;
}

io::Json run_config_json_for_dir(const RunConfig& c, const std::string& run_dir) {
  namespace fs = std::filesystem;
  io::Json j = run_config_to_json(c);
  const fs::path base = fs::absolute(run_dir).lexically_normal();
  for (const auto& key : run_config_path_keys()) {
    const size_t dot = key.find('.');
    io::Json& sec = j[key.substr(0, dot)];
    const std::string field = key.substr(dot + 1);
    if (!sec.is_object() || !sec.contains(field) || !sec[field].is_string()) continue;
    const std::string p = sec[field].get<std::string>();
    if (p.empty()) continue;
    const fs::path rel = fs::absolute(p).lexically_normal().lexically_relative(base);
    if (!rel.empty()) sec[field] = rel.string();
  }
  return j;
}

void write_run_dir_config(const RunConfig& c, const std::string& run_dir) {
  io::atomic_write_text(run_config_path(run_dir), run_config_json_for_dir(c, run_dir).dump(2) + "\n");
}

RunConfig load_run_config(const std::string& path, const std::vector<std::string>& overrides) {
  io::Json j = io::load_config_file(path, run_config_path_keys());
  for (const auto& o : overrides) io::apply_override(j, o);
  try {
    return run_config_from_json(j);
  } catch (const io::ConfigError& e) {
    throw io::ConfigError(str_cat("'", path, "': ", e.what()));
  }
}

RunConfig load_run_dir_config(const std::string& run_dir) {
  const std::string p = run_config_path(run_dir);
  M2C_CHECK(io::file_exists(p), "'", run_dir, "' is not a run directory (no config.json)");
  io::Json j = io::parse_json_text(io::read_text_file(p), p);
  io::rebase_json_paths(j, run_config_path_keys(), run_dir);
  try {
    return run_config_from_json(j);
  } catch (const io::ConfigError& e) {
    throw io::ConfigError(str_cat("'", p, "': ", e.what()));
  }
}

std::string run_config_help(const std::string& type) {
  models::check_model_type(type);
  std::ostringstream os;
  os << "model (type " << type << "):\n" << models::model_config_help(type) << "data:\n";
  if (type == "pose_vqvae") os << io::config_help(PoseDataConfig{});
  else if (type == "m2c") os << io::config_help(M2cDataConfig{});
  else os << io::config_help(GptDataConfig{});
  os << "train:\n" << io::config_help(LoopConfig{});
  return os.str();
}

// ---- resources ----

std::string ResourceEstimate::str() const {
  std::ostringstream os;
  os.precision(3);
  os << params / 1e6 << " M params";
  if (frozen_params) os << " (+ " << frozen_params / 1e6 << " M frozen)";
  os << ", ~" << bytes_total() / 1e9 << " GB (state " << bytes_state / 1e9 << " GB, activations "
     << bytes_activations / 1e9 << " GB)";
  return os.str();
}

ResourceEstimate estimate_resources(const RunConfig& c) {
  ResourceEstimate r;
  const double B = c.train.batch_size;
  double act_floats = 0, params = 0, frozen = 0;
  if (c.type() == "pose_vqvae") {
    const auto& m = c.model.pose_vqvae;
    params = pose_p(m);
    const double T = static_cast<double>(c.pose_data.windows.window);
    double levels = 0;
    for (int l = 0; l <= m.down_t; ++l) levels += std::pow(0.5, l);
    // both halves, encoder + decoder, each level ~ (2 + 4 depth) tensors of (B, W, T / 2^l)
    act_floats = 2 * 2 * B * T * m.width * levels * (2 + 4 * m.depth);
  } else if (c.type() == "m2c") {
    const auto& m = c.model.m2c;
    params = m2c_p(m);
    act_floats = 2 * B * m.window * m.width * (2 + 4 * m.depth) + 4 * B * m.window * m.n_feat;
  } else {
    const auto& g = c.model.smgpt;
    params = gpt_p(g);
    const double L = 3.0 * g.block_size, C = g.n_embd;
    const double per_block = B * L * C * 16 + 3 * B * g.n_head * L * L;
    act_floats = (g.n_layer_base + g.n_layer_head) * per_block +
                 3 * B * g.block_size * (g.vocab_up + g.vocab_down) + B * L * C * 4;
    auto frozen_of = [&](const std::string& run) -> double {
      if (run.empty() || !io::file_exists(run_config_path(run))) return 0;
      try {
        RunConfig f = load_run_dir_config(run);
        if (f.type() == "pose_vqvae") return pose_p(f.model.pose_vqvae);
        if (f.type() == "m2c") return m2c_p(f.model.m2c);
      } catch (const Error&) {
      }
      return 0;
    };
    frozen = frozen_of(c.gpt_data.pose_vqvae_run);
    if (g.music_entry == "codes") frozen += frozen_of(c.gpt_data.m2c_run);
  }
  r.params = static_cast<int64_t>(params);
  r.frozen_params = static_cast<int64_t>(frozen);
  r.bytes_state = 4.0 * (4 * params + frozen);  // weight, grad, 2 Adam moments
  r.bytes_activations = 4.0 * 2 * act_floats;   // values + their grads
  return r;
}

void check_resources(const RunConfig& c) {
  const ResourceEstimate e = estimate_resources(c);
  const double limit =
      c.train.max_memory_gb > 0 ? c.train.max_memory_gb * 1e9 : 0.9 * physical_memory_bytes();
  M2C_CHECK(e.bytes_total() <= limit, "config needs an estimated ", e.str(), ", above the limit of ",
            limit / 1e9, " GB (train.max_memory_gb; 0 = 90% of RAM): reduce model width/layers or "
            "train.batch_size");
  log_info("train ", c.type(), ": ", e.str());
}

// ---- shared with generate ----

std::vector<float> read_music_features(const std::string& cache_dir, const std::string& music_id,
                                       const std::string& preset, int64_t n_feat, int64_t* frames) {
  data::Cache cache(cache_dir);
  const io::Json& m = cache.manifest();
  if (!m.contains("presets") || !m["presets"].is_object() || !m["presets"].contains(preset)) {
    std::string have;
    if (m.contains("presets") && m["presets"].is_object())
      for (auto it = m["presets"].begin(); it != m["presets"].end(); ++it)
        have += (have.empty() ? "" : ", ") + it.key();
    M2C_FAIL("cache '", cache_dir, "' was built with feature presets [", have, "]; this run needs '",
             preset, "' (re-run m2c prepare with it)");
  }
  const std::string p = cache.music_path(music_id, preset);
  io::NdArray a = io::read_npy(p);
  M2C_CHECK(a.ndim() == 2 && a.shape[1] == n_feat && a.shape[0] >= 1, "'", p, "': expected (T, ",
            n_feat, ") music features (preset ", preset, "), got ", a.shape_str());
  *frames = a.shape[0];
  return a.to_f32();
}

models::Model load_trained_model(const std::string& run_dir, const std::string& want_type,
                                 RunConfig* cfg_out) {
  M2C_CHECK(!run_dir.empty(), "no ", want_type, " run given (set the run directory)");
  RunConfig c = load_run_dir_config(run_dir);
  M2C_CHECK(c.type() == want_type, "run '", run_dir, "' is a ", c.type(), " run; expected a ",
            want_type, " run");
  const std::string ck = resolve_checkpoint(run_dir);
  Rng rng(0);
  models::Model m = models::create_model(c.model, rng);
  models::load_model_weights(ck, m, true);
  m.load_extra_state({});
  m.eval();
  if (cfg_out) *cfg_out = c;
  return m;
}

// ---- the driver ----

namespace {

TrainRunResult train_run_on(const RunConfig& c, const std::string& run_dir, bool resume,
                            const TrainRunOptions& opts, dist::Comm& comm) {
  check_resources(c);
  if (c.train.threads > 0) set_num_threads(c.train.threads);
  const bool root = comm.is_root();
  if (root) io::make_dirs(run_dir);
  // One trainer per run folder: a second process (or thread) training into it stops here.
  std::optional<io::FileLock> lock;
  if (root) lock.emplace(run_dir + "/.train.lock", "run folder '" + run_dir + "'");
  const io::Json resolved = run_config_to_json(c);
  if (!resume && root) write_run_dir_config(c, run_dir);
  std::unique_ptr<Task> task = make_task(c, resume, opts);
  TrainRunResult r;
  r.run_dir = run_dir;
  r.loop = run_loop(*task, c.train, resolved, run_dir, resume, &comm);
  if (resume && root && !r.loop.already_complete) write_run_dir_config(c, run_dir);
  return r;
}

}  // namespace

TrainRunResult train_run(const RunConfig& c, const std::string& run_dir, bool resume,
                         const TrainRunOptions& opts) {
  dist::Comm& comm = dist::world();
  if (comm.size() == 1) return train_run_on(c, run_dir, resume, opts, comm);
  // Data parallel: rank 0 alone logs, shows progress and prints; an error on any rank ends all
  // of them (the others may be waiting in a collective).
  if (!comm.is_root()) {
    set_log_level(LogLevel::kError);
    if (!std::freopen("/dev/null", "w", stdout)) log_warn("rank ", comm.rank(), ": cannot silence stdout");
  }
  try {
    return train_run_on(c, run_dir, resume, opts, comm);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error%s: %s\n",
                 comm.is_root() ? "" : str_cat(" (rank ", comm.rank(), ")").c_str(), e.what());
    comm.abort(1);
  }
  return {};  // not reached: abort ends the process
}

}  // namespace m2c::train
