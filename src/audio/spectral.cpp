// STFT / iSTFT, mel filterbank, power_to_db, MFCC and delta (librosa 0.8.1 semantics; see
// include/m2c/audio/spectral.h and reference/audio/README.md §2.1-2.3).
#include "numpy_rounding.h"  // first: no FMA contraction (numpy rounding)

#include "m2c/audio/spectral.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <tuple>

#include "m2c/audio/fft.h"
#include "setup_cache.h"
#include "stft_impl.h"
#include "m2c/base/error.h"
#include "m2c/base/parallel.h"

namespace m2c::audio {

namespace {
constexpr double kPi = 3.141592653589793;
}  // namespace

std::vector<double> linspace(double start, double stop, int64_t num) {
  std::vector<double> y(static_cast<size_t>(std::max<int64_t>(num, 0)));
  if (num <= 0) return y;
  if (num == 1) {
    y[0] = start;
    return y;
  }
  const double step = (stop - start) / static_cast<double>(num - 1);
  for (int64_t i = 0; i < num; ++i) y[i] = static_cast<double>(i) * step + start;
  y[num - 1] = stop;
  return y;
}

std::vector<double> get_window(const std::string& window, int length) {
  M2C_CHECK(length >= 1, "get_window: length must be >= 1, got ", length);
  std::vector<double> w(static_cast<size_t>(length), 1.0);
  if (window == "ones") return w;
  M2C_CHECK(window == "hann", "get_window: unsupported window '", window, "' (allowed: hann, ones)");
  if (length == 1) return w;
  // scipy general_cosine with sym=False: a symmetric window of length+1, last point dropped;
  // fac = linspace(-pi, pi, length+1), w = 0.5 + 0.5 cos(fac).
  const std::vector<double> fac = linspace(-kPi, kPi, length + 1);
  for (int i = 0; i < length; ++i) w[i] = 0.5 + 0.5 * std::cos(fac[i]);
  return w;
}

int64_t reflect_index(int64_t i, int64_t n) {
  if (n <= 1) return 0;
  const int64_t period = 2 * (n - 1);
  int64_t m = i % period;
  if (m < 0) m += period;
  return m < n ? m : period - m;
}

int64_t stft_frames(int64_t n_samples, const StftConfig& c) {
  if (c.center) return 1 + n_samples / c.hop_length;
  M2C_CHECK(n_samples >= c.n_fft, "stft: signal of ", n_samples, " samples is shorter than n_fft ", c.n_fft);
  return 1 + (n_samples - c.n_fft) / c.hop_length;
}

namespace detail {

void check_stft_config(const StftConfig& c) {
  M2C_CHECK(c.n_fft >= 2 && c.hop_length >= 1, "stft: bad n_fft ", c.n_fft, " / hop ", c.hop_length);
  M2C_CHECK(c.win_length >= 1 && c.win_length <= c.n_fft, "stft: win_length ", c.win_length,
            " must be in [1, n_fft=", c.n_fft, "]");
  M2C_CHECK(c.pad_mode == "reflect" || c.pad_mode == "constant", "stft: unsupported pad_mode '",
            c.pad_mode, "'");
}

std::shared_ptr<const std::vector<double>> stft_window(const StftConfig& c) {
  static SetupCache<std::tuple<std::string, int, int>, std::vector<double>> cache(16);
  return cache.get(std::make_tuple(c.window, c.win_length, c.n_fft), [&] {
    const std::vector<double> w = get_window(c.window, c.win_length);
    std::vector<double> out(static_cast<size_t>(c.n_fft), 0.0);
    const int lpad = (c.n_fft - c.win_length) / 2;
    std::copy(w.begin(), w.end(), out.begin() + lpad);
    return out;
  });
}

}  // namespace detail

// y: (N,) float32 -> (T, n_fft/2+1) complex64.
MatCF stft(std::span<const float> y, const StftConfig& c) {
  detail::check_stft_config(c);
  const int64_t bins = c.n_fft / 2 + 1;
  MatCF out(y.empty() ? 0 : stft_frames(static_cast<int64_t>(y.size()), c), bins);
  detail::stft_for_each_frame(y, c, [&](int64_t t, const std::complex<double>* f) {
    ComplexF* o = out.row(t);
    for (int64_t k = 0; k < bins; ++k)
      o[k] = ComplexF(static_cast<float>(f[k].real()), static_cast<float>(f[k].imag()));
  });
  return out;
}

MatF magnitude(const MatCF& d, double power) {
  M2C_CHECK(power == 1.0 || power == 2.0, "magnitude: power must be 1 or 2, got ", power);
  MatF out(d.rows, d.cols, Uninit{});
  // np.abs(complex64) -> float32: hypot, here as a double sqrt rounded once (vectorised).
  M2C_PARALLEL_FOR
  for (int64_t t = 0; t < d.rows; ++t) {
    float* o = out.row(t);
    detail::abs_c64(reinterpret_cast<const float*>(d.row(t)), d.cols, o);
    if (power == 2.0)
      for (int64_t k = 0; k < d.cols; ++k) o[k] = o[k] * o[k];
  }
  return out;
}

// y: (N,) -> (T, n_fft/2+1) float32 = magnitude(stft(y, c), power), without the complex matrix.
MatF stft_magnitude(std::span<const float> y, const StftConfig& c, double power) {
  M2C_CHECK(power == 1.0 || power == 2.0, "stft_magnitude: power must be 1 or 2, got ", power);
  detail::check_stft_config(c);
  const int64_t bins = c.n_fft / 2 + 1;
  MatF out(y.empty() ? 0 : stft_frames(static_cast<int64_t>(y.size()), c), bins, Uninit{});
  const bool square = power == 2.0;
  detail::stft_for_each_frame(y, c, [&](int64_t t, const std::complex<double>* f) {
    thread_local std::vector<float> row;
    row.resize(static_cast<size_t>(2 * bins));
    float* o = out.row(t);
    // complex64 rounding as stft(), then magnitude()'s double hypot rounded once
    detail::round_bins_c64(reinterpret_cast<const double*>(f), bins, row.data());
    detail::abs_c64(row.data(), bins, o);
    if (square)
      for (int64_t k = 0; k < bins; ++k) o[k] = o[k] * o[k];
  });
  return out;
}

// d: (T, n_fft/2+1) -> (length,) float32.
std::vector<float> istft(const MatCF& d, const StftConfig& c, int64_t length) {
  detail::check_stft_config(c);
  const int64_t bins = c.n_fft / 2 + 1;
  M2C_CHECK(d.cols == bins, "istft: got ", d.cols, " bins, n_fft ", c.n_fft, " needs ", bins);
  auto out = detail::istft_multi<1>(d.rows, c, length, [&](int64_t t, std::complex<double>* const* f) {
    const ComplexF* r = d.row(t);
    for (int64_t k = 0; k < bins; ++k) f[0][k] = std::complex<double>(r[k].real(), r[k].imag());
  });
  return std::vector<float>(out[0].begin(), out[0].end());
}

double hz_to_mel(double hz, bool htk) {
  if (htk) return 2595.0 * std::log10(1.0 + hz / 700.0);
  const double f_sp = 200.0 / 3;
  double mel = hz / f_sp;
  const double min_log_hz = 1000.0;
  const double min_log_mel = min_log_hz / f_sp;
  const double logstep = std::log(6.4) / 27.0;
  if (hz >= min_log_hz) mel = min_log_mel + std::log(hz / min_log_hz) / logstep;
  return mel;
}

double mel_to_hz(double mel, bool htk) {
  if (htk) return 700.0 * (std::pow(10.0, mel / 2595.0) - 1.0);
  const double f_sp = 200.0 / 3;
  double hz = f_sp * mel;
  const double min_log_hz = 1000.0;
  const double min_log_mel = min_log_hz / f_sp;
  const double logstep = std::log(6.4) / 27.0;
  if (mel >= min_log_mel) hz = min_log_hz * std::exp(logstep * (mel - min_log_mel));
  return hz;
}

MatF mel_filterbank(double sr, int n_fft, const MelConfig& c) {
  M2C_CHECK(sr > 0 && n_fft >= 2 && c.n_mels >= 1, "mel_filterbank: bad sr ", sr, " / n_fft ", n_fft,
            " / n_mels ", c.n_mels);
  M2C_CHECK(c.norm == "slaney" || c.norm == "none", "mel_filterbank: unsupported norm '", c.norm, "'");
  const double fmax = c.fmax < 0 ? sr / 2 : c.fmax;
  M2C_CHECK(fmax > c.fmin, "mel_filterbank: fmax ", fmax, " must exceed fmin ", c.fmin);
  const int64_t bins = n_fft / 2 + 1;
  const std::vector<double> fftfreqs = linspace(0.0, sr / 2, bins);
  const std::vector<double> mels = linspace(hz_to_mel(c.fmin, c.htk), hz_to_mel(fmax, c.htk), c.n_mels + 2);
  std::vector<double> mel_f(mels.size());
  for (size_t i = 0; i < mels.size(); ++i) mel_f[i] = mel_to_hz(mels[i], c.htk);
  MatF fb(c.n_mels, bins);
  for (int i = 0; i < c.n_mels; ++i) {
    const double fd0 = mel_f[i + 1] - mel_f[i], fd1 = mel_f[i + 2] - mel_f[i + 1];
    const double enorm = c.norm == "slaney" ? 2.0 / (mel_f[i + 2] - mel_f[i]) : 1.0;
    for (int64_t k = 0; k < bins; ++k) {
      const double lower = -(mel_f[i] - fftfreqs[k]) / fd0;
      const double upper = (mel_f[i + 2] - fftfreqs[k]) / fd1;
      // The triangle is stored as float32 first, then scaled in place (float32 *= float64).
      const float tri = static_cast<float>(std::max(0.0, std::min(lower, upper)));
      fb(i, k) = static_cast<float>(static_cast<double>(tri) * enorm);
    }
  }
  return fb;
}

std::shared_ptr<const Filterbank> cached_mel_filterbank(double sr, int n_fft, const MelConfig& c) {
  static detail::SetupCache<std::tuple<double, int, int, double, double, bool, std::string>, Filterbank> cache(16);
  return cache.get(std::make_tuple(sr, n_fft, c.n_mels, c.fmin, c.fmax, c.htk, c.norm),
                   [&] { return Filterbank(mel_filterbank(sr, n_fft, c)); });
}

namespace {
// Non-zero range [lo, hi) of each filter row, so the product skips the zeros.
void filter_ranges(const MatF& fb, std::vector<int64_t>& lo, std::vector<int64_t>& hi) {
  lo.assign(static_cast<size_t>(fb.rows), 0);
  hi.assign(static_cast<size_t>(fb.rows), 0);
  for (int64_t m = 0; m < fb.rows; ++m) {
    int64_t a = 0, b = -1;
    for (int64_t k = 0; k < fb.cols; ++k)
      if (fb(m, k) != 0.0f) {
        if (b < 0) a = k;
        b = k;
      }
    lo[m] = a;
    hi[m] = b + 1;
  }
}

// out (M) = fb (M, K) x (K) over each filter's non-zero range, accumulated in double.
void apply_filters(const MatF& fb, const std::vector<int64_t>& lo, const std::vector<int64_t>& hi,
                   const float* x, float* out) {
  for (int64_t m = 0; m < fb.rows; ++m) {
    const float* f = fb.row(m);
    double acc = 0.0;
    for (int64_t k = lo[m]; k < hi[m]; ++k) acc += static_cast<double>(f[k]) * x[k];
    out[m] = static_cast<float>(acc);
  }
}

// apply_filters on kLanes frames at once: xt (K, kLanes) holds bin k of frame l at xt[k kLanes + l];
// frame l's outputs go to out + l * out_stride. Each (frame, filter) sum runs over k in the same
// order as apply_filters (one independent double chain per lane), so the bits are the same.
constexpr int kLanes = 8;
void apply_filters_lanes(const Filterbank& b, const float* xt, int lanes, float* out, int64_t out_stride) {
  const int64_t M = b.fb.rows;
  for (int64_t m = 0; m < M; ++m) {
    const float* f = b.fb.row(m);
    double acc[kLanes] = {};
    for (int64_t k = b.lo[m]; k < b.hi[m]; ++k) {
      const double fk = f[k];
      const float* x = xt + k * kLanes;
      for (int l = 0; l < kLanes; ++l) acc[l] += fk * static_cast<double>(x[l]);
    }
    for (int l = 0; l < lanes; ++l) out[l * out_stride + m] = static_cast<float>(acc[l]);
  }
}
}  // namespace

Filterbank::Filterbank(MatF f) : fb(std::move(f)) { filter_ranges(fb, lo, hi); }

namespace detail {
void filterbank_power_from_magnitude(const Filterbank& b, const float* mag, int64_t rows, int64_t stride,
                                     float* out) {
  const int64_t K = b.fb.cols, M = b.fb.rows;
  thread_local std::vector<float> xt;
  xt.resize(static_cast<size_t>(K * kLanes));
  for (int64_t r0 = 0; r0 < rows; r0 += kLanes) {
    const int lanes = static_cast<int>(std::min<int64_t>(kLanes, rows - r0));
    std::fill(xt.begin(), xt.end(), 0.0f);
    for (int l = 0; l < lanes; ++l) {
      const float* m = mag + (r0 + l) * stride;
      for (int64_t k = 0; k < K; ++k) xt[k * kLanes + l] = m[k] * m[k];
    }
    apply_filters_lanes(b, xt.data(), lanes, out + r0 * M, M);
  }
}
}  // namespace detail

// fb: (M, K), d: (T, K) complex64 -> (T, M) = apply_filterbank(fb, magnitude(d, 2)), fused per frame.
MatF apply_filterbank_power(const MatF& fb, const MatCF& d) { return apply_filterbank_power(Filterbank(fb), d); }

MatF apply_filterbank_power(const Filterbank& b, const MatCF& d) {
  M2C_CHECK(b.fb.cols == d.cols, "apply_filterbank: filterbank has ", b.fb.cols, " bins, spectrogram ", d.cols);
  const int64_t K = d.cols, M = b.fb.rows;
  MatF out(d.rows, M, Uninit{});
  const int64_t blocks = (d.rows + kLanes - 1) / kLanes;
  M2C_PARALLEL_FOR
  for (int64_t bi = 0; bi < blocks; ++bi) {
    thread_local std::vector<float> xt;
    xt.assign(static_cast<size_t>(K * kLanes), 0.0f);
    const int64_t t0 = bi * kLanes;
    const int lanes = static_cast<int>(std::min<int64_t>(kLanes, d.rows - t0));
    thread_local std::vector<float> mag;
    mag.resize(static_cast<size_t>(K));
    for (int l = 0; l < lanes; ++l) {
      detail::abs_c64(reinterpret_cast<const float*>(d.row(t0 + l)), K, mag.data());
      for (int64_t k = 0; k < K; ++k) xt[k * kLanes + l] = mag[k] * mag[k];
    }
    apply_filters_lanes(b, xt.data(), lanes, out.row(t0), M);
  }
  return out;
}

// y: (N,) -> (T, M) = apply_filterbank(fb, stft_magnitude(y, c, 2)), fused per frame.
MatF stft_filterbank_power(std::span<const float> y, const StftConfig& c, const MatF& fb) {
  return stft_filterbank_power(y, c, Filterbank(fb));
}

MatF stft_filterbank_power(std::span<const float> y, const StftConfig& c, const Filterbank& b) {
  detail::check_stft_config(c);
  const int64_t bins = c.n_fft / 2 + 1, M = b.fb.rows;
  M2C_CHECK(b.fb.cols == bins, "apply_filterbank: filterbank has ", b.fb.cols, " bins, spectrogram ", bins);
  MatF out(y.empty() ? 0 : stft_frames(static_cast<int64_t>(y.size()), c), M, Uninit{});
  // Blocks of kLanes frames: each frame's power spectrum goes to lane l of this thread's block.
  thread_local std::vector<float> xt, row, mag;
  detail::stft_for_each_frame_blocked(
      y, c, kLanes,
      [&](int64_t, int64_t) {
        xt.assign(static_cast<size_t>(bins * kLanes), 0.0f);
        row.resize(static_cast<size_t>(2 * bins));
        mag.resize(static_cast<size_t>(bins));
      },
      [&](int64_t, int l, const std::complex<double>* f) {
        detail::round_bins_c64(reinterpret_cast<const double*>(f), bins, row.data());
        detail::abs_c64(row.data(), bins, mag.data());
        for (int64_t k = 0; k < bins; ++k) xt[k * kLanes + l] = mag[k] * mag[k];
      },
      [&](int64_t t0, int64_t t1) { apply_filters_lanes(b, xt.data(), static_cast<int>(t1 - t0), out.row(t0), M); });
  return out;
}

// fb: (M, K), s: (T, K) -> (T, M).
MatF apply_filterbank(const MatF& fb, const MatF& s) {
  M2C_CHECK(fb.cols == s.cols, "apply_filterbank: filterbank has ", fb.cols, " bins, spectrogram ", s.cols);
  std::vector<int64_t> lo, hi;
  filter_ranges(fb, lo, hi);
  MatF out(s.rows, fb.rows);
  M2C_PARALLEL_FOR
  for (int64_t t = 0; t < s.rows; ++t) {
    const float* x = s.row(t);
    apply_filters(fb, lo, hi, x, out.row(t));
  }
  return out;
}

MatF power_to_db(const MatF& s, const PowerToDbConfig& c, double* ref_used) {
  M2C_CHECK(c.amin > 0, "power_to_db: amin must be > 0");
  double ref = c.ref_value;
  if (c.ref == "max") {
    float mx = -std::numeric_limits<float>::infinity();
    for (float x : s.v) mx = std::max(mx, x);
    ref = mx;
  } else {
    M2C_CHECK(c.ref == "value", "power_to_db: unsupported ref '", c.ref, "'");
  }
  if (ref_used) *ref_used = ref;
  const double ref_db = 10.0 * std::log10(std::max(c.amin, std::abs(ref)));
  MatF out(s.rows, s.cols, Uninit{});
  // Fixed chunks in parallel; the maximum is exact, so `top` does not depend on the split.
  const int64_t n = static_cast<int64_t>(s.v.size());
  constexpr int64_t kChunk = 16384;
  const int64_t n_chunks = (n + kChunk - 1) / kChunk;
  std::vector<float> chunk_top(static_cast<size_t>(n_chunks), -std::numeric_limits<float>::infinity());
  M2C_PARALLEL_FOR
  for (int64_t ci = 0; ci < n_chunks; ++ci) {
    float top = -std::numeric_limits<float>::infinity();
    for (int64_t i = ci * kChunk; i < std::min(n, (ci + 1) * kChunk); ++i) {
      const float db = static_cast<float>(10.0 * std::log10(std::max(c.amin, static_cast<double>(s.v[i]))));
      out.v[i] = static_cast<float>(static_cast<double>(db) - ref_db);
      top = std::max(top, out.v[i]);
    }
    chunk_top[ci] = top;
  }
  float top = -std::numeric_limits<float>::infinity();
  for (float t : chunk_top) top = std::max(top, t);
  if (c.top_db >= 0) {
    const float floor_db = static_cast<float>(static_cast<double>(top) - c.top_db);
    for (float& x : out.v) x = std::max(x, floor_db);
  }
  return out;
}

// mel_db: (T, N) -> (T, n_mfcc).
MatF mfcc(const MatF& mel_db, const MfccConfig& c) {
  M2C_CHECK(c.dct_type == 2 && c.norm == "ortho" && c.lifter == 0, "mfcc: only DCT-II ortho without lifter");
  const int64_t n = mel_db.cols;
  M2C_CHECK(c.n_mfcc <= n, "mfcc: n_mfcc ", c.n_mfcc, " exceeds the ", n, " mel bands");
  // The DCT basis transposed, (n, kpad): row i holds basis(k, i) for k < n_mfcc (zero padded), so
  // every coefficient's sum over i runs in order i = 0..n-1 in its own lane (the bits of the plain
  // per-coefficient loop).
  constexpr int kMaxPad = 64;
  const int kpad = (c.n_mfcc + 7) / 8 * 8;
  static detail::SetupCache<std::pair<int, int64_t>, MatD> cache(4);
  const std::shared_ptr<const MatD> bt = cache.get(std::make_pair(c.n_mfcc, n), [&] {
    MatD b(n, kpad);
    for (int k = 0; k < c.n_mfcc; ++k) {
      const double s = (k == 0 ? std::sqrt(1.0 / (4.0 * n)) : std::sqrt(1.0 / (2.0 * n))) * 2.0;
      for (int64_t i = 0; i < n; ++i) b(i, k) = s * std::cos(kPi * k * (2.0 * i + 1.0) / (2.0 * n));
    }
    return b;
  });
  MatF out(mel_db.rows, c.n_mfcc);
  M2C_PARALLEL_FOR
  for (int64_t t = 0; t < mel_db.rows; ++t) {
    const float* x = mel_db.row(t);
    float* o = out.row(t);
    if (kpad <= kMaxPad) {
      double acc[kMaxPad] = {};
      for (int64_t i = 0; i < n; ++i) {
        const double* b = bt->row(i);
        const double xi = x[i];
        for (int k = 0; k < kpad; ++k) acc[k] += b[k] * xi;
      }
      for (int k = 0; k < c.n_mfcc; ++k) o[k] = static_cast<float>(acc[k]);
    } else {
      for (int k = 0; k < c.n_mfcc; ++k) {
        double acc = 0.0;
        for (int64_t i = 0; i < n; ++i) acc += (*bt)(i, k) * x[i];
        o[k] = static_cast<float>(acc);
      }
    }
  }
  return out;
}

// x: (T, C) -> (T, C), derivative along T.
MatF delta(const MatF& x, const DeltaConfig& c) {
  M2C_CHECK(c.width == 3 && c.order == 1 && c.mode == "interp", "delta: only width 3, order 1, interp");
  const int64_t T = x.rows;
  M2C_CHECK(T >= c.width, "delta: need at least ", c.width, " frames, got ", T);
  MatF out(T, x.cols);
  for (int64_t t = 0; t < T; ++t) {
    const int64_t a = t == 0 ? 0 : (t == T - 1 ? T - 3 : t - 1);
    for (int64_t j = 0; j < x.cols; ++j)
      out(t, j) = static_cast<float>(0.5 * (static_cast<double>(x(a + 2, j)) - x(a, j)));
  }
  return out;
}

}  // namespace m2c::audio
