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
#include "stft_impl.h"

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
constexpr int kMaxVerticalWindow = 63;

// Sliding median of 16 independent lanes along one axis ("vertical": lane l is one row or
// column, the window slides over positions). load(i) returns the 16 lane values at position i for
// -h <= i < n + h (edges already reflected), store(t, v) receives the medians of position t.
// The window is kept sorted per lane in w[0..size) (w[size] = +inf). Removing `o` (present) and
// inserting `v` is a branch-free sweep: r[j] = w[j] < o ? w[j] : w[j+1] drops the first copy of
// o, then w'[j] = min(r[j], max(r[j-1], v)) inserts v (r[-1] = -inf). Ties are equal floats, so
// the medians are exactly scipy's.
// min/max without _mm512_undefined_ps (GCC 12 flags it under -Wmaybe-uninitialized).
inline __m512 vmin(__m512 a, __m512 b) { return _mm512_mask_min_ps(a, 0xFFFF, a, b); }
inline __m512 vmax(__m512 a, __m512 b) { return _mm512_mask_max_ps(a, 0xFFFF, a, b); }

// The sliding state of one 16-lane group; positions are advanced in any number of chunks, so a
// caller can interleave many groups over a tile of positions that stays in cache.
struct alignas(64) VerticalMedian16 {
  __m512 w[kMaxVerticalWindow + 1];
  int size = 0, h = 0;

  template <class Load>
  void init(int sz, Load&& load) {  // window of position 0
    size = sz;
    h = sz / 2;
    const __m512 inf = _mm512_set1_ps(std::numeric_limits<float>::infinity());
    const __m512 ninf = _mm512_set1_ps(-std::numeric_limits<float>::infinity());
    for (int j = 0; j <= kMaxVerticalWindow; ++j) w[j] = inf;  // all slots (also silences -Wmaybe-uninitialized)
    for (int64_t i = -h; i <= h; ++i) {
      const __m512 v = load(i);
      __m512 prev = ninf;
      for (int j = 0; j < size; ++j) {
        const __m512 cur = w[j];
        w[j] = vmin(cur, vmax(prev, v));
        prev = cur;
      }
    }
  }
  // Advances from position t - 1 to t: drops load(t - 1 - h), inserts load(t + h).
  template <class Load>
  void step(int64_t t, Load&& load) {
    const __m512 ninf = _mm512_set1_ps(-std::numeric_limits<float>::infinity());
    const __m512 o = load(t - 1 - h), v = load(t + h);
    __m512 prev = ninf;
    for (int j = 0; j < size; ++j) {
      const __m512 r = _mm512_mask_blend_ps(_mm512_cmp_ps_mask(w[j], o, _CMP_LT_OQ), w[j + 1], w[j]);
      w[j] = vmin(r, vmax(prev, v));
      prev = r;
    }
  }
  __m512 median() const { return w[h]; }
};

template <class Load, class Store>
void vertical_median16(int64_t n, int size, Load&& load, Store&& store) {
  VerticalMedian16 st;
  st.init(size, load);
  store(0, st.median());
  for (int64_t t = 1; t < n; ++t) {
    st.step(t, load);
    store(t, st.median());
  }
}

// Row medians (along columns, scipy reflect) of a row-major block x (rows, cols) -> out, in this
// thread: 16 rows per gather group. The same values as median_filter_rows.
void median_rows_block(const float* x, int64_t rows, int64_t cols, int size, float* out) {
  const __m512i base = _mm512_mullo_epi32(_mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15),
                                          _mm512_set1_epi32(static_cast<int>(cols)));
  for (int64_t r0 = 0; r0 < rows; r0 += 16) {
    const int lanes = static_cast<int>(std::min<int64_t>(16, rows - r0));
    const __mmask16 m = static_cast<__mmask16>((1u << lanes) - 1u);
    const float* src = x + r0 * cols;
    float* dst = out + r0 * cols;
    vertical_median16(
        cols, size,
        [&](int64_t i) {
          const __m512i idx = _mm512_add_epi32(base, _mm512_set1_epi32(static_cast<int>(scipy_reflect(i, cols))));
          return _mm512_mask_i32gather_ps(_mm512_setzero_ps(), m, idx, src, 4);
        },
        [&](int64_t t, __m512 v) {
          _mm512_mask_i32scatter_ps(dst, m, _mm512_add_epi32(base, _mm512_set1_epi32(static_cast<int>(t))), v, 4);
        });
  }
}

