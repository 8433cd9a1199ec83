// Shared pipeline steps: a resumable training stage, generating a split, the evaluator's folders.
#include <filesystem>

#include "m2c/base/log.h"
#include "m2c/data/cache.h"
#include "m2c/generate/generate.h"
#include "m2c/io/file.h"
#include "m2c/io/npy.h"
#include "m2c/pipeline/pipeline.h"
#include "m2c/train/run.h"

namespace m2c::pipeline {
namespace fs = std::filesystem;

std::string resolve_config_path(const std::string& path) {
  if (io::file_exists(path) || fs::path(path).is_absolute()) return path;
  const std::string src = std::string(M2C_SOURCE_DIR) + "/" + path;
  return io::file_exists(src) || fs::is_directory(src) ? src : path;
}

std::string run_train_stage(const TrainStage& s, const std::string& upstream_key, bool* reused) {
  const train::RunConfig cfg = train::load_run_config(resolve_config_path(s.config), s.overrides);
  const io::Json resolved = train::run_config_to_json(cfg);
  const std::string key = digest(resolved.dump() + "|" + upstream_key);
  const std::string marker = s.run_dir + "/stage.json", started = s.run_dir + "/stage_started.json";
  const std::vector<std::string> outs = {train::checkpoint_path(s.run_dir), train::run_config_path(s.run_dir),
                                         train::metrics_path(s.run_dir)};
  if (reused) *reused = false;
  if (stage_done(marker, key, outs)) {
    if (reused) *reused = true;
    log_info("[", s.name, "] done earlier (", s.run_dir, "), reused");
    return key;
  }
  // A run killed mid-way resumes when it was started with the same key.
  bool resume = false;
  if (io::file_exists(started) && io::file_exists(train::checkpoint_path(s.run_dir))) {
    try {
      const io::Json j = io::parse_json_text(io::read_text_file(started), started);
      resume = j.value("key", "") == key;
    } catch (const Error&) {
      resume = false;
    }
  }
  io::make_dirs(s.run_dir);
  io::atomic_write_text(started, io::Json{{"key", key}}.dump() + "\n");
  log_info("[", s.name, "] training ", cfg.type(), " into ", s.run_dir, resume ? " (resuming)" : "");
  train::train_run(cfg, s.run_dir, resume);
  mark_stage_done(marker, key, outs);
  return key;
}

std::vector<std::string> generate_split(const std::string& smgpt_run, const std::string& cache_dir,
                                        const std::string& split, const std::string& out_dir, uint64_t seed,
                                        const std::string& upstream_key) {
  const data::Cache cache(cache_dir);
  const std::vector<std::string> seqs = cache.split(split);
  M2C_CHECK(!seqs.empty(), "generate: split '", split, "' of cache '", cache_dir, "' is empty");
  std::vector<std::string> outs;
  for (const auto& s : seqs) outs.push_back(out_dir + "/" + s + ".npy");
  const std::string key = digest(upstream_key + "|gen|" + split + "|" + std::to_string(seed));
  const std::string marker = out_dir + "/stage.json";
  if (stage_done(marker, key, outs)) {
    log_info("[generate] done earlier (", out_dir, "), reused");
    return seqs;
  }
  io::make_dirs(out_dir);
  const generate::Generator gen(smgpt_run);
  Progress bar("generate " + split, static_cast<int64_t>(seqs.size()));
  for (size_t i = 0; i < seqs.size(); ++i) {
    int64_t T7 = 0;
    const std::vector<float> music =
        train::read_music_features(cache_dir, cache.music_of(seqs[i]), gen.preset(), gen.n_feat(), &T7);
    const io::NdArray gt = io::read_npy(cache.joints_path(seqs[i]));
    generate::GenerateOptions o;
    o.seed = seed;
    o.seed_mode = "given";
    std::tie(o.seed_up, o.seed_down) = gen.gt_seed(gt.to_f32(), gt.shape[0]);
    const generate::Dance d = gen.generate(music, T7, o);
    io::write_npy_f32(outs[i], {d.frames, 24, 3}, d.joints.data());
    bar.update(static_cast<int64_t>(i + 1), seqs[i]);
  }
  bar.finish();
  mark_stage_done(marker, key, outs);
  return seqs;
}

namespace {
void link(const std::string& target, const std::string& at) {
  std::error_code ec;
  fs::remove(at, ec);
  fs::create_symlink(fs::absolute(target), at);
}
}  // namespace

EvalDirs make_eval_dirs(const std::string& cache_dir, const std::string& eval_dir) {
  const data::Cache cache(cache_dir);
  EvalDirs d{eval_dir + "/gt", eval_dir + "/music60"};
  io::make_dirs(d.gt);
  io::make_dirs(d.music);
  for (const auto& s : cache.split("gt")) link(cache.joints_path(s), d.gt + "/" + s + ".npy");
  for (const char* sp : {"gt", "test_set"})
    for (const auto& s : cache.split(sp))
      link(cache.music_path(cache.music_of(s), "bailando60"), d.music + "/" + s + ".npy");
  return d;
}

MetricSet evaluate_pred_dir(const std::string& pred_dir, const EvalDirs& d) {
  eval::EvalConfig ec;
  ec.gt_diversity = false;
  const eval::EvalResult r = eval::evaluate_dirs(pred_dir, d.gt, d.music, ec);
  MetricSet m{r.fid_k, r.fid_g, r.div_k, r.div_g, r.bas};
  return m;
}

}  // namespace m2c::pipeline
