// `m2c prepare`: AIST++ or Bailando-JSON sources to the cache (joints + per-song features), with
// per-sequence failure reports, reuse of valid entries and a parallel, progress-reporting song loop.
#include "m2c/data/cache.h"

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <map>
#include <mutex>
#include <set>

#include "m2c/audio/features.h"
#include "m2c/base/error.h"
#include "m2c/base/log.h"
#include "m2c/base/parallel.h"
#include "m2c/data/aist.h"
#include "m2c/io/file.h"
#include "m2c/io/npy.h"

namespace m2c::data {

namespace fs = std::filesystem;
using io::Json;

namespace {

constexpr int kManifestVersion = 1;

// (size, mtime) of a source file, to decide whether a cache entry is still valid.
Json source_stamp(const std::string& path) {
  std::error_code ec;
  const auto size = fs::file_size(path, ec);
  if (ec) return Json();
  const auto mtime = fs::last_write_time(path, ec);
  if (ec) return Json();
  return Json{{"path", fs::absolute(path).lexically_normal().string()},
              {"size", static_cast<int64_t>(size)},
              {"mtime", static_cast<int64_t>(mtime.time_since_epoch().count())}};
}

// True when `npy` parses and has `cols` columns (and, for joints, (T, 24, 3)).
bool output_ok(const std::string& npy, const std::vector<int64_t>& tail) {
  if (!io::file_exists(npy)) return false;
  try {
    const io::NdArray a = io::read_npy(npy);
    if (a.dtype != io::DType::kF32 || a.ndim() != static_cast<int>(tail.size()) + 1 || a.shape[0] < 1)
      return false;
    for (size_t k = 0; k < tail.size(); ++k)
      if (a.shape[k + 1] != tail[k]) return false;
    return true;
  } catch (const Error&) {
    return false;
  }
}

Json previous_manifest(const std::string& cache, bool reuse) {
  const std::string p = cache + "/manifest.json";
  if (!reuse || !io::file_exists(p)) return Json::object();
  try {
    Json j = Json::parse(io::read_text_file(p));
    if (j.is_object() && j.value("version", 0) == kManifestVersion) return j;
  } catch (const std::exception&) {
  }
  log_warn("ignoring unreadable previous manifest '", p, "'");
  return Json::object();
}

bool same_stamp(const Json& prev, const Json& stamp) {
  return !stamp.is_null() && prev.is_object() && prev.contains("source") && prev["source"] == stamp;
}

void write_joints(const std::string& path, const std::vector<double>& joints, int64_t T) {
  std::vector<float> f(joints.begin(), joints.end());
  io::write_npy_f32(path, {T, 24, 3}, f.data());
}

struct Job {
  std::string name;
  std::string error;
  Json entry;
  bool reused = false;
};

// Runs fn(i) for i in [0, n) in parallel with a progress bar; fn must write only its own slot.
template <class F>
void parallel_progress(const std::string& label, int64_t n, F fn) {
  if (n == 0) return;
  Progress bar(label, n);
  std::mutex mu;
  int64_t done = 0;
  M2C_PARALLEL_FOR_DYNAMIC
  for (int64_t i = 0; i < n; ++i) {
    fn(i);
    std::lock_guard<std::mutex> lock(mu);
    bar.update(++done);
  }
  bar.finish();
}

std::string feature_name_ok(const std::string& preset) {
  const auto names = audio::feature_preset_names();
  M2C_CHECK(std::find(names.begin(), names.end(), preset) != names.end(), "unknown feature preset '",
            preset, "'");
  return preset;
}

Json preset_json(const std::string& preset) { return io::to_json(audio::feature_preset(preset)); }

std::vector<std::string> sorted_files(const std::string& dir, const std::string& suffix,
                                      const std::string& what) {
  M2C_CHECK(fs::is_directory(dir), "missing ", what, " folder '", dir, "'");
  std::vector<std::string> out;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string n = e.path().filename().string();
    if (e.is_regular_file() && n.size() > suffix.size() &&
        n.compare(n.size() - suffix.size(), suffix.size(), suffix) == 0)
      out.push_back(n.substr(0, n.size() - suffix.size()));
  }
  std::sort(out.begin(), out.end());
  return out;
}

// Finishes a run: splits restricted to prepared sequences, failures, manifest on disk.
PrepareReport finish(const std::string& cache, Json m, const std::vector<Job>& seqs,
                     const std::vector<Job>& songs,
                     std::vector<std::pair<std::string, std::string>> failed,
                     const std::map<std::string, std::vector<std::string>>& lists,
                     const std::vector<std::string>& ignore, double t0_s) {
  PrepareReport r;
  std::set<std::string> bad_music;
  for (const auto& s : songs) {
    if (!s.error.empty()) {
      failed.emplace_back(s.name, s.error);
      bad_music.insert(s.name);
    } else {
      ++r.songs;
      r.songs_reused += s.reused;
      m["music"][s.name] = s.entry;
    }
  }
  std::set<std::string> ok;
  for (const auto& s : seqs) {
    if (!s.error.empty()) {
      failed.emplace_back(s.name, s.error);
      continue;
    }
    const std::string music = s.entry["music"];
    if (bad_music.count(music)) {
      failed.emplace_back(s.name, str_cat("its music '", music, "' failed (see that entry)"));
      continue;
    }
    ok.insert(s.name);
    ++r.sequences;
    r.sequences_reused += s.reused;
    m["sequences"][s.name] = s.entry;
  }
  Json splits = Json::object();
  std::set<std::string> ign(ignore.begin(), ignore.end());
  for (const auto& [k, names] : lists) {
    Json a = Json::array();
    for (const auto& n : names)
      if (ok.count(n) && !(k == "train" && ign.count(n))) a.push_back(n);
    splits[k] = a;
  }
  Json ts = splits.value("test", Json::array());
  for (const auto& n : splits.value("val", Json::array())) ts.push_back(n);
  splits["test_set"] = ts;
  Json gt = Json::array();
  for (const auto& n : ok)
    if (!ign.count(n)) gt.push_back(n);
  splits["gt"] = gt;
  splits["ignore"] = ignore;
  m["splits"] = splits;
  m["failed"] = Json::array();
  for (const auto& [n, e] : failed) m["failed"].push_back({{"name", n}, {"error", e}});
  io::atomic_write_text(cache + "/manifest.json", m.dump(1) + "\n");
  r.failed = std::move(failed);
  r.seconds = t0_s;
  return r;
}

double since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

Json base_manifest(const std::string& kind, const std::string& root, const PrepareConfig& cfg) {
  Json m;
  m["version"] = kManifestVersion;
  m["m2c_version"] = M2C_VERSION;
  m["source"] = {{"kind", kind}, {"root", fs::absolute(root).lexically_normal().string()}};
  m["synthetic"] = io::file_exists(root + "/synth_info.json");
  m["fps"] = 60;
  m["presets"] = Json::object();
  if (cfg.music)
    for (const auto& p : cfg.presets) m["presets"][feature_name_ok(p)] = preset_json(p);
  m["sequences"] = Json::object();
  m["music"] = Json::object();
  return m;
}

}  // namespace

