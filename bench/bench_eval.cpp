// `m2c_bench eval`: the Bailando evaluation at full scale (issue 4): 40 pred sequences (with
// 60 fps music features for BAS) against 1,363 GT sequences, 20 s (1200 frames) each. The
// synthetic motions are generated here, deterministically (seeded skeleton-like joint tracks),
// written as float32 .npy under --dir (reused on the next run when the parameters match), then
// `evaluate_dirs` is timed twice: cold (empty GT feature cache) and warm (every GT feature read
// from the cache). Prints one JSON line.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "bench.h"
#include "m2c/apps/args.h"
#include "m2c/base/error.h"
#include "m2c/base/parallel.h"
#include "m2c/base/rng.h"
#include "m2c/eval/evaluate.h"
#include "m2c/io/file.h"
#include "m2c/io/npy.h"

namespace m2c::bench {

namespace fs = std::filesystem;

namespace {

// One (T, 24, 3) motion: per-joint offsets around a rest-like pose, smooth per-joint
// oscillations at a dance tempo, root drift and bounce. Deterministic in `seed`.
std::vector<float> synth_motion(uint64_t seed, int64_t T) {
  Rng rng(seed);
  std::vector<float> v(T * 72);
  double base[72], amp[72], freq[72], phase[72];
  for (int c = 0; c < 72; ++c) {
    base[c] = (c % 3 == 1 ? 0.9 : 0.0) + 0.3 * rng.normal();
    amp[c] = 0.02 + 0.08 * rng.uniform_double();
    freq[c] = (1.0 + rng.randint(4)) * (1.5 + rng.uniform_double()) / 60.0;  // cycles per frame
    phase[c] = 6.283185307179586 * rng.uniform_double();
  }
  double rx = 0, rz = 0;
  for (int64_t t = 0; t < T; ++t) {
    rx += 0.002 * rng.normal();
    rz += 0.002 * rng.normal();
    for (int c = 0; c < 72; ++c) {
      double x = base[c] + amp[c] * std::sin(6.283185307179586 * freq[c] * t + phase[c]) +
                 0.003 * rng.normal();
      x += c % 3 == 0 ? rx : c % 3 == 2 ? rz : 0.0;
      v[t * 72 + c] = static_cast<float>(x);
    }
  }
  return v;
}

// (T, 438) music feature with only the beat column set, beats every 30 frames (120 BPM).
std::vector<float> synth_music(uint64_t seed, int64_t T) {
  std::vector<float> m(T * 438, 0.0f);
  for (int64_t t = static_cast<int64_t>(seed % 30); t < T; t += 30) m[t * 438 + 53] = 1.0f;
  return m;
}

}  // namespace

int bench_eval(const std::vector<std::string>& argv) {
  apps::Args args("eval", "Time `m2c evaluate` at Bailando scale: cold and warm GT feature cache.");
  args.option("pred", "N", "pred sequences", false, "40")
      .option("gt", "N", "GT sequences", false, "1363")
      .option("frames", "T", "frames per sequence (60 fps)", false, "1200")
      .option("threads", "N", "threads", false, "2")
      .option("dir", "DIR", "where the synthetic motions are written (reused)", false,
              (fs::temp_directory_path() / "m2c_bench_eval").string())
      .flag("clean", "delete --dir afterwards");
  if (!args.parse(argv)) {
    std::fputs(args.usage().c_str(), stdout);
    return 0;
  }
  const int n_pred = args.get_int("pred"), n_gt = args.get_int("gt"),
            threads = args.get_int("threads");
  const int64_t T = args.get_int("frames");
  M2C_CHECK(n_pred >= 2 && n_gt >= 2 && T >= 3, "eval bench: need >= 2 sequences of >= 3 frames");
  set_num_threads(threads);
  const std::string dir = args.get("dir");
  const std::string stamp_path = dir + "/stamp.json";
  const nlohmann::json stamp = {{"version", 1}, {"pred", n_pred}, {"gt", n_gt}, {"frames", T}};
  double gen_s = 0;
  if (!io::file_exists(stamp_path) ||
      nlohmann::json::parse(io::read_text_file(stamp_path)) != stamp) {
    const double t0 = now_s();
    fs::remove_all(dir);
    for (const char* sub : {"pred", "gt", "music"}) io::make_dirs(dir + "/" + sub);
    M2C_PARALLEL_FOR_DYNAMIC
    for (int i = 0; i < n_gt + n_pred; ++i) {
      const bool is_pred = i >= n_gt;
      const int k = is_pred ? i - n_gt : i;
      char name[64];
      std::snprintf(name, sizeof name, "%s_%04d", is_pred ? "pred" : "gt", k);
      const auto v = synth_motion(mix64(1000003ULL * (is_pred ? 2 : 1) + k), T);
      io::write_npy_f32(str_cat(dir, is_pred ? "/pred/" : "/gt/", name, ".npy"), {T, 24, 3},
                        v.data());
      if (is_pred) {
        const int64_t Tm = T - 15;  // Bailando's raw music is ~15 frames shorter than the dance
        const auto m = synth_music(k, Tm);
        io::write_npy_f32(str_cat(dir, "/music/", name, ".npy"), {Tm, 438}, m.data());
      }
    }
    io::atomic_write_text(stamp_path, stamp.dump());
    gen_s = now_s() - t0;
  }
  eval::EvalConfig cfg;
  cfg.cache_dir = dir + "/cache";
  fs::remove_all(cfg.cache_dir);
  const double t0 = now_s();
  const eval::EvalResult cold =
      eval::evaluate_dirs(dir + "/pred", dir + "/gt", dir + "/music", cfg);
  const double cold_s = now_s() - t0;
  M2C_CHECK(cold.cache_misses == n_gt, "eval bench: cold run had ", cold.cache_hits, " cache hits");
  const double t1 = now_s();
  const eval::EvalResult warm =
      eval::evaluate_dirs(dir + "/pred", dir + "/gt", dir + "/music", cfg);
  const double warm_s = now_s() - t1;
  M2C_CHECK(warm.cache_hits == n_gt, "eval bench: warm run had ", warm.cache_misses, " misses");
  M2C_CHECK(warm.fid_k == cold.fid_k && warm.fid_g == cold.fid_g, "eval bench: warm != cold");
  const nlohmann::json out = {{"bench", "eval"},
                              {"n_pred", n_pred},
                              {"n_gt", n_gt},
                              {"frames", T},
                              {"threads", threads},
                              {"cold_s", cold_s},
                              {"warm_s", warm_s},
                              {"generate_s", gen_s},
                              {"fid_k", cold.fid_k},
                              {"fid_g", cold.fid_g},
                              {"bas", cold.bas ? *cold.bas : -1.0},
                              {"peak_rss_mb", peak_rss_mb()}};
  std::printf("%s\n", out.dump().c_str());
  if (args.get_flag("clean")) fs::remove_all(dir);
  return 0;
}

}  // namespace m2c::bench
