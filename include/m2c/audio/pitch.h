// piptrack and tuning estimation (librosa 0.8.1 pitch.py; reference/audio/README.md §2.5 step 1).
// Precision as librosa: the magnitude spectrogram, shifts and magnitudes are float32; pitches are
// computed in double and stored as float32; residuals use float32 log2.
#pragma once

#include <span>
#include <vector>

#include "m2c/audio/array.h"
#include "m2c/audio/spectral.h"

namespace m2c::audio {

struct PiptrackConfig {
  double fmin = 150.0;
  double fmax = 4000.0;  // clipped to sr/2
  double threshold = 0.1;
  template <class V>
  void fields(V& v) {
    v(fmin, "fmin", "[0,inf)", "lowest bin frequency searched (Hz, inclusive)");
    v(fmax, "fmax", "(0,inf)", "highest bin frequency searched (Hz, exclusive; clipped to sr/2)");
    v(threshold, "threshold", "[0,1]", "keep peaks above threshold * (max of the frame)");
  }
};

struct TuningConfig {
  double resolution = 0.01;
  int bins_per_octave = 36;
  PiptrackConfig piptrack;
  template <class V>
  void fields(V& v) {
    v(resolution, "resolution", "(0,1)", "histogram resolution in fractions of a bin");
    v(bins_per_octave, "bins_per_octave", "[1,inf)", "bins per octave of the tuning unit");
    v(piptrack, "piptrack", "", "peak picking of the magnitude spectrogram");
  }
};

struct Pitches {
  std::vector<float> freq, mag;  // one entry per detected peak (frame-major order)
};
// Peaks of a magnitude spectrogram s (T, n_fft/2+1) with parabolic interpolation.
Pitches piptrack(const MatF& s, double sr, int n_fft, const PiptrackConfig& c);
// Tuning offset in fractions of a bin (0 when no pitch is found); *n_pitches gets the number of
// pitches entering the histogram.
double estimate_tuning(const MatF& s, double sr, int n_fft, const TuningConfig& c, int64_t* n_pitches = nullptr);
// The same from peaks already picked (librosa pitch_tuning of piptrack's output).
double tuning_from_pitches(const Pitches& p, const TuningConfig& c, int64_t* n_pitches = nullptr);
// piptrack(stft_magnitude(y, sc, 1), ...) and estimate_tuning of it, frame by frame without
// storing the magnitude spectrogram (same values).
Pitches stft_piptrack(std::span<const float> y, const StftConfig& sc, double sr, const PiptrackConfig& c);
double estimate_tuning_stft(std::span<const float> y, const StftConfig& sc, double sr, const TuningConfig& c,
                            int64_t* n_pitches = nullptr);

}  // namespace m2c::audio
