// Harmonic/percussive source separation by median filtering (librosa 0.8.1 effects.hpss /
// decompose.hpss; reference/audio/README.md §2.4): H = median over `kernel_harmonic` frames,
// P = median over `kernel_percussive` bins (scipy.ndimage reflect edges: the edge sample repeats),
// soft masks (H/Z)^p / ((H/Z)^p + (margin P/Z)^p) with 0.5 where max(H, P) < tiny(float32),
// applied to |D| with D's complex64 phase, inverted with istft and fixed to the input length.
// All float32, as librosa.
#pragma once

#include <span>
#include <vector>

#include "m2c/audio/array.h"
#include "m2c/audio/spectral.h"

namespace m2c::audio {

struct HpssConfig {
  int kernel_harmonic = 31;   // frames
  int kernel_percussive = 31; // bins
  double power = 2.0;
  double margin_harmonic = 1.0;
  double margin_percussive = 1.0;
  template <class V>
  void fields(V& v) {
    v(kernel_harmonic, "kernel_harmonic", "[1,inf)", "median length along time (frames), odd");
    v(kernel_percussive, "kernel_percussive", "[1,inf)", "median length along frequency (bins), odd");
    v(power, "power", "(0,inf)", "soft-mask exponent");
    v(margin_harmonic, "margin_harmonic", "[1,inf)", "harmonic margin (1 = plain soft mask)");
    v(margin_percussive, "margin_percussive", "[1,inf)", "percussive margin");
  }
};

// Median of each row over a centred window of `size` (odd) columns, scipy 'reflect' edges.
MatF median_filter_rows(const MatF& x, int size);
// Median of each column over a centred window of `size` (odd) rows (= the transpose of
// median_filter_rows of the transpose), scipy 'reflect' edges.
MatF median_filter_cols(const MatF& x, int size);
MatF transpose(const MatF& x);

struct HpssSpectra {
  MatCF harmonic, percussive;  // (T, bins) complex64
};
HpssSpectra hpss_spectra(const MatCF& d, const HpssConfig& c);

struct HpssSignals {
  UninitVector<float> harmonic, percussive;  // (written in full by the inverse STFT)
};
// y -> (y_h, y_p), both len(y). `d` may pass the precomputed stft(y, sc) to save one STFT.
// Same values as istft(hpss_spectra(D)) for both parts; with AVX-512 it is tiled: each inverse-STFT
// segment computes |D| and both medians for its own frames in cache-sized per-thread buffers, so
// besides D no (T, bins) array is made and long songs stay linear in time.
HpssSignals hpss(std::span<const float> y, const StftConfig& sc, const HpssConfig& c,
                 const MatCF* d = nullptr);

struct HpssMel {
  HpssSignals signals;
  MatF melspec;  // (T, n_mels)
};
// hpss(y, sc, c) and apply_filterbank_power(fb, stft(y, sc)) in one pass, same values. With
// AVX-512 the STFT is computed tile by tile inside the HPSS segments (a few frames at segment
// edges twice), so not even D is stored: for long songs this saves the (T, bins) complex64 array
// (118 MB for 4 minutes at 30720 Hz) and its page faults.
HpssMel hpss_with_melspec(std::span<const float> y, const StftConfig& sc, const HpssConfig& c,
                          const Filterbank& fb);

}  // namespace m2c::audio
