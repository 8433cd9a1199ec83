// Private to src/audio: frame drivers shared by the fused stages (STFT -> magnitude/mel/CQT basis,
// masks -> inverse STFT). They perform exactly the floating-point operations of stft() / istft()
// in spectral.cpp, so a fused stage gives the same bits as the unfused chain, and they write
// disjoint outputs per frame (or per sample range), so results do not depend on the thread count.
#pragma once

#include <algorithm>
#include <array>
#include <complex>
#include <limits>
#include <span>
#include <vector>

#include "m2c/audio/fft.h"
#include "m2c/audio/spectral.h"
#include "m2c/base/error.h"
#include "m2c/base/parallel.h"

namespace m2c::audio::detail {

// The analysis/synthesis window of win_length centre-padded to n_fft (librosa util.pad_center).
std::vector<double> stft_window(const StftConfig& c);
// Validates n_fft / hop / win_length / pad_mode (one-line m2c::Error).
void check_stft_config(const StftConfig& c);

// Forward STFT driver: for each frame t (in parallel, disjoint per t), the windowed frame of y is
// transformed in double and per_frame(t, freq) is called with the n_fft/2+1 double bins (still in
// this thread's FFT buffer). Rounding to complex64 is the callback's job (round_c64 below).
template <class PerFrame>
void stft_for_each_frame(std::span<const float> y, const StftConfig& c, PerFrame&& per_frame) {
  check_stft_config(c);
  const int64_t n = static_cast<int64_t>(y.size());
  M2C_CHECK(n >= 1, "stft: empty signal");
  const int64_t frames = stft_frames(n, c);
  const std::vector<double> w = stft_window(c);
  const int64_t off = c.center ? c.n_fft / 2 : 0;
  const bool reflect = c.pad_mode == "reflect";
  const int nfft = c.n_fft;
  M2C_PARALLEL_FOR
  for (int64_t t = 0; t < frames; ++t) {
    RealFft& fft = thread_real_fft(nfft);
    double* in = fft.time();
    const int64_t start = t * c.hop_length - off;
    if (start >= 0 && start + nfft <= n) {  // interior frame: no padding
      const float* src = y.data() + start;
      for (int j = 0; j < nfft; ++j) in[j] = w[j] * static_cast<double>(src[j]);
    } else {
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
    fft.forward();
    per_frame(t, static_cast<const std::complex<double>*>(fft.freq()));
  }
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
// The segmented form: before a segment's frames, prepare(t0, t1) is called (in the thread that
// then calls fill for frames within [t0, t1)); segments are seg_hops hops long and handed out
// dynamically (results do not depend on which thread runs a segment).
template <int NS, class Prepare, class Fill>
std::array<std::vector<float>, NS> istft_multi_segmented(int64_t frames, const StftConfig& c, int64_t length,
                                                         int64_t seg_hops, Prepare&& prepare, Fill&& fill);

template <int NS, class Fill>
std::array<std::vector<float>, NS> istft_multi(int64_t frames, const StftConfig& c, int64_t length, Fill&& fill) {
  return istft_multi_segmented<NS>(frames, c, length, 32, [](int64_t, int64_t) {}, fill);
}

template <int NS, class Prepare, class Fill>
std::array<std::vector<float>, NS> istft_multi_segmented(int64_t frames, const StftConfig& c, int64_t length,
                                                         int64_t seg_hops, Prepare&& prepare, Fill&& fill) {
  check_stft_config(c);
  M2C_CHECK(frames >= 1, "istft: no frames");
  const int nfft = c.n_fft;
  const int64_t hop = c.hop_length;
  const int64_t bins = nfft / 2 + 1;
  const std::vector<double> w = stft_window(c);
  std::vector<double> w2(w.size());
  for (size_t j = 0; j < w.size(); ++j) w2[j] = w[j] * w[j];
  const int64_t n_out = nfft + hop * (frames - 1);
  const int64_t h = c.center ? nfft / 2 : 0;
  const int64_t natural = c.center ? std::max<int64_t>(0, n_out - 2 * h) : n_out;
  const int64_t len = length >= 0 ? length : natural;
  const int64_t keep = std::min(len, natural);  // output samples taken from the overlap-add
  std::array<std::vector<float>, NS> out;
  for (auto& v : out) v.assign(static_cast<size_t>(len), 0.0f);
  const float tiny = std::numeric_limits<float>::min();
  const double inv_n = 1.0 / nfft;
  // Segments of the kept range [h, h + keep) of the overlap-add buffer.
  const int64_t seg = std::max<int64_t>(1, seg_hops) * hop;
  const int64_t n_segs = (keep + seg - 1) / seg;
  M2C_PARALLEL_FOR_DYNAMIC
  for (int64_t si = 0; si < n_segs; ++si) {
    const int64_t a = h + si * seg, b = std::min(h + keep, a + seg);  // buffer samples [a, b)
    thread_local std::vector<float> acc, wss;
    thread_local std::vector<std::complex<double>> spectra;
    acc.assign(static_cast<size_t>(NS * (b - a)), 0.0f);
    wss.assign(static_cast<size_t>(b - a), 0.0f);
    spectra.resize(static_cast<size_t>(NS * bins));
    RealFft& fft = thread_real_fft(nfft);
    std::complex<double>* fs[NS];
    for (int s = 0; s < NS; ++s) fs[s] = spectra.data() + s * bins;
    // frames t with [t hop, t hop + nfft) meeting [a, b)
    const int64_t t0 = std::max<int64_t>(0, (a - nfft) / hop), t1 = std::min(frames, (b - 1) / hop + 1);
    prepare(t0, t1);
    for (int64_t t = t0; t < t1; ++t) {
      const int64_t f0 = t * hop;
      const int64_t j0 = std::max<int64_t>(0, a - f0), j1 = std::min<int64_t>(nfft, b - f0);
      if (j0 >= j1) continue;
      float* ws = wss.data() + (f0 - a);
      for (int64_t j = j0; j < j1; ++j) ws[j] = static_cast<float>(static_cast<double>(ws[j]) + w2[j]);
      fill(t, fs);  // bins [0, n_fft/2] of every signal
      for (int s = 0; s < NS; ++s) {
        std::copy(fs[s], fs[s] + bins, fft.freq());
        fft.inverse();
        const double* x = fft.time();
        float* dst = acc.data() + s * (b - a) + (f0 - a);
        for (int64_t j = j0; j < j1; ++j)
          dst[j] = static_cast<float>(static_cast<double>(dst[j]) + w[j] * (x[j] * inv_n));
      }
    }
    for (int s = 0; s < NS; ++s) {
      const float* src = acc.data() + s * (b - a);
      float* o = out[s].data() + (a - h);
      for (int64_t i = 0; i < b - a; ++i) o[i] = wss[i] > tiny ? src[i] / wss[i] : src[i];
    }
  }
  return out;
}

}  // namespace m2c::audio::detail
