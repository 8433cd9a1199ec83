// Short-time Fourier analysis and the mel/MFCC chain, as librosa 0.8.1 computes them
// (reference/audio/README.md §2.1-2.3). Every knob is a config field (STYLE C12); values that
// librosa supports but m2c does not implement are rejected by the config ranges.
//
// Layout: spectrogram-like arrays are frames-major, (T, bins). T = 1 + floor(N / hop) with centre
// padding. Precision follows librosa: frames are windowed and transformed in double, the STFT is
// stored as complex64, power/mel/dB/MFCC are float32 values (computed here in double and rounded).
#pragma once

#include <memory>
#include <span>
#include <string>
#include <vector>

#include "m2c/audio/array.h"

namespace m2c::audio {

struct StftConfig {
  int n_fft = 2048;
  int hop_length = 512;
  int win_length = 2048;
  std::string window = "hann";    // periodic Hann (scipy get_window fftbins=True) or all ones
  bool center = true;
  std::string pad_mode = "reflect";  // numpy reflect (edge not repeated)
  template <class V>
  void fields(V& v) {
    v(n_fft, "n_fft", "[2,inf)", "FFT length");
    v(hop_length, "hop_length", "[1,inf)", "samples between frames");
    v(win_length, "win_length", "[1,inf)", "window length (<= n_fft, centre-padded to n_fft)");
    v(window, "window", "{hann,ones}", "analysis window: periodic Hann or rectangular");
    v(center, "center", "", "pad n_fft/2 on both sides so frame t is centred on sample t*hop");
    v(pad_mode, "pad_mode", "{reflect,constant}", "centre padding: numpy reflect or zeros");
  }
};

// Window of length `length` ("hann" periodic, as scipy.signal.get_window(.., fftbins=True)).
std::vector<double> get_window(const std::string& window, int length);
// numpy.pad(..., mode='reflect') index map for any integer i (period 2(n-1); n == 1 gives 0).
int64_t reflect_index(int64_t i, int64_t n);
// Number of frames of an n-sample signal.
int64_t stft_frames(int64_t n_samples, const StftConfig& c);

// Complex STFT (T, n_fft/2+1), complex64 values of double-precision rfft of window * frame.
MatCF stft(std::span<const float> y, const StftConfig& c);
// |D|^power as float32 (power 1 or 2).
MatF magnitude(const MatCF& d, double power);
// magnitude(stft(y, c), power) without storing the complex STFT (same values).
MatF stft_magnitude(std::span<const float> y, const StftConfig& c, double power);
// Inverse STFT by windowed overlap-add (librosa 0.8.1 istft): irfft in double times the window,
// added into a float32 buffer in frame order, divided by the float32 window sum-square where it
// exceeds tiny(float32), centre-trimmed, then zero-padded or cut to `length` (< 0: natural).
std::vector<float> istft(const MatCF& d, const StftConfig& c, int64_t length);

struct MelConfig {
  int n_mels = 128;
  double fmin = 0.0;
  double fmax = -1.0;  // < 0: sr / 2
  bool htk = false;
  std::string norm = "slaney";
  template <class V>
  void fields(V& v) {
    v(n_mels, "n_mels", "[1,inf)", "number of mel bands");
    v(fmin, "fmin", "[0,inf)", "lowest filter edge in Hz");
    v(fmax, "fmax", "", "highest filter edge in Hz; < 0 means sr/2 (may exceed Nyquist: empty filters)");
    v(htk, "htk", "", "HTK mel scale instead of Slaney's");
    v(norm, "norm", "{slaney,none}", "filter normalisation: Slaney area (2/(f[i+2]-f[i])) or none");
  }
};

double hz_to_mel(double hz, bool htk);
double mel_to_hz(double mel, bool htk);
// numpy.linspace(start, stop, num) (endpoint included), bit-exact.
std::vector<double> linspace(double start, double stop, int64_t num);
// Mel filterbank (n_mels, n_fft/2+1) stored as float32, librosa.filters.mel.
MatF mel_filterbank(double sr, int n_fft, const MelConfig& c);
// A filterbank with each row's non-zero column range [lo, hi) (products skip the zeros).
struct Filterbank {
  MatF fb;                       // (n_filters, bins)
  std::vector<int64_t> lo, hi;   // (n_filters,)
  explicit Filterbank(MatF f);
};
// mel_filterbank(sr, n_fft, c) built once per distinct (sr, n_fft, c) and shared (thread-safe;
// the 16 most recently used are kept), so repeated extractions skip the per-call setup.
std::shared_ptr<const Filterbank> cached_mel_filterbank(double sr, int n_fft, const MelConfig& c);
// M = fb . S for a power spectrogram S (T, bins) -> (T, n_mels); accumulated in double.
MatF apply_filterbank(const MatF& fb, const MatF& s);
// apply_filterbank(fb, magnitude(d, 2)) without storing the power spectrogram (same values).
MatF apply_filterbank_power(const MatF& fb, const MatCF& d);
// apply_filterbank(fb, stft_magnitude(y, c, 2)) without storing the power spectrogram.
MatF stft_filterbank_power(std::span<const float> y, const StftConfig& c, const MatF& fb);
// The same two on a prepared Filterbank (same values).
MatF apply_filterbank_power(const Filterbank& fb, const MatCF& d);
MatF stft_filterbank_power(std::span<const float> y, const StftConfig& c, const Filterbank& fb);

struct PowerToDbConfig {
  std::string ref = "max";  // "max": global maximum; "value": ref_value
  double ref_value = 1.0;
  double amin = 1e-10;
  double top_db = 80.0;  // < 0: no floor
  template <class V>
  void fields(V& v) {
    v(ref, "ref", "{max,value}", "reference: the global maximum (np.max) or the fixed ref_value");
    v(ref_value, "ref_value", "(0,inf)", "reference power when ref = value");
    v(amin, "amin", "(0,inf)", "floor applied before the log");
    v(top_db, "top_db", "", "floor the result at max(dB) - top_db (max over the whole input); < 0: off");
  }
};

// 10 log10(max(amin, S)) - 10 log10(max(amin, ref)), floored at max - top_db. Returns the dB
// array; *ref_used receives the reference power (the global max when ref = max).
MatF power_to_db(const MatF& s, const PowerToDbConfig& c, double* ref_used = nullptr);

struct MfccConfig {
  int n_mfcc = 20;
  int dct_type = 2;
  std::string norm = "ortho";
  int lifter = 0;
  template <class V>
  void fields(V& v) {
    v(n_mfcc, "n_mfcc", "[1,inf)", "coefficients kept");
    v(dct_type, "dct_type", "[2,2]", "DCT type (only II)");
    v(norm, "norm", "{ortho}", "DCT normalisation (scipy norm='ortho')");
    v(lifter, "lifter", "[0,0]", "cepstral liftering (0 = off; only 0 implemented)");
  }
};

// DCT-II ortho along the band axis of a dB mel spectrogram: (T, n_mels) -> (T, n_mfcc).
MatF mfcc(const MatF& mel_db, const MfccConfig& c);

struct DeltaConfig {
  int width = 3;
  int order = 1;
  std::string mode = "interp";
  template <class V>
  void fields(V& v) {
    v(width, "width", "[3,3]", "Savitzky-Golay window (only 3 implemented)");
    v(order, "order", "[1,1]", "derivative order (only 1)");
    v(mode, "mode", "{interp}", "edge handling: fit a line to the first/last width frames");
  }
};

// librosa.feature.delta along time (rows): (T, C) -> (T, C). Needs T >= width.
MatF delta(const MatF& x, const DeltaConfig& c);

}  // namespace m2c::audio
