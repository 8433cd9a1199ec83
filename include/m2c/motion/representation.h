// Bailando's motion representation (REFERENCE.md §1.4), the body halves (§2.1) and the window
// rules of training and test loading (§1.5). All arrays are float64, frame-major:
// joints (T, 24, 3) = (T, 72); a representation is (T, 72) too.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace m2c::motion {

// How dims 0-2 (the root slot) of the representation are filled.
enum class RootMode {
  kZero,      // VQ-VAE stage 1 (global_vel False): 0
  kVelocity,  // stage 2 / GPT (global_vel True): v[t] = root[t+1] - root[t], v[T-1] = v[T-2]
  kAbsolute,  // the absolute root position (what load_data_aist stores before either step)
};
RootMode root_mode_from_string(const std::string& s);  // "zero" | "velocity" | "absolute"

// joints (T, 72) -> representation (T, 72): joints 1..23 minus the root, dims 0-2 per `mode`.
// T == 1 with kVelocity gives v = 0.
std::vector<double> encode_motion(const std::vector<double>& joints, int64_t T, RootMode mode);

// representation (T, 72) -> absolute joints (T, 72). kVelocity integrates: p_root[0] = 0,
// p_root[t] = p_root[t-1] + v[t-1]; kZero puts the root at 0; kAbsolute uses dims 0-2.
std::vector<double> decode_motion(const std::vector<double>& rep, int64_t T, RootMode mode);

// Body halves of a representation (T, 72): down (T, 27) incl. the root slot, up (T, 45).
std::vector<double> split_down(const std::vector<double>& rep, int64_t T);
std::vector<double> split_up(const std::vector<double>& rep, int64_t T);
// Scatters the halves back by joint index (not by concatenation) into (T, 72).
std::vector<double> merge_halves(const std::vector<double>& up, const std::vector<double>& down,
                                 int64_t T);

// --- windows (REFERENCE §1.5, §1.6) -----------------------------------------------------------

struct WindowConfig {
  int64_t window = 240;  // frames at 60 fps
  int64_t stride = 40;   // move_train: 40 stage 1, 8 stage 2
  template <class V>
  void fields(V& v) {
    v(window, "window", "[1,inf)", "window length in 60 fps frames (Bailando 240)");
    v(stride, "stride", "[1,inf)", "window stride in frames (move_train: 40 stage 1, 8 stage 2)");
  }
};

// Start frames of the full windows over a sequence of `length` frames: 0, stride, ... while
// start + window <= length.
std::vector<int64_t> window_starts(int64_t length, const WindowConfig& cfg);

struct GptWindowConfig {
  int64_t dance_window = 240;  // 60 fps frames
  int64_t music_window = 30;   // 7.5 fps frames
  int64_t stride = 8;          // 60 fps frames
  int64_t rate_ratio = 8;      // 60 fps frames per 7.5 fps frame
  // The reference loop runs `for i in range(0, len(music_7.5fps), stride)`: starts (in 60 fps
  // frames) only reach the 7.5 fps length, i.e. about the first 1/8 of each song. true (the
  // default) reproduces it; false lets starts run over the whole dance.
  bool reference_start_bound = true;
  template <class V>
  void fields(V& v) {
    v(dance_window, "dance_window", "[1,inf)", "dance frames per GPT window (60 fps)");
    v(music_window, "music_window", "[1,inf)", "music frames per GPT window (7.5 fps)");
    v(stride, "stride", "[1,inf)", "window stride in 60 fps frames");
    v(rate_ratio, "rate_ratio", "[1,inf)", "60 fps frames per music frame");
    v(reference_start_bound, "reference_start_bound", "",
      "reproduce Bailando's quirk: window starts bounded by the 7.5 fps music length");
  }
};

// A GPT training window: dance frames [dance_start, +dance_window), music frames
// [music_start, +music_window).
struct GptWindow {
  int64_t dance_start, music_start;
};
// Windows where both slices are full.
std::vector<GptWindow> gpt_windows(int64_t dance_len, int64_t music_len, const GptWindowConfig& cfg);

// Test loading: the dance is padded with copies of its last frame to (floor(T/8)+1)*8 frames
// (always 1..8 extra frames); the 7.5 fps music gets (floor(T/1)+1)*1 - T = 1 extra copy.
int64_t padded_length(int64_t T, int64_t multiple);
// Pads a (T, C) array with copies of its last row up to `new_T` rows. requires T >= 1.
std::vector<double> pad_with_last(const std::vector<double>& x, int64_t T, int64_t C, int64_t new_T);

}  // namespace m2c::motion
