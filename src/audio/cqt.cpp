// resampy 0.2.2 resampling, librosa 0.8.1 CQT and chroma_cqt (see cqt.h).
#include "numpy_rounding.h"  // first: no FMA contraction (numpy rounding)

#include "m2c/audio/cqt.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <tuple>
#ifdef __AVX512F__
#include <immintrin.h>
#endif

#include "m2c/audio/fft.h"
#include "m2c/audio/spectral.h"
#include "m2c/base/error.h"
#include "m2c/base/parallel.h"
#include "setup_cache.h"
#include "stft_impl.h"

namespace m2c::audio {

namespace {
constexpr double kPi = 3.141592653589793;
constexpr double kHannBandwidth = 1.50018310546875;  // librosa WINDOW_BANDWIDTHS['hann']
constexpr double kBwFastest = 0.85;                   // librosa audio.BW_FASTEST
constexpr int kResampyZeros = 16, kResampyTable = 512;
constexpr double kResampyRolloff = 0.85, kResampyBeta = 8.555504641634386;
}  // namespace

const std::vector<double>& resampy_kaiser_fast() {
  static const std::vector<double> table = [] {
    const int n = kResampyTable * kResampyZeros;  // 8192
    std::vector<double> h(static_cast<size_t>(n + 1));
    const std::vector<double> x = linspace(0.0, kResampyZeros, n + 1);
    const double i0b = std::cyl_bessel_i(0.0, kResampyBeta);
    for (int j = 0; j <= n; ++j) {
      // np.sinc(v) = sin(pi v) / (pi v), v = rolloff * x.
      const double v = kResampyRolloff * x[j];
      const double pv = kPi * (v == 0.0 ? 1.0e-20 : v);
      const double sinc = std::sin(pv) / pv;
      // scipy kaiser(2n+1, beta)[n+j] = I0(beta sqrt(1 - ((m - alpha)/alpha)^2)) / I0(beta).
      const double r = static_cast<double>(j) / n;
      const double w = std::cyl_bessel_i(0.0, kResampyBeta * std::sqrt(1.0 - r * r)) / i0b;
      h[j] = w * (kResampyRolloff * sinc);
    }
    return h;
  }();
  return table;
}

namespace {
#ifdef __AVX512F__
// float32 -> float64 and back without _mm512_undefined_* (GCC 12 -Wmaybe-uninitialized).
inline __m512d widen8(const float* p) { return _mm512_maskz_cvtps_pd(0xFF, _mm256_loadu_ps(p)); }
inline __m512d round_f32(__m512d v) { return _mm512_maskz_cvtps_pd(0xFF, _mm512_maskz_cvtpd_ps(0xFF, v)); }

// 64 outputs t0..t0+63 of the exact 2:1 halving (see resampy_resample): per output and tap,
// acc = float32(double(acc) + w * double(x)), taps in resampy's order, 8 outputs per register.
void halving_block64(const float* xe, const float* xo, int64_t t0, const double* wl, const double* wr, float* out) {
  __m512d acc[8];
  for (int l = 0; l < 8; ++l) acc[l] = _mm512_setzero_pd();
  for (int i = 0; i < 32; ++i) {
    const float* src = (i % 2 == 0) ? xe + (t0 - i / 2) : xo + (t0 - (i + 1) / 2);
    const __m512d w = _mm512_set1_pd(wl[i]);
    for (int l = 0; l < 8; ++l)
      acc[l] = round_f32(_mm512_add_pd(acc[l], _mm512_mul_pd(w, widen8(src + 8 * l))));
  }
  for (int k = 0; k < 31; ++k) {
    const float* src = (k % 2 == 0) ? xo + (t0 + k / 2) : xe + (t0 + (k + 1) / 2);
    const __m512d w = _mm512_set1_pd(wr[k]);
    for (int l = 0; l < 8; ++l)
      acc[l] = round_f32(_mm512_add_pd(acc[l], _mm512_mul_pd(w, widen8(src + 8 * l))));
  }
  for (int l = 0; l < 8; ++l) _mm256_storeu_ps(out + 8 * l, _mm512_maskz_cvtpd_ps(0xFF, acc[l]));
}
#endif
}  // namespace

// x: (n,) -> (floor(n * ratio),), resampy.interpn's resample_f with float32 accumulation.
namespace {
// resampy_resample into y (any float vector; every output is written, so an UninitVector is never
// zero-filled first); `reserve` >= the output length leaves room for librosa's fix_length.
// Even/odd halves of the input of the exact 2:1 path; a caller resampling repeatedly (the CQT's
// octaves) passes one so the buffers are allocated (and page-faulted) once.
struct HalvingScratch {
  UninitVector<float> xe, xo;
};
template <class Vec>
void resampy_resample_into(std::span<const float> x, double sr_orig, double sr_new, Vec& y, size_t reserve,
                           HalvingScratch* scratch = nullptr);
}  // namespace

std::vector<float> resampy_resample(std::span<const float> x, double sr_orig, double sr_new) {
  std::vector<float> y;
  resampy_resample_into(x, sr_orig, sr_new, y, 0);
  return y;
}

namespace {
template <class Vec>
void resampy_resample_into(std::span<const float> x, double sr_orig, double sr_new, Vec& y, size_t reserve,
                           HalvingScratch* scratch) {
  M2C_CHECK(sr_orig > 0 && sr_new > 0, "resampy_resample: rates must be > 0");
  const double ratio = sr_new / sr_orig;
  const int64_t n_orig = static_cast<int64_t>(x.size());
  const int64_t n_out = static_cast<int64_t>(static_cast<double>(n_orig) * ratio);
  M2C_CHECK(n_out >= 1, "resampy_resample: ", n_orig, " samples give no output at ratio ", ratio);
  std::vector<double> win = resampy_kaiser_fast();
  if (ratio < 1) for (double& w : win) w *= ratio;
  const int64_t nwin = static_cast<int64_t>(win.size());
  std::vector<double> dwin(win.size(), 0.0);
  for (int64_t i = 0; i + 1 < nwin; ++i) dwin[i] = win[i + 1] - win[i];
  const double scale = std::min(1.0, ratio);
  const double time_increment = 1.0 / ratio;
  const int64_t index_step = static_cast<int64_t>(scale * kResampyTable);
  // resampy's time register (a running sum; exactly 2t when halving).
  const bool halving = ratio == 0.5;
  std::vector<double> treg;
  if (!halving) {
    treg.resize(static_cast<size_t>(n_out));
    double time_register = 0.0;
    for (int64_t t = 0; t < n_out; ++t) {
      treg[t] = time_register;
      time_register += time_increment;
    }
  }
  y.clear();
  y.reserve(std::max(reserve, static_cast<size_t>(n_out)));
  y.resize(static_cast<size_t>(n_out));  // every y[t] is written below
  // Exact 2:1 halving (the CQT's case): every output has eta = 0, left taps win[256 i] on x[2t - i],
  // right taps win[256 + 256 k] on x[2t + 1 + k]. Interior outputs (all 32 + 31 taps present) run
  // 32 at a time on the even/odd halves of x with the same per-tap float32 rounding order.
  int64_t fast_lo = n_out, fast_hi = n_out;
  HalvingScratch own;
  UninitVector<float>& xe = scratch ? scratch->xe : own.xe;  // written in full below (no zero fill)
  UninitVector<float>& xo = scratch ? scratch->xo : own.xo;
  if (ratio == 0.5 && index_step == 256 && nwin == 8193) {
    fast_lo = 16;                                   // n + 1 >= 32
    fast_hi = std::max<int64_t>(fast_lo, (n_orig - 32) / 2 + 1);  // n_orig - 2t - 1 >= 31
    fast_hi = std::min(fast_hi, n_out);
    xe.resize(static_cast<size_t>((n_orig + 1) / 2 + 1));
    xo.resize(static_cast<size_t>(n_orig / 2 + 1));
    xe.back() = 0.0f;  // the split below writes xe[0, (n+1)/2) and xo[0, n/2)
    xo.back() = 0.0f;
    M2C_PARALLEL_FOR
    for (int64_t i = 0; i < (n_orig + 1) / 2; ++i) {  // disjoint writes per i
      xe[i] = x[2 * i];
      if (2 * i + 1 < n_orig) xo[i] = x[2 * i + 1];
    }
    double wl[32], wr[31];
    for (int i = 0; i < 32; ++i) wl[i] = win[256 * i];
    for (int k = 0; k < 31; ++k) wr[k] = win[256 + 256 * k];
    constexpr int kB = 64;  // outputs per block: independent float32 chains hide the latency
    const int64_t nblocks = (fast_hi - fast_lo) / kB;
    M2C_PARALLEL_FOR
    for (int64_t b = 0; b < nblocks; ++b) {
      const int64_t t0 = fast_lo + kB * b;
#ifdef __AVX512F__
      halving_block64(xe.data(), xo.data(), t0, wl, wr, y.data() + t0);
      continue;
#endif
      float acc[kB] = {};
      for (int i = 0; i < 32; ++i) {
        // x[2t - i]: even i -> xe[t - i/2], odd i -> xo[t - (i+1)/2]
        const float* src = (i % 2 == 0) ? xe.data() + (t0 - i / 2) : xo.data() + (t0 - (i + 1) / 2);
        for (int l = 0; l < kB; ++l)
          acc[l] = static_cast<float>(static_cast<double>(acc[l]) + wl[i] * static_cast<double>(src[l]));
      }
      for (int k = 0; k < 31; ++k) {
        // x[2t + 1 + k]: even k -> xo[t + k/2], odd k -> xe[t + (k+1)/2]
        const float* src = (k % 2 == 0) ? xo.data() + (t0 + k / 2) : xe.data() + (t0 + (k + 1) / 2);
        for (int l = 0; l < kB; ++l)
          acc[l] = static_cast<float>(static_cast<double>(acc[l]) + wr[k] * static_cast<double>(src[l]));
      }
      for (int l = 0; l < kB; ++l) y[t0 + l] = acc[l];
    }
    fast_hi = fast_lo + kB * nblocks;
  }
  M2C_PARALLEL_FOR
  for (int64_t t = 0; t < n_out; ++t) {
    if (t >= fast_lo && t < fast_hi) continue;
    const double tr = halving ? 2.0 * static_cast<double>(t) : treg[t];
    const int64_t n = static_cast<int64_t>(tr);
    double frac = scale * (tr - static_cast<double>(n));
    double index_frac = frac * kResampyTable;
    int64_t offset = static_cast<int64_t>(index_frac);
    double eta = index_frac - static_cast<double>(offset);
    float acc = 0.0f;
    const int64_t i_max = std::min(n + 1, (nwin - offset) / index_step);
    for (int64_t i = 0; i < i_max; ++i) {
      const int64_t k = offset + i * index_step;
      const double weight = win[k] + eta * dwin[k];
      acc = static_cast<float>(static_cast<double>(acc) + weight * static_cast<double>(x[n - i]));
    }
    frac = scale - frac;
    index_frac = frac * kResampyTable;
    offset = static_cast<int64_t>(index_frac);
    eta = index_frac - static_cast<double>(offset);
    const int64_t k_max = std::min(n_orig - n - 1, (nwin - offset) / index_step);
    for (int64_t k = 0; k < k_max; ++k) {
      const int64_t j = offset + k * index_step;
      const double weight = win[j] + eta * dwin[j];
      acc = static_cast<float>(static_cast<double>(acc) + weight * static_cast<double>(x[n + k + 1]));
    }
    y[t] = acc;
  }
}
}  // namespace

namespace {
// librosa_resample into y (see there).
template <class Vec>
void librosa_resample_into(std::span<const float> x, double sr_orig, double sr_new, bool scale, Vec& y,
                           HalvingScratch* scratch = nullptr) {
  if (sr_orig == sr_new) {
    y.assign(x.begin(), x.end());
    return;
  }
  const double ratio = sr_new / sr_orig;
  const int64_t n_samples = static_cast<int64_t>(std::ceil(static_cast<double>(x.size()) * ratio));
  resampy_resample_into(x, sr_orig, sr_new, y, static_cast<size_t>(n_samples), scratch);
  y.resize(static_cast<size_t>(n_samples), 0.0f);  // util.fix_length (capacity reserved: no copy)
  if (scale) {
    const float s = static_cast<float>(std::sqrt(ratio));  // float32 /= python float
    const int64_t n = static_cast<int64_t>(y.size());
    M2C_PARALLEL_FOR
    for (int64_t i = 0; i < n; ++i) y[i] /= s;
  }
}
}  // namespace

std::vector<float> librosa_resample(std::span<const float> x, double sr_orig, double sr_new, bool scale) {
  std::vector<float> y;
  librosa_resample_into(x, sr_orig, sr_new, scale, y);
  return y;
}

namespace {

int num_two_factors(int x) {
  if (x <= 0) return 0;
  int n = 0;
  while (x % 2 == 0) {
    ++n;
    x /= 2;
  }
  return n;
}

// One octave's sparse FFT basis (rows = filters, CSR over the n_fft/2+1 bins), complex64.
struct SparseBasis {
  int n_fft = 0, rows = 0;
  std::vector<int> ptr, col;
  std::vector<ComplexF> val;
};

// librosa __cqt_filter_fft: filters.constant_q (L1 norm, complex64, centre-padded to a power of
// two), times length/n_fft, FFT, keep the non-negative bins, sparsify_rows.
SparseBasis cqt_filter_fft(double sr, double fmin, int n_filters, int bpo, double filter_scale,
                           double sparsity) {
  const double alpha = std::pow(2.0, 1.0 / bpo) - 1.0;
  const double q = filter_scale / alpha;
  std::vector<double> freqs(static_cast<size_t>(n_filters)), lengths(static_cast<size_t>(n_filters));
  for (int b = 0; b < n_filters; ++b) {
    freqs[b] = fmin * std::pow(2.0, static_cast<double>(b) / bpo);
    lengths[b] = q * sr / freqs[b];
  }
  M2C_CHECK(freqs.back() * (1 + 0.5 * kHannBandwidth / q) <= sr / 2.0, "cqt: filter pass-band lies beyond Nyquist (",
            freqs.back(), " Hz at sr ", sr, ")");
  const double max_len = *std::max_element(lengths.begin(), lengths.end());
  const int n_fft = static_cast<int>(std::pow(2.0, std::ceil(std::log2(max_len))));
  const int bins = n_fft / 2 + 1;
  std::vector<std::vector<std::pair<int, ComplexF>>> rows(static_cast<size_t>(n_filters));
  M2C_PARALLEL_FOR
  for (int b = 0; b < n_filters; ++b) {
    const double ilen = lengths[b];
    const double start = std::floor(-ilen / 2), stop = std::floor(ilen / 2);
    const int n = static_cast<int>(stop - start);
    const std::vector<double> w = get_window("hann", n);
    std::vector<std::complex<double>> sig(static_cast<size_t>(n));
    double l1 = 0.0;
    for (int j = 0; j < n; ++j) {
      const double theta = (((start + j) * 2.0) * kPi) * freqs[b] / sr;
      sig[j] = std::complex<double>(std::cos(theta) * w[j], std::sin(theta) * w[j]);
      l1 += std::hypot(sig[j].real(), sig[j].imag());
    }
    if (l1 < std::numeric_limits<double>::min()) l1 = 1.0;
    ComplexFft& fft = thread_complex_fft(n_fft);
    std::complex<double>* in = fft.in();
    std::fill(in, in + n_fft, std::complex<double>(0.0, 0.0));
    const int lpad = (n_fft - n) / 2;
    const double s = ilen / n_fft;
    for (int j = 0; j < n; ++j) {
      // normalise (float64), store complex64, scale by length/n_fft back into complex64
      const float re = static_cast<float>(sig[j].real() / l1), im = static_cast<float>(sig[j].imag() / l1);
      in[lpad + j] = std::complex<double>(static_cast<float>(re * s), static_cast<float>(im * s));
    }
    fft.forward();
    const std::complex<double>* out = fft.out();
    std::vector<double> mags(static_cast<size_t>(bins));
    double norm = 0.0;
    for (int k = 0; k < bins; ++k) {
      mags[k] = std::hypot(out[k].real(), out[k].imag());
      norm += mags[k];
    }
    std::vector<double> sorted = mags;
    std::sort(sorted.begin(), sorted.end());
    int thr = 0;
    double cum = 0.0;
    for (int k = 0; k < bins; ++k) {
      cum += sorted[k] / norm;
      if (!(cum < sparsity)) {
        thr = k;
        break;
      }
    }
    const double cut = sorted[thr];
    for (int k = 0; k < bins; ++k)
      if (mags[k] >= cut)
        rows[b].push_back({k, ComplexF(static_cast<float>(out[k].real()), static_cast<float>(out[k].imag()))});
  }
  SparseBasis basis;
  basis.n_fft = n_fft;
  basis.rows = n_filters;
  basis.ptr.push_back(0);
  for (const auto& r : rows) {
    for (const auto& e : r) {
      basis.col.push_back(e.first);
      basis.val.push_back(e.second);
    }
    basis.ptr.push_back(static_cast<int>(basis.col.size()));
  }
  return basis;
}

}  // namespace

namespace {

// The CQT of y, each value handed to store(t, k, re, im) once (bin k of frame t, the complex64
// components after the sqrt(length) scaling, as cqt() returns them). Octave i's responses go
// straight to their bins; frames are cut to the shortest octave (librosa __trim_stack).
// Returns the number of frames; size(frames, n_bins) is called before the first store.
template <class Size, class Store>
void cqt_impl(std::span<const float> y_in, double sr_in, double tuning, const CqtConfig& c, CqtInfo* info,
              Size&& size, Store&& store) {
  const int bpo = c.bins_per_octave;
  const int n_bins = c.n_octaves * bpo;
  const int n_filters = std::min(bpo, n_bins);
  M2C_CHECK(c.norm == 1 && c.window == "hann", "cqt: only L1-normalised Hann filters are implemented");
  const double alpha = std::pow(2.0, 1.0 / bpo) - 1.0;
  const double fmin = c.fmin * std::pow(2.0, tuning / bpo);
  const double fmin_t = fmin * std::pow(2.0, static_cast<double>(n_bins - bpo) / bpo);
  const double fmax_t = fmin * std::pow(2.0, static_cast<double>(n_bins - 1) / bpo);
  const double q = c.filter_scale / alpha;
  const double filter_cutoff = fmax_t * (1 + 0.5 * kHannBandwidth / q);
  double sr = sr_in;
  const double nyquist = sr / 2.0;
  if (c.res_type == "auto") {
    M2C_CHECK(filter_cutoff < kBwFastest * nyquist, "cqt: top-octave cutoff ", filter_cutoff,
              " Hz needs librosa's kaiser_best path (>= 0.85 Nyquist), which is not implemented");
  } else {
    M2C_CHECK(c.res_type == "kaiser_fast", "cqt: unsupported res_type '", c.res_type, "'");
  }
  M2C_CHECK(!y_in.empty(), "cqt: empty signal");
  int hop = c.hop_length;
  // __early_downsample (kaiser_fast).
  int ds1 = std::max(0, static_cast<int>(std::ceil(std::log2(kBwFastest * nyquist / filter_cutoff)) - 1) - 1);
  int ds2 = std::max(0, num_two_factors(hop) - c.n_octaves + 1);
  const int ds = std::min(ds1, ds2);
  UninitVector<float> y_ds;
  std::span<const float> cur = y_in;  // the signal of the current octave (no copy of the input)
  if (ds > 0) {
    const int factor = 1 << ds;
    hop /= factor;
    M2C_CHECK(static_cast<int64_t>(y_in.size()) >= factor, "cqt: signal of ", y_in.size(),
              " samples is too short for early downsampling by ", factor);
    const double new_sr = sr / factor;
    librosa_resample_into(y_in, sr, new_sr, true, y_ds);
    if (!c.scale) for (float& v : y_ds) v *= static_cast<float>(std::sqrt(static_cast<double>(factor)));
    sr = new_sr;
    cur = y_ds;
  }
  M2C_CHECK(num_two_factors(hop) >= c.n_octaves - 1, "cqt: hop_length ", c.hop_length, " has fewer than ",
            c.n_octaves - 1, " factors of 2 needed by ", c.n_octaves, " octaves");
  if (info) {
    info->fmin_tuned = fmin;
    info->q = q;
    info->filter_cutoff = filter_cutoff;
    info->early_downsample_count = ds;
    info->octaves.clear();
  }
  // Octave i's filters are octave 0's: sr and fmin are both divided by 2^i (exact in binary), so
  // every length q sr/f and phase (2 pi n f)/sr, hence the whole basis, has the same bits. librosa
  // rebuilds it per octave; here it is built once per distinct set of parameters (the tuning
  // enters through fmin_t) and shared.
  static detail::SetupCache<std::tuple<double, double, int, int, double, double>, SparseBasis> cache(16);
  const std::shared_ptr<const SparseBasis> base =
      cache.get(std::make_tuple(sr, fmin_t, n_filters, bpo, c.filter_scale, c.sparsity),
                [&] { return cqt_filter_fft(sr, fmin_t, n_filters, bpo, c.filter_scale, c.sparsity); });
  StftConfig sc;
  sc.window = "ones";
  sc.center = true;
  sc.pad_mode = c.pad_mode;
  sc.n_fft = base->n_fft;
  sc.win_length = base->n_fft;
  // Frames of every octave (len_i = ceil(len_{i-1} / 2), hop_i = hop / 2^i) -> the shortest.
  int64_t frames = 0;
  {
    int64_t len = static_cast<int64_t>(cur.size());
    for (int i = 0; i < c.n_octaves; ++i) {
      if (i > 0) {
        M2C_CHECK(len >= 2, "cqt: signal too short for octave ", i);
        len = (len + 1) / 2;
      }
      sc.hop_length = hop >> i;
      const int64_t f = stft_frames(len, sc);
      frames = i == 0 ? f : std::min(frames, f);
    }
  }
  // Per (re, im) component the divisor sqrt(filter length) of its bin (1 when not scaling).
  std::vector<double> len2(static_cast<size_t>(2 * n_bins), 1.0);
  if (c.scale) {
    for (int k = 0; k < n_bins; ++k) {
      const double f = fmin * std::pow(2.0, static_cast<double>(k) / bpo);
      len2[2 * k] = len2[2 * k + 1] = std::sqrt(q * sr / f);
    }
  }
  size(frames, n_bins);
  UninitVector<float> my_y, next_y;  // octave signals, written in full by the resampler
  HalvingScratch halving;
  double my_sr = sr;
  int my_hop = hop;
  const int nnz = static_cast<int>(base->val.size());
  std::vector<float> vr(static_cast<size_t>(nnz)), vi(static_cast<size_t>(nnz));
  for (int i = 0; i < c.n_octaves; ++i) {
    if (i > 0) {
      librosa_resample_into(cur, 2.0, 1.0, true, next_y, &halving);
      std::swap(my_y, next_y);  // next_y keeps the previous buffer for reuse (cur pointed into it)
      cur = my_y;
      my_sr /= 2.0;
      my_hop /= 2;
    }
    const float bs = static_cast<float>(std::sqrt(sr / my_sr));
    for (int j = 0; j < nnz; ++j) {  // complex64 basis value times a float32 scale, per component
      vr[j] = base->val[j].real() * bs;
      vi[j] = base->val[j].imag() * bs;
    }
    sc.hop_length = my_hop;
    const int bins = base->n_fft / 2 + 1;
    const int b0 = n_bins - bpo * (i + 1);  // __trim_stack: octave i fills bins [b0, b0 + bpo)
    // STFT frame (complex64 values, as stft() stores them) times the sparse basis, fused per frame.
    // (A version with 16 frames in SIMD lanes was slower: the per-frame transposition costs more
    // than the latency it hides.)
    detail::stft_for_each_frame(cur, sc, [&](int64_t t, const std::complex<double>* f) {
      if (t >= frames) return;
      thread_local std::vector<float> xr, xi;
      xr.resize(static_cast<size_t>(bins));
      xi.resize(static_cast<size_t>(bins));
      const double* fd = reinterpret_cast<const double*>(f);
      for (int k = 0; k < bins; ++k) {
        xr[k] = static_cast<float>(fd[2 * k]);
        xi[k] = static_cast<float>(fd[2 * k + 1]);
      }
      const int* col = base->col.data();
      const int* ptr = base->ptr.data();
      for (int b = 0; b < n_filters; ++b) {
        float ar = 0.0f, ai = 0.0f;  // complex64 accumulation in column order (scipy csr)
        for (int jj = ptr[b]; jj < ptr[b + 1]; ++jj) {
          const float a_r = vr[jj], a_i = vi[jj], x_r = xr[col[jj]], x_i = xi[col[jj]];
          const float pr = a_r * x_r - a_i * x_i;
          const float pi = a_r * x_i + a_i * x_r;
          ar += pr;
          ai += pi;
        }
        const int k = b0 + b;
        if (c.scale) {  // float32(component / len) in double, as numpy's complex64 / float64
          store(t, k, static_cast<float>(static_cast<double>(ar) / len2[2 * k]),
                static_cast<float>(static_cast<double>(ai) / len2[2 * k + 1]));
        } else {
          store(t, k, ar, ai);
        }
      }
    });
    if (info) {
      CqtOctaveInfo oi;
      oi.sr = my_sr;
      oi.fmin_hz = fmin_t * std::pow(2.0, -i);
      oi.hop_length = my_hop;
      oi.n_fft = base->n_fft;
      oi.nnz = nnz;
      oi.n_samples = static_cast<int64_t>(cur.size());
      info->octaves.push_back(oi);
    }
  }
}

}  // namespace

// y: (N,) -> (T, n_octaves * bpo) complex64.
MatCF cqt(std::span<const float> y, double sr, double tuning, const CqtConfig& c, CqtInfo* info) {
  MatCF out;
  cqt_impl(
      y, sr, tuning, c, info, [&](int64_t rows, int64_t cols) { out = MatCF(rows, cols); },
      [&](int64_t t, int k, float re, float im) { out(t, k) = ComplexF(re, im); });
  return out;
}

// y: (N,) -> (T, n_bins) float32 = magnitude(cqt(y, ...), 1) without the complex matrix.
MatF cqt_magnitude(std::span<const float> y, double sr, double tuning, const CqtConfig& c, CqtInfo* info) {
  MatF out;
  cqt_impl(
      y, sr, tuning, c, info, [&](int64_t rows, int64_t cols) { out = MatF(rows, cols, Uninit{}); },
      [&](int64_t t, int k, float re, float im) {
        const double dr = re, di = im;  // magnitude(): a double sqrt rounded once
        out(t, k) = static_cast<float>(std::sqrt(dr * dr + di * di));
      });
  return out;
}

// cqt_mag: (T, n_bins) -> (T, n_chroma).
MatF chroma_from_cqt(const MatF& cqt_mag, int bins_per_octave, double fmin, const ChromaConfig& c) {
  const int n_chroma = c.n_chroma;
  M2C_CHECK(bins_per_octave % n_chroma == 0, "chroma: bins_per_octave ", bins_per_octave,
            " is not a multiple of n_chroma ", n_chroma);
  M2C_CHECK(c.norm == "inf" || c.norm == "none", "chroma: unsupported norm '", c.norm, "'");
  const int n_merge = bins_per_octave / n_chroma;
  const int64_t n_in = cqt_mag.cols;
  // cq_to_chroma: repeat(eye(n_chroma), n_merge) rolled by -(n_merge // 2), tiled, rows rolled.
  const double midi = 12.0 * (std::log2(fmin) - std::log2(440.0)) + 69.0;
  double midi0 = std::fmod(midi, 12.0);
  if (midi0 < 0) midi0 += 12.0;
  const double rollf = c.base_c ? midi0 : midi0 - 9.0;
  const int roll = static_cast<int>(std::nearbyint(rollf * (n_chroma / 12.0)));
  std::vector<int> chroma_of(static_cast<size_t>(n_in));
  for (int64_t j = 0; j < n_in; ++j) {
    const int jj = static_cast<int>((j % bins_per_octave + n_merge / 2) % bins_per_octave);  // rolled column
    const int row = jj / n_merge;
    chroma_of[j] = ((row + roll) % n_chroma + n_chroma) % n_chroma;
  }
  MatF out(cqt_mag.rows, n_chroma);
  const float tiny = std::numeric_limits<float>::min();
  M2C_PARALLEL_FOR
  for (int64_t t = 0; t < cqt_mag.rows; ++t) {
    float* o = out.row(t);
    const float* x = cqt_mag.row(t);
    for (int64_t j = 0; j < n_in; ++j) o[chroma_of[j]] += x[j];
    for (int k = 0; k < n_chroma; ++k)
      if (o[k] < c.threshold) o[k] = 0.0f;
    if (c.norm == "inf") {
      float mx = 0.0f;
      for (int k = 0; k < n_chroma; ++k) mx = std::max(mx, std::abs(o[k]));
      const double len = mx < tiny ? 1.0 : static_cast<double>(mx);
      for (int k = 0; k < n_chroma; ++k) o[k] = static_cast<float>(o[k] / len);
    }
  }
  return out;
}

}  // namespace m2c::audio