PrepareReport prepare_aistpp(const std::string& root, const std::string& music_dir_in,
                             const std::string& cache, const PrepareConfig& cfg) {
  const auto t0 = std::chrono::steady_clock::now();
  const AistSplits splits = read_aist_splits(root);
  const std::vector<std::string> present = sorted_files(root + "/motions", ".pkl", "AIST++ motions");
  const std::string music_dir = music_dir_in.empty() ? root + "/all_musics" : music_dir_in;
  io::make_dirs(cache + "/motions");
  io::make_dirs(cache + "/music");
  const Json prev = previous_manifest(cache, cfg.reuse);
  Json m = base_manifest("aistpp", root, cfg);
  m["source"]["music"] = fs::absolute(music_dir).lexically_normal().string();

  std::vector<std::pair<std::string, std::string>> failed;
  const std::set<std::string> have(present.begin(), present.end());
  const std::map<std::string, std::vector<std::string>> lists = {
      {"train", splits.train_all}, {"val", splits.val}, {"test", splits.test}};
  for (const auto& [which, names] : lists)
    for (const auto& n : names)
      if (!have.count(n))
        failed.emplace_back(n, str_cat("listed in crossmodal_", which, ".txt but '", root,
                                       "/motions/", n, ".pkl' is missing"));

  // Motions: pickle -> FK -> joints.
  std::vector<Job> seqs(present.size());
  parallel_progress("prepare motions", static_cast<int64_t>(present.size()), [&](int64_t i) {
    Job& j = seqs[static_cast<size_t>(i)];
    j.name = present[static_cast<size_t>(i)];
    const std::string src = root + "/motions/" + j.name + ".pkl";
    const std::string out = cache + "/motions/" + j.name + ".joints.npy";
    try {
      const std::string music = music_id_of(j.name);
      j.entry = {{"genre", genre_of(j.name)}, {"music", music},
                 {"joints", "motions/" + j.name + ".joints.npy"}, {"source", source_stamp(src)}};
      const Json* p = prev.contains("sequences") && prev["sequences"].contains(j.name)
                          ? &prev["sequences"][j.name] : nullptr;
      if (p && same_stamp(*p, j.entry["source"]) && output_ok(out, {24, 3})) {
        j.entry["frames"] = (*p)["frames"];
        j.reused = true;
        return;
      }
      const AistMotion mo = read_aist_motion(src);
      write_joints(out, aist_motion_joints(mo), mo.frames);
      j.entry["frames"] = mo.frames;
    } catch (const std::exception& e) {
      j.error = e.what();
    }
  });

  // Songs referenced by a prepared motion, each once, in parallel.
  std::set<std::string> ids;
  for (const auto& s : seqs)
    if (s.error.empty()) ids.insert(s.entry["music"].get<std::string>());
  std::vector<std::string> id_list(ids.begin(), ids.end());
  std::vector<Job> songs(cfg.music ? id_list.size() : 0);
  parallel_progress("prepare music", static_cast<int64_t>(songs.size()), [&](int64_t i) {
    Job& j = songs[static_cast<size_t>(i)];
    j.name = id_list[static_cast<size_t>(i)];
    const std::string src = music_dir + "/" + j.name + ".wav";
    try {
      M2C_CHECK(io::file_exists(src), "music file '", src, "' is missing");
      j.entry = {{"source", source_stamp(src)}, {"features", Json::object()}};
      const Json* p = prev.contains("music") && prev["music"].contains(j.name) ? &prev["music"][j.name] : nullptr;
      bool all_reused = true;
      for (const auto& preset : cfg.presets) {
        const std::string rel = "music/" + j.name + "." + preset + ".npy";
        const Json pj = preset_json(preset);
        if (p && same_stamp(*p, j.entry["source"]) && (*p)["features"].contains(preset) &&
            (*p)["features"][preset]["config"] == pj && output_ok(cache + "/" + rel, {438})) {
          j.entry["features"][preset] = (*p)["features"][preset];
          continue;
        }
        all_reused = false;
        const audio::Features f = audio::extract_features_file(src, audio::feature_preset(preset));
        const std::vector<float> x = f.concat();
        io::write_npy_f32(cache + "/" + rel, {f.n_frames, f.dims()}, x.data());
        j.entry["features"][preset] = {{"path", rel}, {"frames", f.n_frames}, {"tempo", f.tempo},
                                       {"config", pj}};
      }
      j.reused = all_reused;
    } catch (const std::exception& e) {
      j.error = e.what();
    }
  });
  return finish(cache, std::move(m), seqs, songs, std::move(failed), lists, splits.ignore, since(t0));
}

