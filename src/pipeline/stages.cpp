// Shared pipeline steps: a resumable training stage, generating a split, the evaluator's folders.
#include <algorithm>
#include <cmath>
#include <filesystem>

#include "m2c/base/log.h"
#include "m2c/data/cache.h"
#include "m2c/generate/generate.h"
#include "m2c/io/file.h"
#include "m2c/io/npy.h"
#include "m2c/io/safetensors.h"
#include "m2c/pipeline/pipeline.h"
#include "m2c/train/loop.h"
#include "m2c/train/run.h"

namespace m2c::pipeline {
namespace fs = std::filesystem;

std::string resolve_config_path(const std::string& path) {
  if (io::file_exists(path) || fs::path(path).is_absolute()) return path;
  const std::string src = std::string(M2C_SOURCE_DIR) + "/" + path;
  return io::file_exists(src) || fs::is_directory(src) ? src : path;
}

namespace {
std::vector<std::string> run_outputs(const std::string& run_dir) {
  return {train::checkpoint_path(run_dir), train::run_config_path(run_dir), train::metrics_path(run_dir)};
}

// The key of a resolved run config: its JSON, without train.precision when that is the default
// fp32 (so runs made before the key existed keep theirs).
std::string config_key(io::Json resolved, const std::string& upstream_key) {
  if (resolved.contains("train") && resolved["train"].value("precision", "fp32") == "fp32")
    resolved["train"].erase("precision");
  return digest(resolved.dump() + "|" + upstream_key);
}
}  // namespace

std::string train_stage_key(const TrainStage& s, const std::string& upstream_key) {
  const train::RunConfig cfg = train::load_run_config(resolve_config_path(s.config), s.overrides);
  return config_key(train::run_config_to_json(cfg), upstream_key);
}

std::string find_finished_run(const std::string& runs_dir, const std::string& key) {
  std::error_code ec;
  if (!fs::is_directory(runs_dir, ec)) return "";
  std::vector<std::string> dirs;
  for (const auto& e : fs::directory_iterator(runs_dir, ec))
    if (e.is_directory(ec)) dirs.push_back(e.path().string());
  std::sort(dirs.begin(), dirs.end());
  for (const auto& d : dirs)
    if (stage_done(d + "/stage.json", key, run_outputs(d))) return d;
  return "";
}

namespace {
// The finished run with this key that a stage training into run_dir reuses: run_dir itself, else
// a sibling folder (find_finished_run); "" when there is none.
std::string finished_run_for(const std::string& run_dir, const std::string& key) {
  if (stage_done(run_dir + "/stage.json", key, run_outputs(run_dir))) return run_dir;
  const fs::path parent = fs::path(run_dir).parent_path();
  return parent.empty() ? "" : find_finished_run(parent.string(), key);
}
}  // namespace

std::string finished_stage_run(const TrainStage& s, const std::string& upstream_key) {
  return finished_run_for(s.run_dir, train_stage_key(s, upstream_key));
}

void check_same_encoder(const std::string& from, const std::string& to) {
  const std::string a_path = train::resolve_checkpoint(from), b_path = train::resolve_checkpoint(to);
  const io::Safetensors a = io::read_safetensors(a_path), b = io::read_safetensors(b_path);
  int64_t n = 0;
  for (const auto& [name, t] : a.tensors) {
    if (name.rfind("state.", 0) == 0) continue;  // optimizer moments, EMA statistics, step, rng
    const auto it = b.tensors.find(name);
    M2C_CHECK(it != b.tensors.end(), "'", b_path, "' has no tensor '", name, "' of '", a_path, "'");
    M2C_CHECK(it->second.dtype == t.dtype && it->second.shape == t.shape && it->second.bytes == t.bytes,
              "'", name, "' differs between '", a_path, "' and '", b_path,
              "': the pose codes of the one are not the other's");
    ++n;
  }
  M2C_CHECK(n > 0, "'", a_path, "' holds no model tensor");
}

StageRun run_train_stage(const TrainStage& s, const std::string& upstream_key) {
  const train::RunConfig cfg = train::load_run_config(resolve_config_path(s.config), s.overrides);
  const io::Json resolved = train::run_config_to_json(cfg);
  StageRun r{config_key(resolved, upstream_key), s.run_dir, false};
  const std::string& key = r.key;
  const std::string marker = s.run_dir + "/stage.json", started = s.run_dir + "/stage_started.json";
  const std::vector<std::string> outs = run_outputs(s.run_dir);
  const std::string done = finished_run_for(s.run_dir, key);
  if (!done.empty()) {
    r.run_dir = done;
    r.reused = true;
    if (done == s.run_dir)
      log_info("[", s.name, "] done earlier (", s.run_dir, "), reused");
    else
      log_info("[", s.name, "] the same run (key ", key, ") is done in ", done, ", reused");
    return r;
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
  train::train_run(cfg, s.run_dir, resume, s.options);
  mark_stage_done(marker, key, outs);
  return r;
}

SynthData make_synth_data(const std::string& out, const data::SynthConfig& sc, int64_t seed) {
  SynthData d{out + "/corpus", out + "/cache", "", false, false};
  const std::string k_synth = digest(io::to_json(sc).dump() + "|" + std::to_string(seed));
  d.synth_reused = stage_done(out + "/stages/synth.json", k_synth, {d.corpus + "/synth_info.json"});
  if (!d.synth_reused) {
    const data::SynthSummary s = data::write_synth_corpus(d.corpus, sc, static_cast<uint64_t>(seed));
    log_info("SYNTHETIC corpus: ", s.songs, " songs, ", s.sequences, " sequences (train ", s.train, ", val ", s.val,
             ", test ", s.test, ")");
    mark_stage_done(out + "/stages/synth.json", k_synth, {d.corpus + "/synth_info.json"});
  }
  d.key = digest(k_synth + "|prepare");
  d.prepare_reused = stage_done(out + "/stages/prepare.json", d.key, {d.cache + "/manifest.json"});
  if (!d.prepare_reused) {
    const data::PrepareReport r = data::prepare_aistpp(d.corpus, "", d.cache, data::PrepareConfig{});
    M2C_CHECK(r.failed.empty(), "prepare failed for ", r.failed.size(), " entries, first: ", r.failed.front().first,
              ": ", r.failed.front().second);
    mark_stage_done(out + "/stages/prepare.json", d.key, {d.cache + "/manifest.json"});
  }
  return d;
}

std::string generated_codes_path(const std::string& out_dir, const std::string& seq) {
  return out_dir + "/codes/" + seq + ".npy";
}

std::vector<std::string> generate_split(const std::string& smgpt_run, const std::string& cache_dir,
                                        const std::string& split, const std::string& out_dir, uint64_t seed,
                                        const std::string& upstream_key, double temperature) {
  M2C_CHECK(temperature >= 0 && std::isfinite(temperature), "generate: temperature must be >= 0, got ", temperature);
  const data::Cache cache(cache_dir);
  const std::vector<std::string> seqs = cache.split(split);
  M2C_CHECK(!seqs.empty(), "generate: split '", split, "' of cache '", cache_dir, "' is empty");
  // The dances, then their codes (out_dir/codes/<seq>.npy, which the evaluator does not read).
  std::vector<std::string> outs;
  for (const auto& s : seqs) outs.push_back(out_dir + "/" + s + ".npy");
  for (const auto& s : seqs) outs.push_back(generated_codes_path(out_dir, s));
  // (greedy runs keep the key they had before sampling was an option)
  const std::string key = digest(upstream_key + "|gen|" + split + "|" + std::to_string(seed) +
                                 (temperature > 0 ? "|t=" + io::Json(temperature).dump() : ""));
  const std::string marker = out_dir + "/stage.json";
  if (stage_done(marker, key, outs)) {
    log_info("[generate] done earlier (", out_dir, "), reused");
    return seqs;
  }
  io::make_dirs(out_dir + "/codes");
  const generate::Generator gen(smgpt_run);
  Progress bar("generate " + split, static_cast<int64_t>(seqs.size()));
  for (size_t i = 0; i < seqs.size(); ++i) {
    int64_t T7 = 0;
    const std::vector<float> music =
        train::read_music_features(cache_dir, cache.music_of(seqs[i]), gen.preset(), gen.n_feat(), &T7);
    const io::NdArray gt = io::read_npy(cache.joints_path(seqs[i]));
    generate::GenerateOptions o;
    o.seed = seed;
    o.temperature = static_cast<float>(temperature);
    o.seed_mode = "given";
    std::tie(o.seed_up, o.seed_down) = gen.gt_seed(gt.to_f32(), gt.shape[0]);
    const generate::Dance d = gen.generate(music, T7, o);
    io::write_npy_f32(outs[i], {d.frames, 24, 3}, d.joints.data());
    generate::write_codes(generated_codes_path(out_dir, seqs[i]), d.up, d.down);
    bar.update(static_cast<int64_t>(i + 1), seqs[i]);
  }
  bar.finish();
  mark_stage_done(marker, key, outs);
  return seqs;
}

EvalDirs make_eval_dirs(const std::string& cache_dir, const std::string& eval_dir) {
  const data::Cache cache(cache_dir);
  EvalDirs d{eval_dir + "/gt", eval_dir + "/music60"};
  io::make_dirs(d.gt);
  io::make_dirs(d.music);
  for (const auto& s : cache.split("gt")) io::replace_symlink(cache.joints_path(s), d.gt + "/" + s + ".npy");
  for (const char* sp : {"gt", "test_set"})
    for (const auto& s : cache.split(sp))
      io::replace_symlink(cache.music_path(cache.music_of(s), "bailando60"), d.music + "/" + s + ".npy");
  return d;
}

MetricSet evaluate_pred_dir(const std::string& pred_dir, const EvalDirs& d) {
  eval::EvalConfig ec;
  ec.gt_diversity = false;
  const eval::EvalResult r = eval::evaluate_dirs(pred_dir, d.gt, d.music, ec);
  MetricSet m{r.fid_k, r.fid_g, r.div_k, r.div_g, r.bas, r.constant_gt_geometric};
  return m;
}

}  // namespace m2c::pipeline
