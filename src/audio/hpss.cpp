// Median-filter HPSS (see hpss.h).
#include "numpy_rounding.h"  // first: no FMA contraction (numpy rounding)

#include "m2c/audio/hpss.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#ifdef __AVX512F__
#include <immintrin.h>
#endif
#include <limits>

#include "m2c/base/error.h"
#include "m2c/base/parallel.h"

namespace m2c::audio {

namespace {

// scipy.ndimage 'reflect' (d c b a | a b c d), for any i.
inline int64_t scipy_reflect(int64_t i, int64_t n) {
  if (i >= 0 && i < n) return i;
  if (i < 0 && i >= -n) return -i - 1;
  if (i >= n && i < 2 * n) return 2 * n - 1 - i;
  const int64_t p = 2 * n;
  int64_t m = i % p;
  if (m < 0) m += p;
  return m < n ? m : p - 1 - m;
}

// Sliding median of one row: x (n,) -> out (n,), window `size` (odd). The window is kept sorted
// in `win` (size + 1 slots, the last a +inf sentinel); ranks are found by branch-free counting.
void sliding_median(const float* x_in, int64_t n, int size, float* out, float* win, std::vector<float>& ext) {
  const int h = size / 2;
  ext.resize(static_cast<size_t>(n + 2 * h));
  for (int64_t i = -h; i < n + h; ++i) ext[i + h] = x_in[scipy_reflect(i, n)];
  const float* x = ext.data() + h;  // x[i] valid for -h <= i < n + h
  for (int j = 0; j < size; ++j) win[j] = x[j - h];
  std::sort(win, win + size);
  win[size] = std::numeric_limits<float>::infinity();
  out[0] = win[h];
  for (int64_t t = 1; t < n; ++t) {
    const float old = x[t - 1 - h];
    const float nw = x[t + h];
    if (old != nw) {
      int p = 0, q = 0;  // p: index of `old` (first equal); q: elements below `nw`
      for (int j = 0; j <= size; ++j) {
        p += win[j] < old;
        q += win[j] < nw;
      }
      if (nw > old) {  // remove win[p], shift (p, q) left, put nw at q-1
        std::memmove(win + p, win + p + 1, sizeof(float) * static_cast<size_t>(q - 1 - p));
        win[q - 1] = nw;
      } else {  // shift [q, p) right, put nw at q
        std::memmove(win + q + 1, win + q, sizeof(float) * static_cast<size_t>(p - q));
        win[q] = nw;
      }
    }
    out[t] = win[h];
  }
}

#ifdef __AVX512F__
// The same sliding median with the sorted window held in two AVX-512 registers (32 lanes, unused
// lanes +inf): ranks by compare + popcount, removal/insertion as one two-table permute. size <= 31.
void sliding_median_avx512(const float* x_in, int64_t n, int size, float* out, std::vector<float>& ext) {
  const int h = size / 2;
  ext.resize(static_cast<size_t>(n + 2 * h));
  for (int64_t i = -h; i < n + h; ++i) ext[i + h] = x_in[scipy_reflect(i, n)];
  const float* x = ext.data() + h;
  alignas(64) float buf[32];
  for (int j = 0; j < 32; ++j) buf[j] = j < size ? x[j - h] : std::numeric_limits<float>::infinity();
  std::sort(buf, buf + size);
  __m512 lo = _mm512_load_ps(buf), hi = _mm512_load_ps(buf + 16);
  const __m512i iota_lo = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
  const __m512i iota_hi = _mm512_add_epi32(iota_lo, _mm512_set1_epi32(16));
  const __m512i one = _mm512_set1_epi32(1);
  const __m512i hidx = _mm512_set1_epi32(h);
  auto median = [&]() { return _mm512_cvtss_f32(_mm512_permutex2var_ps(lo, hidx, hi)); };
  out[0] = median();
  for (int64_t t = 1; t < n; ++t) {
    const float old = x[t - 1 - h], nw = x[t + h];
    if (old != nw) {
      const __m512 vo = _mm512_set1_ps(old), vn = _mm512_set1_ps(nw);
      const int p = _mm_popcnt_u32(_mm512_cmp_ps_mask(lo, vo, _CMP_LT_OQ)) +
                    _mm_popcnt_u32(_mm512_cmp_ps_mask(hi, vo, _CMP_LT_OQ));
      const int q = _mm_popcnt_u32(_mm512_cmp_ps_mask(lo, vn, _CMP_LT_OQ)) +
                    _mm_popcnt_u32(_mm512_cmp_ps_mask(hi, vn, _CMP_LT_OQ));
      __m512i slo, shi;
      int ins;
      if (nw > old) {  // lanes [p, q-1) take lane j+1, lane q-1 gets nw
        ins = q - 1;
        const __m512i vp = _mm512_set1_epi32(p), vi = _mm512_set1_epi32(ins);
        const __mmask16 mlo = _mm512_cmpge_epi32_mask(iota_lo, vp) & _mm512_cmplt_epi32_mask(iota_lo, vi);
        const __mmask16 mhi = _mm512_cmpge_epi32_mask(iota_hi, vp) & _mm512_cmplt_epi32_mask(iota_hi, vi);
        slo = _mm512_mask_add_epi32(iota_lo, mlo, iota_lo, one);
        shi = _mm512_mask_add_epi32(iota_hi, mhi, iota_hi, one);
      } else {  // lanes (q, p] take lane j-1, lane q gets nw
        ins = q;
        const __m512i vp = _mm512_set1_epi32(p), vi = _mm512_set1_epi32(ins);
        const __mmask16 mlo = _mm512_cmpgt_epi32_mask(iota_lo, vi) & _mm512_cmple_epi32_mask(iota_lo, vp);
        const __mmask16 mhi = _mm512_cmpgt_epi32_mask(iota_hi, vi) & _mm512_cmple_epi32_mask(iota_hi, vp);
        slo = _mm512_mask_sub_epi32(iota_lo, mlo, iota_lo, one);
        shi = _mm512_mask_sub_epi32(iota_hi, mhi, iota_hi, one);
      }
      const __m512i vi = _mm512_set1_epi32(ins);
      __m512 nlo = _mm512_permutex2var_ps(lo, slo, hi);
      __m512 nhi = _mm512_permutex2var_ps(lo, shi, hi);
      nlo = _mm512_mask_mov_ps(nlo, _mm512_cmpeq_epi32_mask(iota_lo, vi), vn);
      nhi = _mm512_mask_mov_ps(nhi, _mm512_cmpeq_epi32_mask(iota_hi, vi), vn);
      lo = nlo;
      hi = nhi;
    }
    out[t] = median();
  }
}
#endif

}  // namespace

MatF transpose(const MatF& x) {
  MatF out(x.cols, x.rows);
  const int64_t B = 32;
  for (int64_t r0 = 0; r0 < x.rows; r0 += B)
    for (int64_t c0 = 0; c0 < x.cols; c0 += B)
      for (int64_t r = r0; r < std::min(x.rows, r0 + B); ++r)
        for (int64_t c = c0; c < std::min(x.cols, c0 + B); ++c) out(c, r) = x(r, c);
  return out;
}

// x: (R, C) -> (R, C), median along C.
MatF median_filter_rows(const MatF& x, int size) {
  M2C_CHECK(size >= 1 && size % 2 == 1, "median_filter: size must be odd and >= 1, got ", size);
  MatF out(x.rows, x.cols);
  if (x.cols == 0) return out;
  M2C_PARALLEL_FOR
  for (int64_t r = 0; r < x.rows; ++r) {
    std::vector<float> win(static_cast<size_t>(size) + 1), ext;
#ifdef __AVX512F__
    if (size <= 31) {
      sliding_median_avx512(x.row(r), x.cols, size, out.row(r), ext);
      continue;
    }
#endif
    sliding_median(x.row(r), x.cols, size, out.row(r), win.data(), ext);
  }
  return out;
}

// d: (T, K) complex64 -> harmonic and percussive complex64 spectra.
HpssSpectra hpss_spectra(const MatCF& d, const HpssConfig& c) {
  const MatF s = magnitude(d, 1.0);                                          // |D|, float32
  const MatF harm = transpose(median_filter_rows(transpose(s), c.kernel_harmonic));  // along time
  const MatF perc = median_filter_rows(s, c.kernel_percussive);              // along frequency
  const float tiny = std::numeric_limits<float>::min();
  const bool split_zeros = c.margin_harmonic == 1.0 && c.margin_percussive == 1.0;
  const float mh = static_cast<float>(c.margin_harmonic), mp = static_cast<float>(c.margin_percussive);
  const float pw = static_cast<float>(c.power);
  const bool square = c.power == 2.0;
  HpssSpectra out{MatCF(d.rows, d.cols), MatCF(d.rows, d.cols)};
  // softmask(X, X_ref): Z = max(X, X_ref); bad = Z < tiny; mask = (X/Z)^p / ((X/Z)^p + (X_ref/Z)^p).
  const int64_t n = static_cast<int64_t>(d.v.size());
  if (square && split_zeros) {
    // The preset's case as one branch-free (vectorisable) loop.
    const float* hv = harm.v.data();
    const float* pv = perc.v.data();
    const float* sv = s.v.data();
    const float* dv = reinterpret_cast<const float*>(d.v.data());
    float* oh = reinterpret_cast<float*>(out.harmonic.v.data());
    float* op = reinterpret_cast<float*>(out.percussive.v.data());
    M2C_PARALLEL_FOR
    for (int64_t i = 0; i < n; ++i) {
      const float h = hv[i], p = pv[i], m = sv[i];
      const bool bad = std::max(h, p) < tiny;
      const float z = bad ? 1.0f : std::max(h, p);
      const float a = h / z, b = p / z;
      const float pa = a * a, pb = b * b;
      const float mask_h = bad ? 0.5f : pa / (pa + pb);
      const float mask_p = bad ? 0.5f : pb / (pb + pa);
      // phase = exp(1j angle(D)) = D / |D| (1 where D = 0); librosa's cos/sin(atan2) route differs
      // from this by at most a float32 ulp.
      const float inv = m > 0 ? 1.0f / m : 0.0f;
      const float pr = m > 0 ? dv[2 * i] * inv : 1.0f, pi = dv[2 * i + 1] * inv;
      const float ah = m * mask_h, ap = m * mask_p;
      oh[2 * i] = ah * pr;
      oh[2 * i + 1] = ah * pi;
      op[2 * i] = ap * pr;
      op[2 * i + 1] = ap * pi;
    }
    return out;
  }
  auto softmask = [&](float x, float ref) -> float {
    float z = std::max(x, ref);
    if (z < tiny) return split_zeros ? 0.5f : (square ? x * x : std::pow(x, pw));  // Z := 1 there
    const float a = x / z, b = ref / z;
    const float pa = square ? a * a : std::pow(a, pw);
    const float pb = square ? b * b : std::pow(b, pw);
    return pa / (pa + pb);
  };
  M2C_PARALLEL_FOR
  for (int64_t i = 0; i < n; ++i) {
    const float h = harm.v[i], p = perc.v[i];
    const float mask_h = softmask(h, p * mh);
    const float mask_p = softmask(p, h * mp);
    const float re = d.v[i].real(), im = d.v[i].imag(), m = s.v[i];
    const float pr = m > 0 ? re / m : 1.0f, pi = m > 0 ? im / m : 0.0f;
    const float ah = s.v[i] * mask_h, ap = s.v[i] * mask_p;
    out.harmonic.v[i] = ComplexF(ah * pr, ah * pi);
    out.percussive.v[i] = ComplexF(ap * pr, ap * pi);
  }
  return out;
}

HpssSignals hpss(std::span<const float> y, const StftConfig& sc, const HpssConfig& c, const MatCF* d) {
  MatCF own;
  if (!d) {
    own = stft(y, sc);
    d = &own;
  }
  const HpssSpectra hs = hpss_spectra(*d, c);
  const int64_t n = static_cast<int64_t>(y.size());
  return HpssSignals{istft(hs.harmonic, sc, n), istft(hs.percussive, sc, n)};
}

}  // namespace m2c::audio
