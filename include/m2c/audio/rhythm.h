// Onset strength, autocorrelation tempogram, tempo estimation and the dynamic-programming beat
// tracker, as librosa 0.8.1 (reference/audio/README.md §2.6-2.8, REFERENCE.md §1.2).
#pragma once

#include <span>
#include <string>
#include <vector>

#include "m2c/audio/array.h"
#include "m2c/audio/spectral.h"

namespace m2c::audio {

struct OnsetConfig {
  StftConfig stft;                   // n_fft 2048, hop 512, Hann, centre reflect
  MelConfig mel{128, 0.0, 11025.0, false, "slaney"};  // onset_strength's own fmax default
  PowerToDbConfig db{"value", 1.0, 1e-10, 80.0};       // ref = 1.0
  int lag = 1;
  int max_size = 1;
  std::string aggregate = "median";
  bool center = true;
  bool detrend = false;
  template <class V>
  void fields(V& v) {
    v(stft, "stft", "", "STFT of the signal");
    v(mel, "mel", "", "mel spectrogram (power 2); fmax 11025 Hz is librosa's onset default, even above Nyquist");
    v(db, "db", "", "power_to_db of the mel spectrogram");
    v(lag, "lag", "[1,inf)", "frames between the compared spectra");
    v(max_size, "max_size", "[1,1]", "max filter of the reference (1 = off; only 1 implemented)");
    v(aggregate, "aggregate", "{median,mean}", "aggregation over the bands");
    v(center, "center", "", "shift by lag + n_fft/(2 hop) frames and trim to T");
    v(detrend, "detrend", "", "remove the DC component (only false is implemented)");
  }
};

struct OnsetResult {
  std::vector<float> env;  // (T,)
  MatF mel_db;             // (T, n_mels), the dB mel spectrogram used
};
// onset_strength(y, sr, aggregate=...) -> (T,) float32.
OnsetResult onset_strength(std::span<const float> y, double sr, const OnsetConfig& c,
                           const MatCF* precomputed_stft = nullptr);

struct TempogramConfig {
  int win_length = 384;
  bool center = true;
  std::string window = "hann";
  std::string norm = "inf";
  template <class V>
  void fields(V& v) {
    v(win_length, "win_length", "[1,inf)", "autocorrelation window (frames)");
    v(center, "center", "", "pad win_length/2 on both sides with a linear ramp to 0");
    v(window, "window", "{hann}", "periodic Hann window");
    v(norm, "norm", "{inf,none}", "per-frame normalisation by the max |value| (lag 0)");
  }
};

// Autocorrelation tempogram of an onset envelope (T,) -> (T, win_length), row t = frame,
// column k = lag k; float64.
MatD tempogram(std::span<const float> env, const TempogramConfig& c);

struct BeatConfig {
  double start_bpm = 120.0;
  double std_bpm = 1.0;
  double ac_size = 8.0;       // seconds
  double max_tempo = 320.0;
  double tightness = 100.0;
  bool trim = true;
  int hop_length = 512;
  template <class V>
  void fields(V& v) {
    v(start_bpm, "start_bpm", "(0,inf)", "centre of the log-normal tempo prior");
    v(std_bpm, "std_bpm", "(0,inf)", "prior width in octaves");
    v(ac_size, "ac_size", "(0,inf)", "tempo autocorrelation window in seconds");
    v(max_tempo, "max_tempo", "(0,inf)", "tempi at or above are excluded");
    v(tightness, "tightness", "(0,inf)", "DP transition cost weight");
    v(trim, "trim", "", "trim weak leading/trailing beats (with librosa 0.8.1's off-by-one)");
    v(hop_length, "hop_length", "[1,inf)", "hop of the envelope (frame rate = sr / hop)");
  }
};

struct TempoResult {
  double bpm = 0;
  int best_lag = 0;
  std::vector<double> tg_mean;  // time-averaged tempogram (win = time_to_frames(ac_size))
};
TempoResult estimate_tempo(std::span<const float> env, double sr, const BeatConfig& c);

struct BeatResult {
  double tempo = 0;                     // 0 when the envelope is all zero (early return)
  std::vector<int64_t> beats;           // trimmed beat frames
  std::vector<int64_t> beats_untrimmed; // the DP path
  std::vector<double> localscore, cumscore;  // empty on early return
  std::vector<double> tg_mean;
  int period = 0;
};
BeatResult beat_track(std::span<const float> env, double sr, const BeatConfig& c);

}  // namespace m2c::audio