PrepareReport prepare_bailando_json(const std::string& root, const std::string& cache,
                                    const PrepareConfig& cfg) {
  const auto t0 = std::chrono::steady_clock::now();
  const std::string train_dir = root + "/aistpp_train_wav", test_dir = root + "/aistpp_test_full_wav";
  const std::string m75_dir = root + "/aistpp_music_feat_7.5fps";
  const auto train = sorted_files(train_dir, ".json", "Bailando train JSON");
  const auto test = sorted_files(test_dir, ".json", "Bailando test JSON");
  io::make_dirs(cache + "/motions");
  io::make_dirs(cache + "/music");
  const Json prev = previous_manifest(cache, cfg.reuse);
  Json m = base_manifest("bailando_json", root, cfg);

  struct Src {
    std::string name, path;
    bool is_test;
  };
  std::vector<Src> srcs;
  for (const auto& n : train) srcs.push_back({n, train_dir + "/" + n + ".json", false});
  for (const auto& n : test) srcs.push_back({n, test_dir + "/" + n + ".json", true});
  std::vector<Job> seqs(srcs.size());
  std::vector<int64_t> music_frames(srcs.size(), 0);
  parallel_progress("prepare json", static_cast<int64_t>(srcs.size()), [&](int64_t i) {
    const Src& s = srcs[static_cast<size_t>(i)];
    Job& j = seqs[static_cast<size_t>(i)];
    j.name = s.name;
    try {
      const std::string music = music_id_of(s.name);
      j.entry = {{"genre", genre_of(s.name)}, {"music", music},
                 {"joints", "motions/" + s.name + ".joints.npy"}, {"source", source_stamp(s.path)}};
      const BailandoJson b = read_bailando_json(s.path);
      M2C_CHECK(b.dance.ndim() == 2, "'", s.path, "': no dance_array");
      const int64_t T = b.dance.shape[0];
      io::NdArray joints = b.dance;
      joints.shape = {T, 24, 3};
      io::write_npy(cache + "/motions/" + s.name + ".joints.npy", joints);
      j.entry["frames"] = T;
      music_frames[static_cast<size_t>(i)] = b.music.shape[0];
      (void)prev;
    } catch (const std::exception& e) {
      j.error = e.what();
    }
  });
  // Per song: the 60 fps feature from the untruncated test copy, else the longest train copy;
  // the 7.5 fps one from its own folder.
  std::map<std::string, size_t> pick;
  for (size_t i = 0; i < srcs.size(); ++i) {
    if (!seqs[i].error.empty()) continue;
    const std::string id = seqs[i].entry["music"];
    auto it = pick.find(id);
    if (it == pick.end() || (srcs[i].is_test && !srcs[it->second].is_test) ||
        (srcs[i].is_test == srcs[it->second].is_test && music_frames[i] > music_frames[it->second]))
      pick[id] = i;
  }
  std::vector<std::pair<std::string, size_t>> picks(pick.begin(), pick.end());
  std::vector<Job> songs(cfg.music ? picks.size() : 0);
  parallel_progress("prepare music", static_cast<int64_t>(songs.size()), [&](int64_t k) {
    Job& j = songs[static_cast<size_t>(k)];
    j.name = picks[static_cast<size_t>(k)].first;
    const Src& s = srcs[picks[static_cast<size_t>(k)].second];
    try {
      j.entry = {{"source", source_stamp(s.path)}, {"features", Json::object()}};
      for (const auto& preset : cfg.presets) {
        const std::string rel = "music/" + j.name + "." + preset + ".npy";
        std::string path = s.path;
        if (preset == "bailando7.5") path = m75_dir + "/" + j.name + ".json";
        M2C_CHECK(io::file_exists(path), "music feature file '", path, "' is missing");
        const BailandoJson b = read_bailando_json(path);
        M2C_CHECK(b.music.shape[1] == 438, "'", path, "': music_array has ", b.music.shape[1],
                  " columns, expected 438");
        io::write_npy(cache + "/" + rel, b.music);
        j.entry["features"][preset] = {{"path", rel}, {"frames", b.music.shape[0]}, {"source_json", path}};
      }
    } catch (const std::exception& e) {
      j.error = e.what();
    }
  });
  const std::map<std::string, std::vector<std::string>> lists = {
      {"train", train}, {"val", {}}, {"test", test}};
  return finish(cache, std::move(m), seqs, songs, {}, lists, {}, since(t0));
}

