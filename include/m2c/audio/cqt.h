// The constant-Q transform as librosa 0.8.1 computes it (cqt = vqt with gamma 0), resampy 0.2.2
// resampling, and chroma_cqt (reference/audio/README.md §2.5 steps 2-3).
//
// Octave by octave from the top: octave i works on the signal halved i times by resampy's
// kaiser_fast filter (float32 accumulation, floor(n/2) outputs zero-padded to ceil(n/2), times
// sqrt(2)), with 36 L1-normalised Hann filters FFT'd into a sparse (1 % L1 mass dropped) complex64
// basis, applied to a rectangular-window STFT. Early downsampling (before the octave loop) is
// implemented as librosa's rule decides; the top-octave kaiser_best path is not (it is an error).
#pragma once

#include <span>
#include <string>
#include <vector>

#include "m2c/audio/array.h"
#include "m2c/audio/pitch.h"

namespace m2c::audio {

// resampy 0.2.2's kaiser_fast half window: 0.85 sinc(0.85 j/512) kaiser(16385, 8.5555...)[8192+j],
// j = 0..8192 (16 zero crossings, 512 taps per crossing).
const std::vector<double>& resampy_kaiser_fast();
// resampy.resample(x, sr_orig, sr_new, filter='kaiser_fast'): floor(n * ratio) samples, float32
// accumulation in resampy's order.
std::vector<float> resampy_resample(std::span<const float> x, double sr_orig, double sr_new);
// librosa.resample(..., res_type='kaiser_fast', fix=True, scale): resampy, zero-pad/cut to
// ceil(n * ratio), and divide by sqrt(ratio) (in float32) when scale.
std::vector<float> librosa_resample(std::span<const float> x, double sr_orig, double sr_new, bool scale);

struct CqtConfig {
  int hop_length = 512;
  double fmin = 32.70319566257483;  // untuned C1 = 440 * 2^(-45/12)
  int n_octaves = 7;
  int bins_per_octave = 36;
  double filter_scale = 1.0;
  int norm = 1;
  double sparsity = 0.01;
  std::string window = "hann";
  bool scale = true;
  std::string pad_mode = "reflect";
  std::string res_type = "auto";
  template <class V>
  void fields(V& v) {
    v(hop_length, "hop_length", "[1,inf)", "samples between frames (needs n_octaves-1 factors of 2)");
    v(fmin, "fmin", "(0,inf)", "untuned lowest bin frequency (Hz); the tuning multiplies it");
    v(n_octaves, "n_octaves", "[1,inf)", "octaves; n_bins = n_octaves * bins_per_octave");
    v(bins_per_octave, "bins_per_octave", "[1,inf)", "bins per octave");
    v(filter_scale, "filter_scale", "(0,inf)", "filter length scale (Q = filter_scale / (2^(1/bpo)-1))");
    v(norm, "norm", "[1,1]", "filter normalisation (L1 only)");
    v(sparsity, "sparsity", "[0,1)", "fraction of each basis row's L1 mass dropped");
    v(window, "window", "{hann}", "filter window (periodic Hann of the filter length)");
    v(scale, "scale", "", "divide bin k by sqrt(filter length at the original rate)");
    v(pad_mode, "pad_mode", "{reflect,constant}", "centre padding of the per-octave STFTs");
    v(res_type, "res_type", "{auto,kaiser_fast}", "halving filter; auto = kaiser_fast when the top "
      "cutoff is below 0.85 Nyquist (else an error: kaiser_best is not implemented)");
  }
};

// Resolved per-octave numbers (for tests against params.cqt of the reference JSON).
struct CqtOctaveInfo {
  double sr = 0, fmin_hz = 0;
  int hop_length = 0, n_fft = 0, nnz = 0;
  int64_t n_samples = 0;
};
struct CqtInfo {
  double fmin_tuned = 0, q = 0, filter_cutoff = 0;
  int early_downsample_count = 0;
  std::vector<CqtOctaveInfo> octaves;  // from the top
};

// CQT of y (float32) at sr with the given tuning: (T, n_octaves*bins_per_octave) complex64,
// column k = bin k from the tuned fmin.
MatCF cqt(std::span<const float> y, double sr, double tuning, const CqtConfig& c, CqtInfo* info = nullptr);
// magnitude(cqt(y, sr, tuning, c, info), 1) without storing the complex CQT (same values).
MatF cqt_magnitude(std::span<const float> y, double sr, double tuning, const CqtConfig& c, CqtInfo* info = nullptr);

struct ChromaConfig {
  int n_chroma = 12;
  std::string norm = "inf";
  double threshold = 0.0;
  bool base_c = true;
  template <class V>
  void fields(V& v) {
    v(n_chroma, "n_chroma", "[1,inf)", "chroma bins (bins_per_octave must be a multiple)");
    v(norm, "norm", "{inf,none}", "per-frame normalisation (divide by the max)");
    v(threshold, "threshold", "", "values below are set to 0 (before normalising)");
    v(base_c, "base_c", "", "chroma 0 is C (else A)");
  }
};

// Chroma from a CQT magnitude (T, n_bins): 3-bin merge centred on each pitch class (cq_to_chroma
// for fmin), float32 sums, threshold, inf-norm. -> (T, n_chroma).
MatF chroma_from_cqt(const MatF& cqt_mag, int bins_per_octave, double fmin, const ChromaConfig& c);

}  // namespace m2c::audio
