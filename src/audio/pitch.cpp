// piptrack + estimate_tuning (see pitch.h).
#include "numpy_rounding.h"  // first: no FMA contraction (numpy rounding)

#include "m2c/audio/pitch.h"

#include <algorithm>
#include <cmath>
#include <limits>
#ifdef __AVX512F__
#include <immintrin.h>
#endif

#include "m2c/audio/spectral.h"
#include "m2c/base/error.h"
#include "m2c/base/parallel.h"
#include "stft_impl.h"

namespace m2c::audio {

namespace {

// The per-frame part of piptrack: peaks of one magnitude frame x (K bins) appended to out.
struct PeakPicker {
  std::vector<double> freqs;
  double fmin, fmax, sr;
  int n_fft;
  float thr, tiny;
  int64_t k_lo = 0, k_hi = 0;  // bins with fmin <= freq < fmax (contiguous: freqs increase)

  PeakPicker(int64_t K, double sr_, int n_fft_, const PiptrackConfig& c)
      : freqs(linspace(0.0, sr_ / 2, K)), fmin(std::max(c.fmin, 0.0)), fmax(std::min(c.fmax, sr_ / 2)), sr(sr_),
        n_fft(n_fft_), thr(static_cast<float>(c.threshold)), tiny(std::numeric_limits<float>::min()) {
    k_lo = K;
    for (int64_t k = 0; k < K; ++k)
      if (fmin <= freqs[k] && freqs[k] < fmax) {
        if (k_lo == K) k_lo = k;
        k_hi = k + 1;
      }
    if (k_lo == K) k_lo = k_hi = 0;
    for (int64_t k = k_lo; k < k_hi; ++k)
      M2C_CHECK(fmin <= freqs[k] && freqs[k] < fmax, "piptrack: frequency range is not contiguous");
  }

  // Bin k (in range) of x / masked: a peak of masked is appended to out (librosa's piptrack).
  void peak(const float* x, const float* masked, int64_t k, int64_t K, Pitches& out) const {
    const float left = masked[k > 0 ? k - 1 : 0], right = masked[k + 1 < K ? k + 1 : K - 1];
    if (!(masked[k] > left && masked[k] >= right)) return;
    float avg = 0.0f, shift = 0.0f;
    if (k >= 1 && k + 1 < K) {
      avg = 0.5f * (x[k + 1] - x[k - 1]);
      float den = 2.0f * x[k] - x[k + 1] - x[k - 1];
      den = den + (std::abs(den) < tiny ? 1.0f : 0.0f);
      shift = avg / den;
    }
    const float pitch = static_cast<float>((static_cast<double>(k) + shift) * sr / n_fft);
    const float dskew = 0.5f * avg * shift;
    out.freq.push_back(pitch);
    out.mag.push_back(x[k] + dskew);
  }