// Column medians of a tile whose rows are already edge-reflected: tile (n_out + size - 1, cols),
// out row r = the median of tile rows [r, r + size) per column, for r in [0, n_out).
void median_cols_tile(const float* tile, int64_t n_out, int64_t cols, int size, float* out) {
  const int h = size / 2;
  for (int64_t c0 = 0; c0 < cols; c0 += 16) {
    const int lanes = static_cast<int>(std::min<int64_t>(16, cols - c0));
    const __mmask16 m = static_cast<__mmask16>((1u << lanes) - 1u);
    vertical_median16(
        n_out, size, [&](int64_t i) { return _mm512_maskz_loadu_ps(m, tile + (i + h) * cols + c0); },
        [&](int64_t t, __m512 v) { _mm512_mask_storeu_ps(out + t * cols + c0, m, v); });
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
  if (x.cols == 0 || x.rows == 0) return out;
#ifdef __AVX512F__
  if (size <= kMaxVerticalWindow) {
    // 16 rows per lane group: gather x(r0 + l, reflect(i)), scatter the medians.
    const int64_t n = x.cols, groups = (x.rows + 15) / 16;
    M2C_CHECK(x.rows * x.cols < (int64_t{1} << 31), "median_filter: ", x.rows, " x ", x.cols, " is too large");
    M2C_PARALLEL_FOR
    for (int64_t g = 0; g < groups; ++g) {
      const int64_t r0 = 16 * g;
      const int lanes = static_cast<int>(std::min<int64_t>(16, x.rows - r0));
      const __mmask16 m = static_cast<__mmask16>((1u << lanes) - 1u);
      const __m512i base = _mm512_mullo_epi32(
          _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15),
          _mm512_set1_epi32(static_cast<int>(n)));
      const float* src = x.row(r0);
      float* dst = out.row(r0);
      vertical_median16(
          n, size,
          [&](int64_t i) {
            const __m512i idx = _mm512_add_epi32(base, _mm512_set1_epi32(static_cast<int>(scipy_reflect(i, n))));
            return _mm512_mask_i32gather_ps(_mm512_setzero_ps(), m, idx, src, 4);
          },
          [&](int64_t t, __m512 v) {
            _mm512_mask_i32scatter_ps(dst, m, _mm512_add_epi32(base, _mm512_set1_epi32(static_cast<int>(t))), v, 4);
          });
    }
    return out;
  }
#endif
  M2C_PARALLEL_FOR
  for (int64_t r = 0; r < x.rows; ++r) {
    std::vector<float> win(static_cast<size_t>(size) + 1), ext;
    sliding_median(x.row(r), x.cols, size, out.row(r), win.data(), ext);
  }
  return out;
}

// x: (R, C) -> (R, C), median along R.
MatF median_filter_cols(const MatF& x, int size) {
  M2C_CHECK(size >= 1 && size % 2 == 1, "median_filter: size must be odd and >= 1, got ", size);
  if (x.cols == 0 || x.rows == 0) return MatF(x.rows, x.cols);
#ifdef __AVX512F__
  if (size <= kMaxVerticalWindow) {
    // 16 columns per lane group, contiguous (masked) loads of reflected rows. Each task owns 4
    // adjacent groups (64 columns) and advances them tile by tile (64 rows), so the strided rows
    // are read once from memory and reused from cache by the 4 groups.
    MatF out(x.rows, x.cols);
    const int64_t n = x.rows, groups = (x.cols + 15) / 16;
    constexpr int64_t kGroups = 4, kTile = 64;
    const int64_t tasks = (groups + kGroups - 1) / kGroups;
    M2C_PARALLEL_FOR
    for (int64_t task = 0; task < tasks; ++task) {
      const int64_t g0 = task * kGroups, g1 = std::min(groups, g0 + kGroups);
      VerticalMedian16 st[kGroups];
      __mmask16 mask[kGroups];
      for (int64_t g = g0; g < g1; ++g) {
        const int64_t c0 = 16 * g;
        const int lanes = static_cast<int>(std::min<int64_t>(16, x.cols - c0));
        mask[g - g0] = static_cast<__mmask16>((1u << lanes) - 1u);
      }
      for (int64_t t0 = 0; t0 < n; t0 += kTile) {
        const int64_t t1 = std::min(n, t0 + kTile);
        for (int64_t g = g0; g < g1; ++g) {
          const int64_t c0 = 16 * g;
          const __mmask16 m = mask[g - g0];
          VerticalMedian16& s = st[g - g0];
          auto load = [&](int64_t i) { return _mm512_maskz_loadu_ps(m, x.row(scipy_reflect(i, n)) + c0); };
          int64_t t = t0;
          if (t0 == 0) {
            s.init(size, load);
            _mm512_mask_storeu_ps(out.row(0) + c0, m, s.median());
            t = 1;
          }
          for (; t < t1; ++t) {
            s.step(t, load);
            _mm512_mask_storeu_ps(out.row(t) + c0, m, s.median());
          }
        }
      }
    }
    return out;
  }
#endif
  return transpose(median_filter_rows(transpose(x), size));
}

