// onset_strength, tempogram, tempo and beat_track (librosa 0.8.1; see rhythm.h).
#include "numpy_rounding.h"  // first: no FMA contraction (numpy rounding)

#include "m2c/audio/rhythm.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "m2c/audio/fft.h"
#include "m2c/base/error.h"
#include "m2c/base/parallel.h"

namespace m2c::audio {

namespace {

// numpy's pairwise summation of a contiguous float32 array (umath pairwise_sum), so that
// np.std/np.mean of float32 data round as numpy does.
float pairwise_sum_f32(const float* a, int64_t n) {
  if (n < 8) {
    float res = 0.0f;
    for (int64_t i = 0; i < n; ++i) res += a[i];
    return res;
  }
  if (n <= 128) {
    float r[8];
    for (int k = 0; k < 8; ++k) r[k] = a[k];
    int64_t i = 8;
    for (; i < n - (n % 8); i += 8)
      for (int k = 0; k < 8; ++k) r[k] += a[i + k];
    float res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
    for (; i < n; ++i) res += a[i];
    return res;
  }
  int64_t n2 = n / 2;
  n2 -= n2 % 8;
  return pairwise_sum_f32(a, n2) + pairwise_sum_f32(a + n2, n - n2);
}

// np.std(x, ddof=1) for float32 x, in float32.
float std_ddof1_f32(std::span<const float> x) {
  const int64_t n = static_cast<int64_t>(x.size());
  if (n < 2) return std::numeric_limits<float>::quiet_NaN();
  const float mean = pairwise_sum_f32(x.data(), n) / static_cast<float>(n);
  std::vector<float> d(x.size());
  for (int64_t i = 0; i < n; ++i) {
    const float v = x[i] - mean;
    d[i] = v * v;
  }
  const float ss = pairwise_sum_f32(d.data(), n);
  return std::sqrt(static_cast<float>(static_cast<double>(ss) / static_cast<double>(n - 1)));
}

// Median of doubles (numpy: mean of the two middle values).
double median_f64(std::vector<double> v) {
  const size_t n = v.size();
  M2C_CHECK(n > 0, "median of an empty set");
  std::nth_element(v.begin(), v.begin() + n / 2, v.end());
  const double hi = v[n / 2];
  if (n % 2) return hi;
  const double lo = *std::max_element(v.begin(), v.begin() + n / 2);
  return (lo + hi) / 2.0;
}

// scipy.signal.convolve(x, w, 'same') (direct, double), w of odd length.
std::vector<double> convolve_same(const std::vector<double>& x, const std::vector<double>& w) {
  const int64_t n = static_cast<int64_t>(x.size()), m = static_cast<int64_t>(w.size());
  const int64_t off = (m - 1) / 2;
  std::vector<double> out(x.size(), 0.0);
  for (int64_t t = 0; t < n; ++t) {
    double acc = 0.0;
    const int64_t c = t + off;  // index into the full convolution
    const int64_t k0 = std::max<int64_t>(0, c - m + 1), k1 = std::min(n - 1, c);
    for (int64_t k = k0; k <= k1; ++k) acc += x[k] * w[c - k];
    out[t] = acc;
  }
  return out;
}

}  // namespace

OnsetResult onset_strength(std::span<const float> y, double sr, const OnsetConfig& c, const MatCF* pre) {
  M2C_CHECK(c.max_size == 1 && !c.detrend, "onset_strength: only max_size 1 without detrending");
  M2C_CHECK(c.aggregate == "median" || c.aggregate == "mean", "onset_strength: unsupported aggregate '",
            c.aggregate, "'");
  const std::shared_ptr<const Filterbank> fb = cached_mel_filterbank(sr, c.stft.n_fft, c.mel);
  OnsetResult r;
  // (T, n_mels) power mel spectrogram in dB; the STFT and power spectrogram are not stored.
  r.mel_db = power_to_db(pre ? apply_filterbank_power(*fb, *pre) : stft_filterbank_power(y, c.stft, *fb), c.db);
  const int64_t T = r.mel_db.rows, M = r.mel_db.cols;
  const int64_t lag = c.lag;
  const int64_t n_flux = std::max<int64_t>(0, T - lag);
  std::vector<float> agg(static_cast<size_t>(n_flux), 0.0f);
  M2C_PARALLEL_FOR
  for (int64_t t = 0; t < n_flux; ++t) {
    thread_local std::vector<float> f;
    f.resize(static_cast<size_t>(M));
    const float* a = r.mel_db.row(t + lag);
    const float* b = r.mel_db.row(t);
    for (int64_t m = 0; m < M; ++m) f[m] = std::max(0.0f, a[m] - b[m]);
    if (c.aggregate == "median") {
      const size_t h = static_cast<size_t>(M / 2);
      std::nth_element(f.begin(), f.begin() + h, f.end());
      const float hi = f[h];
      agg[t] = (M % 2) ? hi : (*std::max_element(f.begin(), f.begin() + h) + hi) / 2.0f;
    } else {
      agg[t] = pairwise_sum_f32(f.data(), M) / static_cast<float>(M);
    }
  }
  const int64_t pad = lag + (c.center ? c.stft.n_fft / (2 * c.stft.hop_length) : 0);
  std::vector<float> env(static_cast<size_t>(pad), 0.0f);
  env.insert(env.end(), agg.begin(), agg.end());
  if (c.center) env.resize(static_cast<size_t>(T), 0.0f);
  r.env = std::move(env);
  return r;
}

namespace {

// The padded envelope, window and FFT size of an autocorrelation tempogram; rows(t0, t1, out)
// writes frames [t0, t1) (row-major, win columns) in parallel over frames.
class TempogramRows {
 public:
  TempogramRows(std::span<const float> env, const TempogramConfig& c) : c_(c), n_(static_cast<int64_t>(env.size())) {
    M2C_CHECK(c.window == "hann", "tempogram: unsupported window '", c.window, "'");
    M2C_CHECK(c.norm == "inf" || c.norm == "none", "tempogram: unsupported norm '", c.norm, "'");
    win_ = c.win_length;
    M2C_CHECK(n_ >= 1, "tempogram: empty onset envelope");
    // np.pad(env, win//2, mode='linear_ramp', end_values=0), float32.
    const int64_t h = c.center ? win_ / 2 : 0;
    pad_.resize(static_cast<size_t>(n_ + 2 * h));
    const double sl = static_cast<double>(env[0]) / static_cast<double>(h > 0 ? h : 1);
    const double sr = static_cast<double>(env[n_ - 1]) / static_cast<double>(h > 0 ? h : 1);
    for (int64_t j = 0; j < h; ++j) {
      pad_[j] = static_cast<float>(static_cast<double>(j) * sl);
      pad_[n_ + 2 * h - 1 - j] = static_cast<float>(static_cast<double>(j) * sr);
    }
    std::copy(env.begin(), env.end(), pad_.begin() + h);
    frames_ = c.center ? n_ : std::max<int64_t>(0, n_ - win_ + 1);
    M2C_CHECK(static_cast<int64_t>(pad_.size()) >= win_, "tempogram: ", n_, " frames are fewer than win_length ", win_);
    w_ = get_window("hann", static_cast<int>(win_));
    nfft_ = 1;
    while (nfft_ < 2 * win_ - 1) nfft_ *= 2;  // any n >= 2 win - 1 gives the exact linear autocorrelation
  }
  int64_t frames() const { return frames_; }
  int64_t win() const { return win_; }
  // out: (t1 - t0, win) row-major.
  void rows(int64_t t0, int64_t t1, double* out) const {
    const double inv = 1.0 / nfft_;
    M2C_PARALLEL_FOR
    for (int64_t t = t0; t < t1; ++t) {
      RealFft& fft = thread_real_fft(nfft_);
      double* x = fft.time();
      for (int64_t j = 0; j < win_; ++j) x[j] = static_cast<double>(pad_[t + j]) * w_[j];
      std::fill(x + win_, x + nfft_, 0.0);
      fft.forward();
      std::complex<double>* f = fft.freq();
      for (int k = 0; k <= nfft_ / 2; ++k) f[k] = std::norm(f[k]);
      fft.inverse();
      double* o = out + (t - t0) * win_;
      double mx = 0.0;
      for (int64_t k = 0; k < win_; ++k) {
        o[k] = x[k] * inv;
        mx = std::max(mx, std::abs(o[k]));
      }
      if (c_.norm == "inf") {
        const double len = mx < std::numeric_limits<double>::min() ? 1.0 : mx;
        for (int64_t k = 0; k < win_; ++k) o[k] /= len;
      }
    }
  }

