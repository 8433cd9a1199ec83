// Training windows from the cache (REFERENCE.md §1.3-1.5): Bailando's motion representation cut
// into fixed windows, float32, ready for the VQ-VAE and the GPT.
//   VQ-VAE: per sequence L = min(dance frames, 60 fps music frames) (the train JSON alignment),
//           windows of cfg.window frames every cfg.stride over [0, L).
//   GPT:    the same dance truncation; music = the song's 7.5 fps feature; window starts per
//           motion::gpt_windows (the reference's start-bound quirk by default).
// The representation is motion::encode_motion of the whole sequence (velocities use the next
// frame of the sequence, as load_data_aist computes them before cutting) with `root` mode.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "m2c/data/cache.h"
#include "m2c/motion/representation.h"

namespace m2c::data {

struct MotionWindows {
  int64_t count = 0, window = 0;
  std::vector<float> data;           // (count, window, 72)
  std::vector<std::string> seq;      // per window
  std::vector<int64_t> start;        // per window, 60 fps frame
};
MotionWindows vqvae_windows(const Cache& cache, const std::string& split,
                            const motion::WindowConfig& cfg, motion::RootMode root);

struct GptWindows {
  int64_t count = 0, dance_window = 0, music_window = 0, music_dims = 0;
  std::vector<float> dance;          // (count, dance_window, 72)
  std::vector<float> music;          // (count, music_window, music_dims)
  std::vector<std::string> seq;
  std::vector<motion::GptWindow> at;
};
GptWindows gpt_train_windows(const Cache& cache, const std::string& split,
                             const motion::GptWindowConfig& cfg, motion::RootMode root,
                             const std::string& music_preset = "bailando7.5",
                             const std::string& align_preset = "bailando60");

}  // namespace m2c::data