Cache::Cache(const std::string& dir) : dir_(dir) {
  const std::string p = dir + "/manifest.json";
  M2C_CHECK(io::file_exists(p), "no cache at '", dir, "' (missing manifest.json; run m2c prepare)");
  try {
    m_ = Json::parse(io::read_text_file(p));
  } catch (const std::exception& e) {
    M2C_FAIL("'", p, "': not valid JSON (", e.what(), ")");
  }
  M2C_CHECK(m_.is_object() && m_.value("version", 0) == kManifestVersion, "'", p,
            "': unsupported manifest version");
}

std::vector<std::string> Cache::split(const std::string& which) const {
  const auto& s = m_["splits"];
  M2C_CHECK(s.contains(which), "cache '", dir_, "': unknown split '", which,
            "' (train, val, test, test_set, gt)");
  return s[which].get<std::vector<std::string>>();
}

std::string Cache::joints_path(const std::string& seq) const {
  M2C_CHECK(m_["sequences"].contains(seq), "cache '", dir_, "': no sequence '", seq, "'");
  return dir_ + "/" + m_["sequences"][seq]["joints"].get<std::string>();
}

std::string Cache::music_path(const std::string& music_id, const std::string& preset) const {
  M2C_CHECK(m_["music"].contains(music_id) && m_["music"][music_id]["features"].contains(preset),
            "cache '", dir_, "': no '", preset, "' feature for music '", music_id, "'");
  return dir_ + "/" + m_["music"][music_id]["features"][preset]["path"].get<std::string>();
}

std::string Cache::music_of(const std::string& seq) const {
  M2C_CHECK(m_["sequences"].contains(seq), "cache '", dir_, "': no sequence '", seq, "'");
  return m_["sequences"][seq]["music"];
}

std::string Cache::genre_of(const std::string& seq) const {
  M2C_CHECK(m_["sequences"].contains(seq), "cache '", dir_, "': no sequence '", seq, "'");
  return m_["sequences"][seq]["genre"];
}

bool Cache::synthetic() const { return m_.value("synthetic", false); }

}  // namespace m2c::data