  void frame(const float* x, int64_t K, std::vector<float>& masked, Pitches& out) const {
    masked.resize(static_cast<size_t>(K));
    float mx = -std::numeric_limits<float>::infinity();
    for (int64_t k = 0; k < K; ++k) mx = std::max(mx, x[k]);
    const float ref = thr * mx;
    for (int64_t k = 0; k < K; ++k) masked[k] = x[k] > ref ? x[k] : 0.0f;
    const float* m = masked.data();
    // Interior bins [a, b) (both neighbours present) are screened 16 at a time; the candidates
    // (masked[k] > left and >= right) are then visited in increasing k, as the scalar loop does.
    const int64_t a = std::max<int64_t>(k_lo, 1);
    int64_t k = k_lo;
    for (; k < std::min(a, k_hi); ++k) peak(x, m, k, K, out);
#ifdef __AVX512F__
    const int64_t b = std::min<int64_t>(k_hi, K - 1);
    for (; k + 16 <= b; k += 16) {
      const __m512 c = _mm512_loadu_ps(m + k), l = _mm512_loadu_ps(m + k - 1), r = _mm512_loadu_ps(m + k + 1);
      unsigned bits = _mm512_cmp_ps_mask(c, l, _CMP_GT_OQ) & _mm512_cmp_ps_mask(c, r, _CMP_GE_OQ);
      while (bits) {
        peak(x, m, k + __builtin_ctz(bits), K, out);
        bits &= bits - 1;
      }
    }
#endif
    for (; k < k_hi; ++k) peak(x, m, k, K, out);
  }
};

Pitches concat_parts(const std::vector<Pitches>& parts) {
  Pitches out;
  size_t n = 0;
  for (const Pitches& part : parts) n += part.freq.size();
  out.freq.reserve(n);
  out.mag.reserve(n);
  for (const Pitches& part : parts) {
    out.freq.insert(out.freq.end(), part.freq.begin(), part.freq.end());
    out.mag.insert(out.mag.end(), part.mag.begin(), part.mag.end());
  }
  return out;
}

}  // namespace

// s: (T, K) float32 magnitudes.
Pitches piptrack(const MatF& s, double sr, int n_fft, const PiptrackConfig& c) {
  const int64_t K = s.cols;
  M2C_CHECK(K == n_fft / 2 + 1, "piptrack: ", K, " bins do not match n_fft ", n_fft);
  const PeakPicker pick(K, sr, n_fft, c);
  // Frames in fixed blocks (independent of the thread count), peaks concatenated in frame order.
  const int64_t block = 64;
  const int64_t n_blocks = (s.rows + block - 1) / block;
  std::vector<Pitches> parts(static_cast<size_t>(n_blocks));
  M2C_PARALLEL_FOR
  for (int64_t bi = 0; bi < n_blocks; ++bi) {
    std::vector<float> masked;
    for (int64_t t = bi * block; t < std::min(s.rows, (bi + 1) * block); ++t) pick.frame(s.row(t), K, masked, parts[bi]);
  }
  return concat_parts(parts);
}

// y: (N,) -> peaks of stft_magnitude(y, sc, 1), frame by frame (no magnitude spectrogram stored).
Pitches stft_piptrack(std::span<const float> y, const StftConfig& sc, double sr, const PiptrackConfig& c) {
  const int64_t K = sc.n_fft / 2 + 1;
  const PeakPicker pick(K, sr, sc.n_fft, c);
  // Frames in fixed blocks of 64 (in order within a block), peaks concatenated in frame order.
  constexpr int64_t kBlock = 64;
  const int64_t frames = y.empty() ? 0 : stft_frames(static_cast<int64_t>(y.size()), sc);
  std::vector<Pitches> parts(static_cast<size_t>((frames + kBlock - 1) / kBlock));
  thread_local std::vector<float> mag, masked, row;
  detail::stft_for_each_frame_blocked(
      y, sc, kBlock,
      [&](int64_t, int64_t) {
        mag.resize(static_cast<size_t>(K));
        row.resize(static_cast<size_t>(2 * K));
      },
      [&](int64_t t, int, const std::complex<double>* f) {
        // stft_magnitude's values
        detail::round_bins_c64(reinterpret_cast<const double*>(f), K, row.data());
        detail::abs_c64(row.data(), K, mag.data());
        pick.frame(mag.data(), K, masked, parts[t / kBlock]);
      },
      [](int64_t, int64_t) {});
  return concat_parts(parts);
}

namespace {
// np.median of float32 values (mean of the two middle values in float32).
float median_f32(std::vector<float> v) {
  const size_t n = v.size();
  std::nth_element(v.begin(), v.begin() + n / 2, v.end());
  const float hi = v[n / 2];
  if (n % 2) return hi;
  const float lo = *std::max_element(v.begin(), v.begin() + n / 2);
  return (lo + hi) / 2.0f;
}
}  // namespace

double estimate_tuning(const MatF& s, double sr, int n_fft, const TuningConfig& c, int64_t* n_pitches) {
  return tuning_from_pitches(piptrack(s, sr, n_fft, c.piptrack), c, n_pitches);
}

double estimate_tuning_stft(std::span<const float> y, const StftConfig& sc, double sr, const TuningConfig& c,
                            int64_t* n_pitches) {
  return tuning_from_pitches(stft_piptrack(y, sc, sr, c.piptrack), c, n_pitches);
}

double tuning_from_pitches(const Pitches& p, const TuningConfig& c, int64_t* n_pitches) {
  std::vector<float> mags;
  for (size_t i = 0; i < p.freq.size(); ++i)
    if (p.freq[i] > 0) mags.push_back(p.mag[i]);
  const float threshold = mags.empty() ? 0.0f : median_f32(mags);
  // pitch_tuning: residual of bins_per_octave * log2(f / 27.5) (float32), folded to [-0.5, 0.5).
  const int nb = static_cast<int>(std::ceil(1.0 / c.resolution));
  const std::vector<double> edges = linspace(-0.5, 0.5, nb + 1);
  std::vector<int64_t> counts(static_cast<size_t>(nb), 0);
  int64_t used = 0;
  const float bpo = static_cast<float>(c.bins_per_octave);
  for (size_t i = 0; i < p.freq.size(); ++i) {
    const float f = p.freq[i];
    if (!(f > 0) || !(p.mag[i] >= threshold)) continue;
    const float octs = std::log2(f / 27.5f);
    float r = std::fmod(bpo * octs, 1.0f);
    if (r < 0) r += 1.0f;
    if (r >= 0.5f) r -= 1.0f;
    ++used;
    const double rd = r;
    if (rd < edges[0] || rd > edges[nb]) continue;
    int64_t j = std::upper_bound(edges.begin(), edges.end(), rd) - edges.begin() - 1;
    if (j >= nb) j = nb - 1;  // the last bin includes its right edge
    ++counts[j];
  }
  if (n_pitches) *n_pitches = used;
  if (used == 0) return 0.0;  // librosa warns and returns 0
  const int64_t best = std::max_element(counts.begin(), counts.end()) - counts.begin();
  return edges[best];
}

}  // namespace m2c::audio