 private:
  TempogramConfig c_;
  int64_t n_, win_ = 0, frames_ = 0;
  int nfft_ = 1;
  std::vector<float> pad_;
  std::vector<double> w_;
};

}  // namespace

// env: (T,) -> (T, win) float64.
MatD tempogram(std::span<const float> env, const TempogramConfig& c) {
  const TempogramRows tr(env, c);
  MatD out(tr.frames(), tr.win(), Uninit{});  // rows() writes every value
  tr.rows(0, tr.frames(), out.v.data());
  return out;
}

TempoResult estimate_tempo(std::span<const float> env, double sr, const BeatConfig& c) {
  // time_to_frames(ac_size): floor(int(ac_size * sr) / hop).
  const int64_t samples = static_cast<int64_t>(c.ac_size * sr);
  const int win = static_cast<int>(samples / c.hop_length);
  M2C_CHECK(win >= 2, "tempo: ac_size ", c.ac_size, " s is shorter than two frames");
  TempogramConfig tc;
  tc.win_length = win;
  // Time average of the tempogram, accumulated in frame order block by block (no T x win array).
  const TempogramRows rows(env, tc);
  TempoResult r;
  r.tg_mean.assign(static_cast<size_t>(win), 0.0);
  const int64_t block = 256;
  std::vector<double> buf(static_cast<size_t>(block * win));
  for (int64_t t0 = 0; t0 < rows.frames(); t0 += block) {
    const int64_t t1 = std::min(rows.frames(), t0 + block);
    rows.rows(t0, t1, buf.data());
    for (int64_t t = t0; t < t1; ++t) {
      const double* row = buf.data() + (t - t0) * win;
      for (int k = 0; k < win; ++k) r.tg_mean[k] += row[k];
    }
  }
  for (double& v : r.tg_mean) v /= static_cast<double>(rows.frames());
  std::vector<double> bpms(static_cast<size_t>(win));
  bpms[0] = std::numeric_limits<double>::infinity();
  for (int k = 1; k < win; ++k) bpms[k] = 60.0 * sr / (static_cast<double>(c.hop_length) * k);
  std::vector<double> logprior(static_cast<size_t>(win));
  for (int k = 0; k < win; ++k) {
    const double d = (std::log2(bpms[k]) - std::log2(c.start_bpm)) / c.std_bpm;
    logprior[k] = -0.5 * d * d;
  }
  int max_idx = 0;
  for (int k = 0; k < win; ++k)
    if (bpms[k] < c.max_tempo) {
      max_idx = k;
      break;
    }
  for (int k = 0; k < max_idx; ++k) logprior[k] = -std::numeric_limits<double>::infinity();
  int best = 0;
  double best_v = -std::numeric_limits<double>::infinity();
  for (int k = 0; k < win; ++k) {
    const double v = std::log1p(1e6 * r.tg_mean[k]) + logprior[k];
    if (k == 0 || v > best_v) {  // np.argmax: the first maximum
      best_v = v;
      best = k;
    }
  }
  r.best_lag = best;
  r.bpm = bpms[best];
  return r;
}

BeatResult beat_track(std::span<const float> env, double sr, const BeatConfig& c) {
  BeatResult r;
  bool any = false;
  for (float v : env) any = any || v != 0.0f;
  if (!any) return r;  // tempo 0, no beats
  const TempoResult tr = estimate_tempo(env, sr, c);
  r.tg_mean = tr.tg_mean;
  r.tempo = tr.bpm;
  M2C_CHECK(r.tempo > 0, "beat_track: tempo must be > 0");
  const double fft_res = sr / c.hop_length;
  const int64_t period = static_cast<int64_t>(std::nearbyint(60.0 * fft_res / r.tempo));
  M2C_CHECK(period >= 1, "beat_track: beat period below one frame (tempo ", r.tempo, ")");
  r.period = static_cast<int>(period);
  const int64_t n = static_cast<int64_t>(env.size());
  // __beat_local_score: env / std(env, ddof=1) (float32), 'same'-convolved with a Gaussian.
  const float norm = std_ddof1_f32(env);
  std::vector<double> onsets(env.size());
  for (int64_t i = 0; i < n; ++i) onsets[i] = norm > 0 ? static_cast<double>(env[i] / norm) : env[i];
  std::vector<double> gw(static_cast<size_t>(2 * period + 1));
  for (int64_t j = -period; j <= period; ++j) {
    const double a = static_cast<double>(j) * 32.0 / static_cast<double>(period);
    gw[j + period] = std::exp(-0.5 * a * a);
  }
  r.localscore = convolve_same(onsets, gw);
  // __beat_track_dp
  const int64_t w_lo = -2 * period;
  const int64_t w_hi = -static_cast<int64_t>(std::nearbyint(static_cast<double>(period) / 2.0));
  const int64_t nw = w_hi - w_lo + 1;
  std::vector<double> txwt(static_cast<size_t>(nw));
  for (int64_t j = 0; j < nw; ++j) {
    const double l = std::log(-static_cast<double>(w_lo + j) / static_cast<double>(period));
    txwt[j] = -c.tightness * (l * l);
  }
  const double ls_max = *std::max_element(r.localscore.begin(), r.localscore.end());
  std::vector<int64_t> backlink(static_cast<size_t>(n), 0);
  r.cumscore.assign(static_cast<size_t>(n), 0.0);
  bool first_beat = true;
  for (int64_t i = 0; i < n; ++i) {
    const int64_t w0 = w_lo + i;  // window[0] at step i
    const int64_t z_pad = std::max<int64_t>(0, std::min(-w0, nw));
    int64_t best = 0;
    double best_v = -std::numeric_limits<double>::infinity();
    for (int64_t j = 0; j < nw; ++j) {
      const double cand = j >= z_pad ? txwt[j] + r.cumscore[w0 + j] : txwt[j];
      if (j == 0 || cand > best_v) {  // np.argmax: the first maximum
        best_v = cand;
        best = j;
      }
    }
    const double score = r.localscore[i];
    r.cumscore[i] = score + best_v;
    if (first_beat && score < 0.01 * ls_max) {
      backlink[i] = -1;
    } else {
      backlink[i] = w0 + best;
      first_beat = false;
    }
  }
  // __last_beat
  std::vector<char> ismax(static_cast<size_t>(n), 0);
  std::vector<double> maxvals;
  for (int64_t i = 0; i < n; ++i) {
    const double x = r.cumscore[i];
    const double l = r.cumscore[i > 0 ? i - 1 : 0], rr = r.cumscore[i + 1 < n ? i + 1 : n - 1];
    ismax[i] = x > l && x >= rr;
    if (ismax[i]) maxvals.push_back(x);
  }
  M2C_CHECK(!maxvals.empty(), "beat_track: the cumulative score has no local maximum");
  const double med = median_f64(maxvals);
  int64_t last = -1;
  for (int64_t i = 0; i < n; ++i)
    if (r.cumscore[i] * (ismax[i] ? 1.0 : 0.0) * 2.0 > med) last = i;
  M2C_CHECK(last >= 0, "beat_track: no frame passes the last-beat test");
  std::vector<int64_t> path{last};
  while (backlink[path.back()] >= 0) path.push_back(backlink[path.back()]);
  std::reverse(path.begin(), path.end());
  r.beats_untrimmed = path;
  // __trim_beats: smooth localscore[beats] with hann(5) (symmetric), keep [first valid, last valid).
  std::vector<double> lb(path.size());
  for (size_t i = 0; i < path.size(); ++i) lb[i] = r.localscore[path[i]];
  std::vector<double> h5(5);
  {
    const std::vector<double> fac = linspace(-3.141592653589793, 3.141592653589793, 5);
    for (int i = 0; i < 5; ++i) h5[i] = 0.5 + 0.5 * std::cos(fac[i]);
  }
  const std::vector<double> smooth = convolve_same(lb, h5);
  double thr = 0.0;
  if (c.trim) {
    double ss = 0.0;
    for (double v : smooth) ss += v * v;
    thr = 0.5 * std::sqrt(ss / static_cast<double>(smooth.size()));
  }
  int64_t vmin = -1, vmax = -1;
  for (size_t i = 0; i < smooth.size(); ++i)
    if (smooth[i] > thr) {
      if (vmin < 0) vmin = static_cast<int64_t>(i);
      vmax = static_cast<int64_t>(i);
    }
  M2C_CHECK(vmin >= 0, "beat_track: no beat above the trim threshold");
  r.beats.assign(path.begin() + vmin, path.begin() + vmax);  // librosa 0.8.1 drops the last valid beat
  return r;
}

}  // namespace m2c::audio
