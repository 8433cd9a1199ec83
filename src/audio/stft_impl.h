// Private to src/audio: frame drivers shared by the fused stages (STFT -> magnitude/mel/CQT basis,
// masks -> inverse STFT). They perform exactly the floating-point operations of stft() / istft()
// in spectral.cpp, so a fused stage gives the same bits as the unfused chain, and they write
// disjoint outputs per frame (or per sample range), so results do not depend on the thread count.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <complex>
#include <limits>
#include <memory>
#include <span>
#include <vector>
#ifdef __AVX512F__
#include <immintrin.h>
#endif

#include "m2c/audio/fft.h"
#include "m2c/audio/spectral.h"
#include "m2c/base/error.h"
#include "m2c/base/parallel.h"

namespace m2c::audio::detail {

// The analysis/synthesis window of win_length centre-padded to n_fft (librosa util.pad_center),
// built once per (window, win_length, n_fft) and shared.
std::shared_ptr<const std::vector<double>> stft_window(const StftConfig& c);
// Validates n_fft / hop / win_length / pad_mode (one-line m2c::Error).
void check_stft_config(const StftConfig& c);

// Windowed frame t of y (centre padding per c) into `in` (n_fft doubles).
inline void stft_load_frame(std::span<const float> y, const StftConfig& c, const double* w, int64_t t, double* in) {
  const int64_t n = static_cast<int64_t>(y.size());
  const int64_t off = c.center ? c.n_fft / 2 : 0;
  const int nfft = c.n_fft;
  const int64_t start = t * c.hop_length - off;
  if (start >= 0 && start + nfft <= n) {  // interior frame: no padding
    const float* src = y.data() + start;
    if (c.window == "ones" && c.win_length == nfft) {  // w = 1 everywhere: 1.0 * x is x exactly
      for (int j = 0; j < nfft; ++j) in[j] = static_cast<double>(src[j]);
    } else {
      for (int j = 0; j < nfft; ++j) in[j] = w[j] * static_cast<double>(src[j]);
    }
  } else {
    const bool reflect = c.pad_mode == "reflect";
    for (int j = 0; j < nfft; ++j) {
      const int64_t i = start + j;
      float s;
      if (i >= 0 && i < n) {
        s = y[i];
      } else {
        s = reflect ? y[reflect_index(i, n)] : 0.0f;
      }
      in[j] = w[j] * static_cast<double>(s);
    }
  }
}

// The forward STFT in fixed blocks of `block` frames (parallel over blocks, disjoint per
// block): begin(t0, t1), then per_frame(t, t - t0, freq) for t in [t0, t1) in order, then
// end(t0, t1), all in one thread. Block boundaries do not depend on the thread count.
template <class Begin, class PerFrame, class End>
void stft_for_each_frame_blocked(std::span<const float> y, const StftConfig& c, int64_t block, Begin&& begin,
                                 PerFrame&& per_frame, End&& end) {
  check_stft_config(c);
  const int64_t n = static_cast<int64_t>(y.size());
  M2C_CHECK(n >= 1, "stft: empty signal");
  M2C_CHECK(block >= 1, "stft: block must be >= 1");
  const int64_t frames = stft_frames(n, c);
  const std::shared_ptr<const std::vector<double>> wp = stft_window(c);
  const double* w = wp->data();
  const int nfft = c.n_fft;
  const int64_t n_blocks = (frames + block - 1) / block;
  M2C_PARALLEL_FOR
  for (int64_t bi = 0; bi < n_blocks; ++bi) {
    const int64_t t0 = bi * block, t1 = std::min(frames, t0 + block);
    RealFft& fft = thread_real_fft(nfft);
    begin(t0, t1);
    for (int64_t t = t0; t < t1; ++t) {
      stft_load_frame(y, c, w, t, fft.time());
      fft.forward();
      per_frame(t, static_cast<int>(t - t0), static_cast<const std::complex<double>*>(fft.freq()));
    }
    end(t0, t1);
  }
}

// Forward STFT driver: for each frame t (in parallel, disjoint per t), the windowed frame of y is
// transformed in double and per_frame(t, freq) is called with the n_fft/2+1 double bins (still in
// this thread's FFT buffer). Rounding to complex64 is the callback's job (round_c64 below).
template <class PerFrame>
void stft_for_each_frame(std::span<const float> y, const StftConfig& c, PerFrame&& per_frame) {
  stft_for_each_frame_blocked(
      y, c, 1, [](int64_t, int64_t) {},
      [&](int64_t t, int, const std::complex<double>* freq) { per_frame(t, freq); },
      [](int64_t, int64_t) {});
}

// Mel rows of `rows` magnitude rows (mag row r at mag + r * stride, fb.fb.cols values):
// out row r = apply_filterbank(fb, mag^2) row r, the bits of apply_filterbank_power.
void filterbank_power_from_magnitude(const Filterbank& fb, const float* mag, int64_t rows, int64_t stride,
                                     float* out);

// |z| of n complex64 values v = (re, im) pairs: out[k] = float32(sqrt(double(re)^2 + double(im)^2)),
// magnitude()'s bits (IEEE mul, add and sqrt in double, rounded once; 8 at a time with AVX-512:
// the scalar std::sqrt loop is not vectorised because of errno).
inline void abs_c64(const float* v, int64_t n, float* out) {
  int64_t k = 0;
#ifdef __AVX512F__
  const __m512i even = _mm512_setr_epi64(0, 2, 4, 6, 8, 10, 12, 14);
  const __m512i odd = _mm512_setr_epi64(1, 3, 5, 7, 9, 11, 13, 15);
  for (; k + 8 <= n; k += 8) {
    const __m512 z = _mm512_loadu_ps(v + 2 * k);  // re0 im0 ... re7 im7
    // maskz forms: GCC 12 flags _mm512_undefined_* as maybe-uninitialized
    const __m512d lo = _mm512_maskz_cvtps_pd(0xFF, _mm512_maskz_extractf32x8_ps(0xFF, z, 0));
    const __m512d hi = _mm512_maskz_cvtps_pd(0xFF, _mm512_maskz_extractf32x8_ps(0xFF, z, 1));
    const __m512d re = _mm512_permutex2var_pd(lo, even, hi), im = _mm512_permutex2var_pd(lo, odd, hi);
    const __m512d s = _mm512_add_pd(_mm512_mul_pd(re, re), _mm512_mul_pd(im, im));
    _mm256_storeu_ps(out + k, _mm512_maskz_cvtpd_ps(0xFF, _mm512_maskz_sqrt_pd(0xFF, s)));
  }
#endif
  for (; k < n; ++k) {
    const double re = v[2 * k], im = v[2 * k + 1];
    out[k] = static_cast<float>(std::sqrt(re * re + im * im));
  }
}

// n double bins (re, im pairs) rounded to complex64 into c (2n floats), as stft() stores them.
inline void round_bins_c64(const double* fd, int64_t n, float* c) {
  for (int64_t j = 0; j < 2 * n; ++j) c[j] = static_cast<float>(fd[j]);
}

// A double spectrum bin rounded to complex64 and widened back (what stft() stores and later
// stages read).
inline std::complex<double> round_c64(std::complex<double> v) {
  return {static_cast<double>(static_cast<float>(v.real())), static_cast<double>(static_cast<float>(v.imag()))};
}

// Inverse STFT of NS spectrograms of `frames` frames at once (librosa 0.8.1 istft, as istft()):
// fill(t, freq) writes frame t's n_fft/2+1 bins of each signal s into freq[s] (double values of
// complex64 numbers); it may be called more than once per frame. Each irfft (double) is scaled by
// 1/n_fft and the window, then overlap-added into float32 in increasing frame order per sample,
// divided by the float32 window sum-square where it exceeds tiny(float32), centre-trimmed and
// fixed to `length` (< 0: natural).
// Parallel over fixed segments of output samples (one parallel region): a segment streams the
// frames touching it in increasing t, so every sample sees exactly librosa's addition order;
// frames straddling two segments are transformed by both.
// The segmented form: before a segment's frames, prepare(si, n_segs, t0, t1) is called for
// segment si of n_segs (in the thread that then calls fill for frames within [t0, t1)); segment
// si holds the output samples [si seg_hops hop, (si + 1) seg_hops hop) and the segments are handed
// out dynamically (results depend neither on which thread runs a segment nor on seg_hops).
template <int NS, class Prepare, class Fill>
std::array<UninitVector<float>, NS> istft_multi_segmented(int64_t frames, const StftConfig& c, int64_t length,
                                                         int64_t seg_hops, Prepare&& prepare, Fill&& fill);

template <int NS, class Fill>
std::array<UninitVector<float>, NS> istft_multi(int64_t frames, const StftConfig& c, int64_t length, Fill&& fill) {
  return istft_multi_segmented<NS>(frames, c, length, 32, [](int64_t, int64_t, int64_t, int64_t) {}, fill);
}

template <int NS, class Prepare, class Fill>
std::array<UninitVector<float>, NS> istft_multi_segmented(int64_t frames, const StftConfig& c, int64_t length,
                                                         int64_t seg_hops, Prepare&& prepare, Fill&& fill) {
  check_stft_config(c);
  M2C_CHECK(frames >= 1, "istft: no frames");
  const int nfft = c.n_fft;
  const int64_t hop = c.hop_length;
  const std::shared_ptr<const std::vector<double>> wp = stft_window(c);
  const std::vector<double>& w = *wp;
  std::vector<double> w2(w.size());
  for (size_t j = 0; j < w.size(); ++j) w2[j] = w[j] * w[j];
  const int64_t n_out = nfft + hop * (frames - 1);
  const int64_t h = c.center ? nfft / 2 : 0;
  const int64_t natural = c.center ? std::max<int64_t>(0, n_out - 2 * h) : n_out;
  const int64_t len = length >= 0 ? length : natural;
  const int64_t keep = std::min(len, natural);  // output samples taken from the overlap-add
  // Not zero-filled by this thread: the segments write [0, keep) in parallel (first touch there),
  // and only the tail past the natural length is zeroed here.
  std::array<UninitVector<float>, NS> out;
  for (auto& v : out) {
    v.resize(static_cast<size_t>(len));
    std::fill(v.begin() + keep, v.end(), 0.0f);
  }
  const float tiny = std::numeric_limits<float>::min();
  const double inv_n = 1.0 / nfft;
  // Segments of the kept range [h, h + keep) of the overlap-add buffer.
  const int64_t seg = std::max<int64_t>(1, seg_hops) * hop;
  const int64_t n_segs = (keep + seg - 1) / seg;
  // The float32 window sum-square of segment si, accumulated frame by frame in increasing t.
  auto segment_wss = [&](int64_t si, std::vector<float>& wss) {
    const int64_t a = h + si * seg, b = std::min(h + keep, a + seg);
    wss.assign(static_cast<size_t>(b - a), 0.0f);
    const int64_t t0 = std::max<int64_t>(0, (a - nfft) / hop), t1 = std::min(frames, (b - 1) / hop + 1);
    for (int64_t t = t0; t < t1; ++t) {
      const int64_t f0 = t * hop;
      const int64_t j0 = std::max<int64_t>(0, a - f0), j1 = std::min<int64_t>(nfft, b - f0);
      float* ws = wss.data() + (f0 - a);
      for (int64_t j = j0; j < j1; ++j) ws[j] = static_cast<float>(static_cast<double>(ws[j]) + w2[j]);
    }
  };
  // A full segment whose frames are all present sees the same frame offsets as any other such
  // segment (segments are whole hops apart), hence the same sum-square bits: computed once.
  auto regular = [&](int64_t si) {
    const int64_t a = h + si * seg, b = a + seg;
    return b <= h + keep && a - nfft >= 0 && (b - 1) / hop + 1 <= frames;
  };
  std::vector<float> regular_wss;
  for (int64_t si = 0; si < n_segs; ++si)
    if (regular(si)) {
      segment_wss(si, regular_wss);
      break;
    }
  M2C_PARALLEL_FOR_DYNAMIC
  for (int64_t si = 0; si < n_segs; ++si) {
    const int64_t a = h + si * seg, b = std::min(h + keep, a + seg);  // buffer samples [a, b)
    thread_local std::vector<float> acc, wss;
    acc.assign(static_cast<size_t>(NS * (b - a)), 0.0f);
    const bool reg = regular(si);
    if (!reg) segment_wss(si, wss);
    const float* wsp = reg ? regular_wss.data() : wss.data();
    // One FFT buffer per signal: fill() writes the spectra straight into them (no copies). Signal
    // 0 uses this thread's shared RealFft, the others this thread's own extra ones.
    thread_local std::vector<std::unique_ptr<RealFft>> extra;
    RealFft* ffts[NS];
    ffts[0] = &thread_real_fft(nfft);
    for (int s = 1; s < NS; ++s) {
      if (static_cast<int>(extra.size()) < s) extra.resize(static_cast<size_t>(s));
      if (!extra[s - 1] || extra[s - 1]->n() != nfft) extra[s - 1] = std::make_unique<RealFft>(nfft);
      ffts[s] = extra[s - 1].get();
    }
    std::complex<double>* fs[NS];
    // frames t with [t hop, t hop + nfft) meeting [a, b)
    const int64_t t0 = std::max<int64_t>(0, (a - nfft) / hop), t1 = std::min(frames, (b - 1) / hop + 1);
    prepare(si, n_segs, t0, t1);
    for (int64_t t = t0; t < t1; ++t) {
      const int64_t f0 = t * hop;
      const int64_t j0 = std::max<int64_t>(0, a - f0), j1 = std::min<int64_t>(nfft, b - f0);
      if (j0 >= j1) continue;
      for (int s = 0; s < NS; ++s) fs[s] = ffts[s]->freq();  // (prepare may have used ffts[0])
      fill(t, fs);  // bins [0, n_fft/2] of every signal
      for (int s = 0; s < NS; ++s) {
        ffts[s]->inverse();
        const double* x = ffts[s]->time();
        float* dst = acc.data() + s * (b - a) + (f0 - a);
        for (int64_t j = j0; j < j1; ++j)
          dst[j] = static_cast<float>(static_cast<double>(dst[j]) + w[j] * (x[j] * inv_n));
      }
    }
    for (int s = 0; s < NS; ++s) {
      const float* src = acc.data() + s * (b - a);
      float* o = out[s].data() + (a - h);
      for (int64_t i = 0; i < b - a; ++i) o[i] = wsp[i] > tiny ? src[i] / wsp[i] : src[i];
    }
  }
  return out;
}

}  // namespace m2c::audio::detail
