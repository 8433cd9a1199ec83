// Training windows cut from the cache (see windows.h).
#include "m2c/data/windows.h"

#include <algorithm>

#include "m2c/base/error.h"
#include "m2c/io/npy.h"

namespace m2c::data {

namespace {

// The representation of a whole cached sequence, truncated to the aligned length.
std::vector<double> aligned_rep(const Cache& c, const std::string& seq, const std::string& align_preset,
                                motion::RootMode root, int64_t* L) {
  const io::NdArray j = io::read_npy(c.joints_path(seq));
  M2C_CHECK(j.ndim() == 3 && j.shape[1] == 24 && j.shape[2] == 3, "'", c.joints_path(seq),
            "': joints have shape ", j.shape_str(), ", expected (T, 24, 3)");
  const int64_t T = j.shape[0];
  *L = T;
  if (!align_preset.empty()) {
    const int64_t m = c.manifest()["music"][c.music_of(seq)]["features"][align_preset]["frames"].get<int64_t>();
    *L = std::min(T, m);
  }
  const std::vector<double> rep = motion::encode_motion(j.to_f64(), T, root);
  return std::vector<double>(rep.begin(), rep.begin() + *L * 72);
}

}  // namespace

MotionWindows vqvae_windows(const Cache& cache, const std::string& split,
                            const motion::WindowConfig& cfg, motion::RootMode root) {
  MotionWindows w;
  w.window = cfg.window;
  const bool have_music = cache.manifest()["presets"].contains("bailando60");
  for (const auto& seq : cache.split(split)) {
    int64_t L = 0;
    const auto rep = aligned_rep(cache, seq, have_music ? "bailando60" : "", root, &L);
    for (int64_t s : motion::window_starts(L, cfg)) {
      w.data.insert(w.data.end(), rep.begin() + s * 72, rep.begin() + (s + cfg.window) * 72);
      w.seq.push_back(seq);
      w.start.push_back(s);
      ++w.count;
    }
  }
  return w;
}

GptWindows gpt_train_windows(const Cache& cache, const std::string& split,
                             const motion::GptWindowConfig& cfg, motion::RootMode root,
                             const std::string& music_preset, const std::string& align_preset) {
  GptWindows w;
  w.dance_window = cfg.dance_window;
  w.music_window = cfg.music_window;
  for (const auto& seq : cache.split(split)) {
    int64_t L = 0;
    const auto rep = aligned_rep(cache, seq, align_preset, root, &L);
    const io::NdArray m = io::read_npy(cache.music_path(cache.music_of(seq), music_preset));
    M2C_CHECK(m.ndim() == 2, "'", cache.music_path(cache.music_of(seq), music_preset),
              "': music feature has shape ", m.shape_str(), ", expected (T, C)");
    if (w.music_dims == 0) w.music_dims = m.shape[1];
    M2C_CHECK(m.shape[1] == w.music_dims, "music feature widths differ: ", m.shape[1], " vs ", w.music_dims);
    const std::vector<float> mf = m.to_f32();
    for (const auto& g : motion::gpt_windows(L, m.shape[0], cfg)) {
      w.dance.insert(w.dance.end(), rep.begin() + g.dance_start * 72,
                     rep.begin() + (g.dance_start + cfg.dance_window) * 72);
      w.music.insert(w.music.end(), mf.begin() + g.music_start * w.music_dims,
                     mf.begin() + (g.music_start + cfg.music_window) * w.music_dims);
      w.seq.push_back(seq);
      w.at.push_back(g);
      ++w.count;
    }
  }
  return w;
}

}  // namespace m2c::data