namespace {

// The soft masks of one bin and the masked complex64 values (librosa softmask + D * mask):
// h, p = the two medians, m = |D|, (re, im) = D. Writes harmonic (hr, hi) and percussive (pr_, pi_).
struct MaskParams {
  float tiny, mh, mp, pw;
  bool square, split_zeros;
};

inline MaskParams mask_params(const HpssConfig& c) {
  return MaskParams{std::numeric_limits<float>::min(), static_cast<float>(c.margin_harmonic),
                    static_cast<float>(c.margin_percussive), static_cast<float>(c.power), c.power == 2.0,
                    c.margin_harmonic == 1.0 && c.margin_percussive == 1.0};
}

// softmask(X, X_ref): Z = max(X, X_ref); bad = Z < tiny; mask = (X/Z)^p / ((X/Z)^p + (X_ref/Z)^p).
inline void masked_bin(const MaskParams& q, float h, float p, float m, float re, float im, float* hr, float* hi,
                       float* pr_, float* pi_) {
  float mask_h, mask_p;
  if (q.square && q.split_zeros) {
    // The preset's case, branch-free.
    const bool bad = std::max(h, p) < q.tiny;
    const float z = bad ? 1.0f : std::max(h, p);
    const float a = h / z, b = p / z;
    const float pa = a * a, pb = b * b;
    mask_h = bad ? 0.5f : pa / (pa + pb);
    mask_p = bad ? 0.5f : pb / (pb + pa);
  } else {
    auto softmask = [&](float x, float ref) -> float {
      const float z = std::max(x, ref);
      if (z < q.tiny) return q.split_zeros ? 0.5f : (q.square ? x * x : std::pow(x, q.pw));  // Z := 1 there
      const float a = x / z, b = ref / z;
      const float pa = q.square ? a * a : std::pow(a, q.pw);
      const float pb = q.square ? b * b : std::pow(b, q.pw);
      return pa / (pa + pb);
    };
    mask_h = softmask(h, p * q.mh);
    mask_p = softmask(p, h * q.mp);
  }
  // phase = exp(1j angle(D)) = D / |D| (1 where D = 0); librosa's cos/sin(atan2) route differs
  // from this by at most a float32 ulp.
  float ph_r, ph_i;
  if (q.square && q.split_zeros) {
    const float inv = m > 0 ? 1.0f / m : 0.0f;
    ph_r = m > 0 ? re * inv : 1.0f;
    ph_i = im * inv;
  } else {
    ph_r = m > 0 ? re / m : 1.0f;
    ph_i = m > 0 ? im / m : 0.0f;
  }
  const float ah = m * mask_h, ap = m * mask_p;
  *hr = ah * ph_r;
  *hi = ah * ph_i;
  *pr_ = ap * ph_r;
  *pi_ = ap * ph_i;
}

#ifdef __AVX512F__
// masked_bin for the preset case (power 2, margins 1) on bins [0, n - n % 16), 16 at a time with
// the same float32 operations; writes the two spectra as interleaved (re, im) doubles.
void masked_bins16(int64_t n, const float* hv, const float* pv, const float* mv, const float* dv, double* fh,
                   double* fp) {
  const __m512 tiny = _mm512_set1_ps(std::numeric_limits<float>::min());
  const __m512 one = _mm512_set1_ps(1.0f), half = _mm512_set1_ps(0.5f), zero = _mm512_setzero_ps();
  const __m512i even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
  const __m512i odd = _mm512_add_epi32(even, _mm512_set1_epi32(1));
  const __m512i ilo = _mm512_setr_epi32(0, 16, 1, 17, 2, 18, 3, 19, 4, 20, 5, 21, 6, 22, 7, 23);
  const __m512i ihi = _mm512_add_epi32(ilo, _mm512_set1_epi32(8));
  // interleave a, b and widen (maskz forms: GCC 12 flags _mm512_undefined_* as maybe-uninitialized)
  auto put = [](double* dst, __m512 a, __m512 b, __m512i lo, __m512i hi) {
    const __m512 x0 = _mm512_permutex2var_ps(a, lo, b), x1 = _mm512_permutex2var_ps(a, hi, b);
    _mm512_storeu_pd(dst, _mm512_maskz_cvtps_pd(0xFF, _mm512_maskz_extractf32x8_ps(0xFF, x0, 0)));
    _mm512_storeu_pd(dst + 8, _mm512_maskz_cvtps_pd(0xFF, _mm512_maskz_extractf32x8_ps(0xFF, x0, 1)));
    _mm512_storeu_pd(dst + 16, _mm512_maskz_cvtps_pd(0xFF, _mm512_maskz_extractf32x8_ps(0xFF, x1, 0)));
    _mm512_storeu_pd(dst + 24, _mm512_maskz_cvtps_pd(0xFF, _mm512_maskz_extractf32x8_ps(0xFF, x1, 1)));
  };
  for (int64_t k = 0; k + 16 <= n; k += 16) {
    const __m512 h = _mm512_loadu_ps(hv + k), p = _mm512_loadu_ps(pv + k), m = _mm512_loadu_ps(mv + k);
    const __m512 d0 = _mm512_loadu_ps(dv + 2 * k), d1 = _mm512_loadu_ps(dv + 2 * k + 16);
    const __m512 re = _mm512_permutex2var_ps(d0, even, d1), im = _mm512_permutex2var_ps(d0, odd, d1);
    // std::max(h, p) = h < p ? p : h
    const __m512 mx = _mm512_mask_blend_ps(_mm512_cmp_ps_mask(h, p, _CMP_LT_OQ), h, p);
    const __mmask16 bad = _mm512_cmp_ps_mask(mx, tiny, _CMP_LT_OQ);
    const __m512 z = _mm512_mask_blend_ps(bad, mx, one);
    const __m512 a = _mm512_div_ps(h, z), b = _mm512_div_ps(p, z);
    const __m512 pa = _mm512_mul_ps(a, a), pb = _mm512_mul_ps(b, b);
    const __m512 mask_h = _mm512_mask_blend_ps(bad, _mm512_div_ps(pa, _mm512_add_ps(pa, pb)), half);
    const __m512 mask_p = _mm512_mask_blend_ps(bad, _mm512_div_ps(pb, _mm512_add_ps(pb, pa)), half);
    const __mmask16 pos = _mm512_cmp_ps_mask(m, zero, _CMP_GT_OQ);
    const __m512 inv = _mm512_maskz_div_ps(pos, one, m);
    const __m512 ph_r = _mm512_mask_blend_ps(pos, one, _mm512_mul_ps(re, inv));
    const __m512 ph_i = _mm512_mul_ps(im, inv);
    const __m512 ah = _mm512_mul_ps(m, mask_h), ap = _mm512_mul_ps(m, mask_p);
    put(fh + 2 * k, _mm512_mul_ps(ah, ph_r), _mm512_mul_ps(ah, ph_i), ilo, ihi);
    put(fp + 2 * k, _mm512_mul_ps(ap, ph_r), _mm512_mul_ps(ap, ph_i), ilo, ihi);
  }
}
#endif

}  // namespace

