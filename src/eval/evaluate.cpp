// The evaluation protocol over folders of motions: GT features (content-cached) and pred
// features + BAS in parallel over sequences, then the set metrics (see evaluate.h).
#include "m2c/eval/evaluate.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <sstream>

#include "m2c/base/error.h"
#include "m2c/base/log.h"
#include "m2c/base/parallel.h"
#include "m2c/eval/feature_cache.h"
#include "m2c/io/file.h"

namespace m2c::eval {

namespace fs = std::filesystem;

namespace {

FeatureMatrix stack_kinetic(const std::vector<const SeqFeatures*>& f) {
  FeatureMatrix m{static_cast<int64_t>(f.size()), kKineticDim, {}};
  m.data.reserve(f.size() * kKineticDim);
  for (const SeqFeatures* s : f) m.data.insert(m.data.end(), s->kinetic.begin(), s->kinetic.end());
  return m;
}
FeatureMatrix stack_manual(const std::vector<const SeqFeatures*>& f) {
  FeatureMatrix m{static_cast<int64_t>(f.size()), kManualDim, {}};
  m.data.reserve(f.size() * kManualDim);
  for (const SeqFeatures* s : f) m.data.insert(m.data.end(), s->manual.begin(), s->manual.end());
  return m;
}

void warn(EvalResult& r, const std::string& msg) {
  log_warn(msg);
  r.warnings.push_back(msg);
}

// Runs body(i) for i in [0, n) in parallel; the first failing index's error is rethrown after
// the loop (the same error whatever the thread count).
template <class F>
void parallel_each(int64_t n, F&& body) {
  std::vector<std::string> errors(n);
  std::vector<std::string> hints(n);
  M2C_PARALLEL_FOR_DYNAMIC
  for (int64_t i = 0; i < n; ++i) {
    try {
      body(i);
    } catch (const Error& e) {
      errors[i] = e.what();
      hints[i] = e.hint();
    } catch (const std::exception& e) {
      errors[i] = e.what();
    }
  }
  for (int64_t i = 0; i < n; ++i) {
    if (!errors[i].empty()) throw Error(errors[i], hints[i]);
  }
}

}  // namespace

EvalResult evaluate_features(std::vector<SeqReport> pred, const std::vector<SeqFeatures>& gt,
                             const EvalConfig& cfg) {
  EvalResult r;
  r.n_pred = static_cast<int64_t>(pred.size());
  r.n_gt = static_cast<int64_t>(gt.size());
  M2C_CHECK(r.n_pred >= 2, "evaluate: ", r.n_pred,
            " pred sequence(s); FID and diversity need at least 2");
  M2C_CHECK(r.n_gt >= 2, "evaluate: ", r.n_gt,
            " GT sequence(s); the normalisation and FID need at least 2");
  std::vector<const SeqFeatures*> pf, gf;
  for (const auto& s : pred) pf.push_back(&s.features);
  for (const auto& s : gt) gf.push_back(&s);
  for (int kind = 0; kind < 2; ++kind) {
    const bool kin = kind == 0;
    const FeatureMatrix g = kin ? stack_kinetic(gf) : stack_manual(gf);
    const FeatureMatrix p = kin ? stack_kinetic(pf) : stack_manual(pf);
    const char* tag = kin ? "kinetic" : "geometric";
    const Normalizer norm = fit_normalizer(g);
    for (int c = 0; c < g.dim; ++c) {
      if (norm.std[c] == 0.0f) {
        ++(kin ? r.constant_gt_kinetic : r.constant_gt_geometric);
        warn(r, str_cat("GT ", tag, " feature ", c,
                        " is constant over the GT set (std 0): it is "
                        "divided by 1e-10, so any pred deviation in it dominates FID/Div"));
      }
    }
    if (r.n_gt <= g.dim) {
      warn(r, str_cat(r.n_gt, " GT sequences for ", g.dim, "-d ", tag,
                      " features: the GT covariance is singular (rank <= ", r.n_gt - 1,
                      "); FID stays finite (eigenvalue form) but is a high-variance estimate"));
    }
    const FeatureMatrix gn = normalize(g, norm), pn = normalize(p, norm);
    for (float v : pn.data) {
      M2C_CHECK(std::isfinite(v), "evaluate: a normalised pred ", tag, " feature is not finite");
    }
    const double fid = frechet_distance(pn, gn);
    const double div = mean_pairwise_distance(pn);
    const std::vector<double> dist = row_norms(pn);
    for (size_t i = 0; i < pred.size(); ++i) (kin ? pred[i].dist_k : pred[i].dist_g) = dist[i];
    (kin ? r.fid_k : r.fid_g) = fid;
    (kin ? r.div_k : r.div_g) = div;
    if (cfg.gt_diversity) (kin ? r.gt_div_k : r.gt_div_g) = mean_pairwise_distance(gn);
  }
  size_t with_bas = 0;
  double bas_sum = 0;
  for (const auto& s : pred) {
    if (s.bas) {
      ++with_bas;
      bas_sum += s.bas->score;
    }
  }
  if (with_bas > 0) {
    M2C_CHECK(with_bas == pred.size(), "evaluate: ", pred.size() - with_bas, " of ", pred.size(),
              " pred sequences have no BAS (a music feature is missing)");
    r.bas = bas_sum / static_cast<double>(with_bas);
    for (const auto& s : pred) {
      if (s.bas->motion_beats.empty()) {
        warn(r, str_cat("'", s.stem,
                        "': the smoothed joint speed has no local minimum (no motion "
                        "beat); its BAS counts as 0"));
      }
    }
  }
  for (double v : {r.fid_k, r.fid_g, r.div_k, r.div_g}) {
    M2C_CHECK(std::isfinite(v), "evaluate: a metric came out non-finite (", v, ")");
  }
  r.pred = std::move(pred);
  return r;
}

EvalResult evaluate_dirs(const std::string& pred_dir, const std::string& gt_dir,
                         const std::string& music_dir, const EvalConfig& cfg) {
  const auto t0 = std::chrono::steady_clock::now();
  const std::vector<std::string> pred_files = list_npy_files(pred_dir, "pred");
  const std::vector<std::string> gt_files = list_npy_files(gt_dir, "GT");
  const int64_t np = static_cast<int64_t>(pred_files.size());
  const int64_t ng = static_cast<int64_t>(gt_files.size());

  std::vector<SeqReport> pred(np);
  std::vector<std::string> music_files(np);
  std::map<std::string, std::string> seen;
  for (int64_t i = 0; i < np; ++i) {
    pred[i].path = pred_files[i];
    pred[i].stem = motion_stem(pred_files[i]);
    auto [it, fresh] = seen.emplace(pred[i].stem, pred_files[i]);
    M2C_CHECK(fresh, "pred files '", it->second, "' and '", pred_files[i], "' share the stem '",
              pred[i].stem, "'");
    if (!music_dir.empty()) {
      const std::string npy = (fs::path(music_dir) / (pred[i].stem + ".npy")).string();
      const std::string json = (fs::path(music_dir) / (pred[i].stem + ".json")).string();
      if (io::file_exists(npy)) {
        music_files[i] = npy;
      } else if (io::file_exists(json)) {
        music_files[i] = json;
      } else {
        M2C_FAIL("pred '", pred_files[i], "' has no music feature '", npy,
                 "' (or .json): BAS needs one per pred file; omit --music to skip BAS");
      }
    }
  }

  // GT: content-keyed cache, then features for the misses.
  std::string cache_dir;
  if (cfg.use_cache) {
    cache_dir =
        cfg.cache_dir.empty() ? (fs::path(gt_dir) / ".m2c_feature_cache").string() : cfg.cache_dir;
  }
  FeatureCache cache(cache_dir);
  EvalResult pre;
  if (!cache.load_note().empty()) warn(pre, cache.load_note());
  std::vector<SeqFeatures> gt(ng);
  std::vector<uint64_t> keys(ng, 0), sizes(ng);
  std::vector<FileStamp> stamps(ng);
  std::vector<int64_t> frames(ng);
  std::vector<char> hit(ng, 0);
  parallel_each(ng, [&](int64_t i) {
    if (cache.enabled()) {
      stamps[i] = file_stamp(gt_files[i]);
      sizes[i] = stamps[i].size;
      if (cfg.cache_trust_stamps) keys[i] = cache.key_for_stamp(stamps[i]);
      if (keys[i] != 0) {
        if (const CachedFeatures* c = cache.find(keys[i], sizes[i])) {
          gt[i] = c->features;
          frames[i] = c->frames;
          hit[i] = 1;
          return;
        }
      }
    }
    const MappedFile file(gt_files[i]);
    const std::span<const uint8_t> bytes = file.bytes();
    sizes[i] = bytes.size();
    if (cache.enabled()) {
      keys[i] = FeatureCache::key_of(bytes);
      if (const CachedFeatures* c = cache.find(keys[i], sizes[i])) {
        gt[i] = c->features;
        frames[i] = c->frames;
        hit[i] = 1;
        return;
      }
    }
    const Motion m = parse_motion(bytes, gt_files[i]);
    frames[i] = m.frames;
    gt[i] = motion_features(m, 0, gt_files[i]);  // GT: full length
  });
  int64_t hits = 0;
  for (int64_t i = 0; i < ng; ++i) {
    hits += hit[i];
    if (!cache.enabled()) continue;
    if (!hit[i]) cache.put(keys[i], CachedFeatures{sizes[i], frames[i], gt[i]});
    // Only a stamp taken before the bytes were read, of a file that did not change size since.
    if (stamps[i].size == sizes[i]) cache.remember_stamp(stamps[i], keys[i]);
  }
  std::string why;
  if (!cache.save(&why)) warn(pre, str_cat("GT feature cache not saved: ", why));

  // Pred: cropped features for FID/Div, full-length BAS.
  BasConfig bcfg{cfg.beat_column, cfg.bas_smooth_sigma, cfg.bas_sigma};
  parallel_each(np, [&](int64_t i) {
    const Motion m = load_motion(pred_files[i]);
    pred[i].frames = m.frames;
    pred[i].features = motion_features(m, cfg.crop_frames, pred_files[i]);
    if (!music_dir.empty()) {
      pred[i].bas = motion_bas(m, load_music(music_files[i]), bcfg, music_files[i]);
    }
  });

  EvalResult r = evaluate_features(std::move(pred), gt, cfg);
  r.warnings.insert(r.warnings.begin(), pre.warnings.begin(), pre.warnings.end());
  r.cache_hits = hits;
  r.cache_misses = ng - hits;
  r.cache_path = cache.path();
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return r;
}

nlohmann::json result_json(const EvalResult& r, bool per_seq) {
  nlohmann::json j;
  j["fid_k"] = r.fid_k;
  j["fid_g"] = r.fid_g;
  j["div_k"] = r.div_k;
  j["div_g"] = r.div_g;
  if (r.bas) j["bas"] = *r.bas;
  j["n_pred"] = r.n_pred;
  j["n_gt"] = r.n_gt;
  j["constant_gt_kinetic"] = r.constant_gt_kinetic;
  j["constant_gt_geometric"] = r.constant_gt_geometric;
  if (r.gt_div_k) j["gt_div_k"] = *r.gt_div_k;
  if (r.gt_div_g) j["gt_div_g"] = *r.gt_div_g;
  j["warnings"] = r.warnings;
  j["gt_cache"] = {{"path", r.cache_path}, {"hits", r.cache_hits}, {"misses", r.cache_misses}};
  if (per_seq) {
    nlohmann::json rows = nlohmann::json::array();
    for (const auto& s : r.pred) {
      nlohmann::json o{
          {"stem", s.stem}, {"frames", s.frames}, {"dist_k", s.dist_k}, {"dist_g", s.dist_g}};
      if (s.bas) {
        o["bas"] = s.bas->score;
        o["music_beats"] = s.bas->music_beats.size();
        o["motion_beats"] = s.bas->motion_beats.size();
      }
      rows.push_back(std::move(o));
    }
    j["per_seq"] = std::move(rows);
  }
  return j;
}

std::string result_table(const EvalResult& r, bool per_seq) {
  std::ostringstream os;
  char buf[256];
  auto row = [&](const char* name, double v) {
    std::snprintf(buf, sizeof buf, "  %-9s %12.4f\n", name, v);
    os << buf;
  };
  os << "Bailando metrics (" << r.n_pred << " pred vs " << r.n_gt << " GT sequences)\n";
  row("FID_k", r.fid_k);
  row("FID_g", r.fid_g);
  row("Div_k", r.div_k);
  row("Div_g", r.div_g);
  if (r.bas) row("BAS", *r.bas);
  if (r.gt_div_k) row("GT Div_k", *r.gt_div_k);
  if (r.gt_div_g) row("GT Div_g", *r.gt_div_g);
  if (per_seq) {
    std::snprintf(buf, sizeof buf, "\n  %-32s %7s %9s %9s %9s\n", "sequence", "frames", "BAS",
                  "dist_k", "dist_g");
    os << buf;
    for (const auto& s : r.pred) {
      std::string bas = s.bas ? str_cat(s.bas->score) : std::string("-");
      if (s.bas) {
        std::snprintf(buf, sizeof buf, "%.4f", s.bas->score);
        bas = buf;
      }
      std::snprintf(buf, sizeof buf, "  %-32s %7lld %9s %9.4f %9.4f\n", s.stem.c_str(),
                    static_cast<long long>(s.frames), bas.c_str(), s.dist_k, s.dist_g);
      os << buf;
    }
  }
  for (const auto& w : r.warnings) os << "warning: " << w << "\n";
  return os.str();
}

}  // namespace m2c::eval