// d: (T, K) complex64 -> harmonic and percussive complex64 spectra.
HpssSpectra hpss_spectra(const MatCF& d, const HpssConfig& c) {
  const MatF s = magnitude(d, 1.0);                                     // |D|, float32
  const MatF harm = median_filter_cols(s, c.kernel_harmonic);           // along time
  const MatF perc = median_filter_rows(s, c.kernel_percussive);         // along frequency
  const MaskParams q = mask_params(c);
  HpssSpectra out{MatCF(d.rows, d.cols), MatCF(d.rows, d.cols)};
  const int64_t n = static_cast<int64_t>(d.v.size());
  const float* dv = reinterpret_cast<const float*>(d.v.data());
  float* oh = reinterpret_cast<float*>(out.harmonic.v.data());
  float* op = reinterpret_cast<float*>(out.percussive.v.data());
  M2C_PARALLEL_FOR
  for (int64_t i = 0; i < n; ++i)
    masked_bin(q, harm.v[i], perc.v[i], s.v[i], dv[2 * i], dv[2 * i + 1], &oh[2 * i], &oh[2 * i + 1], &op[2 * i],
               &op[2 * i + 1]);
  return out;
}

namespace {

// fill(f) of the inverse STFT for one frame from its complex64 row dv and the harmonic (hv) and
// percussive (pv) medians and magnitude (mv) of that frame.
inline void fill_frame(const MaskParams& q, int64_t bins, const float* dv, const float* hv, const float* pv,
                       const float* mv, std::complex<double>* const* f) {
  int64_t k = 0;
#ifdef __AVX512F__
  if (q.square && q.split_zeros) {
    masked_bins16(bins, hv, pv, mv, dv, reinterpret_cast<double*>(f[0]), reinterpret_cast<double*>(f[1]));
    k = bins - bins % 16;
  }
#endif
  for (; k < bins; ++k) {
    float hr, hi, pr, pi;
    masked_bin(q, hv[k], pv[k], mv[k], dv[2 * k], dv[2 * k + 1], &hr, &hi, &pr, &pi);
    f[0][k] = std::complex<double>(hr, hi);
    f[1][k] = std::complex<double>(pr, pi);
  }
}

void check_hpss(int64_t bins, const StftConfig& sc, const HpssConfig& c) {
  M2C_CHECK(bins == sc.n_fft / 2 + 1, "hpss: got ", bins, " bins, n_fft ", sc.n_fft, " needs ", sc.n_fft / 2 + 1);
  M2C_CHECK(c.kernel_harmonic >= 1 && c.kernel_harmonic % 2 == 1 && c.kernel_percussive >= 1 &&
                c.kernel_percussive % 2 == 1,
            "hpss: kernel sizes must be odd and >= 1, got ", c.kernel_harmonic, " and ", c.kernel_percussive);
}

#ifdef __AVX512F__
bool can_tile(const HpssConfig& c, int64_t bins) {
  return c.kernel_harmonic <= kMaxVerticalWindow && c.kernel_percussive <= kMaxVerticalWindow &&
         bins * 16 < (int64_t{1} << 31);
}

// The tiled HPSS: each inverse-STFT segment (seg_hops hops) gets the complex64 rows of its frames
// and |D| of those plus kernel_harmonic/2 reflected frames on each side, then both medians of its
// frames, in this thread's cache-sized buffers. The rows come from `d` when given; otherwise each
// segment computes them as stft(y, sc) does (frames near a segment edge are transformed by both
// segments), so no (T, bins) array is made at all. When `mel` is given, each segment also writes
// the mel rows (filterbank fb of |D|^2, apply_filterbank_power's bits) of the frames it owns:
// frames t with t hop in its output range, the last segment also owning the frames past the end.
HpssSignals hpss_tiled(std::span<const float> y, const StftConfig& sc, const HpssConfig& c, const MatCF* d,
                       int64_t seg_hops, const Filterbank* fb, MatF* mel) {
  const MaskParams q = mask_params(c);
  const int64_t bins = sc.n_fft / 2 + 1;
  const int64_t T = d ? d->rows : stft_frames(static_cast<int64_t>(y.size()), sc);
  const int h = c.kernel_harmonic / 2;
  const std::shared_ptr<const std::vector<double>> wp = detail::stft_window(sc);
  // One tile per thread (block-scope thread_local: both lambdas below see this thread's).
  thread_local std::vector<float> tile_mag, tile_harm, tile_perc;  // (rows + 2h, bins), (rows, bins) x 2
  thread_local std::vector<ComplexF> tile_d, halo_row;               // (rows, bins), (bins,)
  thread_local int64_t tile_t0 = 0;
  auto prepare = [&](int64_t si, int64_t n_segs, int64_t t0, int64_t t1) {
    tile_t0 = t0;
    const int64_t rows = std::max<int64_t>(0, t1 - t0);
    tile_mag.resize(static_cast<size_t>((rows + 2 * h) * bins));
    tile_harm.resize(static_cast<size_t>(rows * bins));
    tile_perc.resize(static_cast<size_t>(rows * bins));
    if (!d) {
      tile_d.resize(static_cast<size_t>(rows * bins));
      halo_row.resize(static_cast<size_t>(bins));
    }
    for (int64_t i = -h; i < rows + h; ++i) {
      const int64_t fi = scipy_reflect(t0 + i, T);
      const ComplexF* row;
      if (d) {
        row = d->row(fi);
      } else {  // stft(): the double rfft of the windowed frame, stored as complex64
        ComplexF* dst = (i >= 0 && i < rows) ? tile_d.data() + i * bins : halo_row.data();
        RealFft& fft = thread_real_fft(sc.n_fft);
        detail::stft_load_frame(y, sc, wp->data(), fi, fft.time());
        fft.forward();
        detail::round_bins_c64(reinterpret_cast<const double*>(fft.freq()), bins, reinterpret_cast<float*>(dst));
        row = dst;
      }
      // |D| as magnitude(d, 1) computes it
      detail::abs_c64(reinterpret_cast<const float*>(row), bins, tile_mag.data() + (i + h) * bins);
    }
    if (rows == 0) return;
    median_cols_tile(tile_mag.data(), rows, bins, c.kernel_harmonic, tile_harm.data());
    median_rows_block(tile_mag.data() + h * bins, rows, bins, c.kernel_percussive, tile_perc.data());
    if (mel) {
      const int64_t own0 = std::max(t0, si * seg_hops);
      const int64_t own1 = std::min(t1, si + 1 == n_segs ? T : (si + 1) * seg_hops);
      if (own1 > own0)
        detail::filterbank_power_from_magnitude(*fb, tile_mag.data() + (own0 - t0 + h) * bins, own1 - own0, bins,
                                                mel->row(own0));
    }
  };
  auto fill = [&](int64_t t, std::complex<double>* const* f) {
    const int64_t r = t - tile_t0;
    const float* dv = reinterpret_cast<const float*>(d ? d->row(t) : tile_d.data() + r * bins);
    fill_frame(q, bins, dv, tile_harm.data() + r * bins, tile_perc.data() + r * bins,
               tile_mag.data() + (r + h) * bins, f);
  };
  auto sig = detail::istft_multi_segmented<2>(T, sc, static_cast<int64_t>(y.size()), seg_hops, prepare, fill);
  return HpssSignals{std::move(sig[0]), std::move(sig[1])};
}
#endif

}  // namespace

// The masks are applied frame by frame inside the inverse STFT (no masked spectrogram is stored);
// the values are those of hpss_spectra + istft.
HpssSignals hpss(std::span<const float> y, const StftConfig& sc, const HpssConfig& c, const MatCF* d) {
  MatCF own;
  if (!d) {
    own = stft(y, sc);
    d = &own;
  }
  const MaskParams q = mask_params(c);
  const int64_t bins = d->cols, T = d->rows;
  check_hpss(bins, sc, c);
#ifdef __AVX512F__
  // Segments of 64 hops; short inputs get about 4 (balanced on 2 threads: each segment also
  // recomputes a few frames at its edges). The bits do not depend on the segment length.
  if (can_tile(c, bins)) return hpss_tiled(y, sc, c, d, std::clamp<int64_t>((T + 3) / 4, 16, 64), nullptr, nullptr);
#endif
  const MatF s = magnitude(*d, 1.0);
  const MatF harm = median_filter_cols(s, c.kernel_harmonic);
  const MatF perc = median_filter_rows(s, c.kernel_percussive);
  auto sig = detail::istft_multi<2>(T, sc, static_cast<int64_t>(y.size()),
                                    [&](int64_t t, std::complex<double>* const* f) {
                                      fill_frame(q, bins, reinterpret_cast<const float*>(d->row(t)), harm.row(t),
                                                 perc.row(t), s.row(t), f);
                                    });
  return HpssSignals{std::move(sig[0]), std::move(sig[1])};
}

HpssMel hpss_with_melspec(std::span<const float> y, const StftConfig& sc, const HpssConfig& c,
                          const Filterbank& fb) {
  detail::check_stft_config(sc);
  const int64_t bins = sc.n_fft / 2 + 1;
  check_hpss(bins, sc, c);
  M2C_CHECK(fb.fb.cols == bins, "apply_filterbank: filterbank has ", fb.fb.cols, " bins, spectrogram ", bins);
  M2C_CHECK(!y.empty(), "stft: empty signal");
  HpssMel r;
#ifdef __AVX512F__
  if (can_tile(c, bins)) {
    r.melspec = MatF(stft_frames(static_cast<int64_t>(y.size()), sc), fb.fb.rows, Uninit{});  // every row written once
    r.signals = hpss_tiled(y, sc, c, nullptr, 128, &fb, &r.melspec);
    return r;
  }
#endif
  const MatCF d = stft(y, sc);
  r.melspec = apply_filterbank_power(fb, d);
  r.signals = hpss(y, sc, c, &d);
  return r;
}

}  // namespace m2c::audio
