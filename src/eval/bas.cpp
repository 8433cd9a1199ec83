// Beat Align Score as Bailando's beat_align_score.py computes it (see bas.h).
#include "m2c/eval/bas.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <nlohmann/json.hpp>

#include "float_mirror.h"
#include "m2c/base/error.h"
#include "m2c/io/file.h"
#include "m2c/io/npy.h"

namespace m2c::eval {

using detail::rounded;

template <class R>
std::vector<R> joint_speed_curve(const R* p, int64_t T) {  // p: (T, 24, 3) -> (T-1)
  M2C_CHECK(T >= 2, "joint speed curve: ", T, " frames, need at least 2");
  std::vector<R> v(static_cast<size_t>(T - 1));
  R s[kJoints];
  for (int64_t t = 0; t + 1 < T; ++t) {
    const R* a = p + t * kJoints * 3;
    const R* b = a + kJoints * 3;
    for (int j = 0; j < kJoints; ++j) {
      // np.sum(d ** 2, axis=2): 0 + d0² + d1² + d2², each rounded; then np.sqrt.
      R acc = 0;
      for (int c = 0; c < 3; ++c) {
        const R d = b[3 * j + c] - a[3 * j + c];
        acc += rounded(d * d);
      }
      s[j] = std::sqrt(acc);
    }
    // np.mean(axis=1) over 24: numpy's pairwise sum (8 accumulators, strided) then / 24.
    R r[8];
    for (int k = 0; k < 8; ++k) r[k] = s[k];
    for (int i = 8; i < kJoints; i += 8) {
      for (int k = 0; k < 8; ++k) r[k] += s[i + k];
    }
    const R sum = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
    v[t] = sum / static_cast<R>(kJoints);
  }
  return v;
}

namespace {

// numpy's pairwise summation of doubles (used by phi.sum()).
double pairwise_sum(const double* a, int64_t n) {
  if (n < 8) {
    double res = 0.;
    for (int64_t i = 0; i < n; ++i) res += a[i];
    return res;
  }
  if (n <= 128) {
    double r[8];
    for (int k = 0; k < 8; ++k) r[k] = a[k];
    int64_t i = 8;
    for (; i < n - (n % 8); i += 8) {
      for (int k = 0; k < 8; ++k) r[k] += a[i + k];
    }
    double res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
    for (; i < n; ++i) res += a[i];
    return res;
  }
  int64_t n2 = n / 2;
  n2 -= n2 % 8;
  return pairwise_sum(a, n2) + pairwise_sum(a + n2, n - n2);
}

// Index of sample i (possibly outside [0, n)) under scipy's 'reflect' (d c b a | a b c d | d c b
// a), repeated for short signals.
int64_t reflect_index(int64_t i, int64_t n) {
  const int64_t period = 2 * n;
  int64_t k = i % period;
  if (k < 0) k += period;
  return k < n ? k : period - 1 - k;
}

}  // namespace

template <class R>
std::vector<R> gaussian_filter1d(const std::vector<R>& x, double sigma, double truncate) {
  M2C_CHECK(sigma > 0 && std::isfinite(sigma), "gaussian filter: sigma ", sigma, " must be > 0");
  const int64_t n = static_cast<int64_t>(x.size());
  M2C_CHECK(n >= 1, "gaussian filter: empty signal");
  const int64_t radius = static_cast<int64_t>(truncate * sigma + 0.5);
  // scipy _gaussian_kernel1d: exp(-0.5 / sigma² * x²) / sum.
  std::vector<double> w(2 * radius + 1);
  const double c = -0.5 / (sigma * sigma);
  for (int64_t k = -radius; k <= radius; ++k)
    w[k + radius] = std::exp(c * static_cast<double>(k * k));
  const double total = pairwise_sum(w.data(), static_cast<int64_t>(w.size()));
  for (double& v : w) v /= total;
  // The padded line in double, then scipy's symmetric correlate loop:
  // out = x[i]·w[0] + Σ_{k=radius..1} (x[i−k] + x[i+k])·w[k].
  std::vector<double> line(n + 2 * radius);
  for (int64_t i = -radius; i < n + radius; ++i)
    line[i + radius] = static_cast<double>(x[reflect_index(i, n)]);
  const double* fw = w.data() + radius;
  std::vector<R> out(n);
  for (int64_t i = 0; i < n; ++i) {
    const double* il = line.data() + radius + i;
    double acc = rounded(il[0] * fw[0]);
    for (int64_t jj = -radius; jj < 0; ++jj) acc += rounded((il[jj] + il[-jj]) * fw[jj]);
    out[i] = static_cast<R>(acc);
  }
  return out;
}

template <class R>
std::vector<int64_t> strict_local_minima(const std::vector<R>& x) {
  std::vector<int64_t> out;
  for (size_t i = 1; i + 1 < x.size(); ++i) {
    if (x[i] < x[i - 1] && x[i] < x[i + 1]) out.push_back(static_cast<int64_t>(i));
  }
  return out;
}

template std::vector<float> joint_speed_curve<float>(const float*, int64_t);
template std::vector<double> joint_speed_curve<double>(const double*, int64_t);
template std::vector<float> gaussian_filter1d<float>(const std::vector<float>&, double, double);
template std::vector<double> gaussian_filter1d<double>(const std::vector<double>&, double, double);
template std::vector<int64_t> strict_local_minima<float>(const std::vector<float>&);
template std::vector<int64_t> strict_local_minima<double>(const std::vector<double>&);

std::vector<int64_t> music_beat_frames(const io::NdArray& music, int column, int64_t limit,
                                       const std::string& name) {
  M2C_CHECK(music.ndim() == 2, "music '", name, "': shape ", music.shape_str(),
            ", expected (T, C) with the beat one-hot in column ", column);
  M2C_CHECK(music.shape[1] > column, "music '", name, "': shape ", music.shape_str(),
            " has no beat column ", column);
  const int64_t T = music.shape[0], C = music.shape[1];
  // Only the beat column is read (a 60 fps music feature is ~2 MB per 20 s).
  std::vector<double> converted;
  auto value = [&](int64_t i) -> double {
    const size_t at = static_cast<size_t>(i * C + column);
    if (music.dtype == io::DType::kF32) {
      float f;
      std::memcpy(&f, music.bytes.data() + 4 * at, 4);
      return f;
    }
    if (music.dtype == io::DType::kF64) {
      double d;
      std::memcpy(&d, music.bytes.data() + 8 * at, 8);
      return d;
    }
    if (converted.empty()) converted = music.to_f64();
    return converted[at];
  };
  std::vector<int64_t> beats;
  for (int64_t i = 0; i < std::min(T, limit); ++i) {
    const double b = value(i);
    M2C_CHECK(std::isfinite(b), "music '", name, "': non-finite beat value ", b, " at frame ", i);
    if (b != 0) beats.push_back(i);
  }
  return beats;
}

double beat_align_score(const std::vector<int64_t>& music_beats,
                        const std::vector<int64_t>& motion_beats, double sigma_frames) {
  M2C_CHECK(!music_beats.empty(), "beat align score: no music beats");
  if (motion_beats.empty()) return 0.0;
  const double two_var_half = sigma_frames * sigma_frames;  // exp(-d² / 2 / σ²)
  double ba = 0;
  for (int64_t b : music_beats) {
    int64_t best = std::numeric_limits<int64_t>::max();
    for (int64_t m : motion_beats) best = std::min(best, (m - b) * (m - b));
    ba += std::exp(-static_cast<double>(best) / 2.0 / two_var_half);
  }
  return ba / static_cast<double>(music_beats.size());
}

namespace {

template <class R>
BasDetail bas_of(const std::vector<R>& pos, int64_t T, const io::NdArray& music,
                 const BasConfig& cfg, const std::string& name) {
  BasDetail d;
  const std::vector<R> curve =
      gaussian_filter1d(joint_speed_curve(pos.data(), T), cfg.smooth_sigma);
  d.n_curve = static_cast<int64_t>(curve.size());
  d.motion_beats = strict_local_minima(curve);
  d.music_beats = music_beat_frames(music, cfg.beat_column, d.n_curve, name);
  M2C_CHECK(!d.music_beats.empty(), "music '", name, "' has no beat (column ", cfg.beat_column,
            " non-zero) in the first ", d.n_curve, " frames: BAS is undefined for it");
  d.score = beat_align_score(d.music_beats, d.motion_beats, cfg.sigma_frames);
  return d;
}

}  // namespace

BasDetail motion_bas(const Motion& m, const io::NdArray& music, const BasConfig& cfg,
                     const std::string& name) {
  return m.is_f64 ? bas_of(m.f64, m.frames, music, cfg, name)
                  : bas_of(m.f32, m.frames, music, cfg, name);
}

io::NdArray load_music(const std::string& path) {
  if (path.size() > 5 && path.compare(path.size() - 5, 5, ".json") == 0) {
    const nlohmann::json j = nlohmann::json::parse(io::read_text_file(path), nullptr, false);
    M2C_CHECK(!j.is_discarded(), "music '", path, "': not valid JSON");
    M2C_CHECK(j.is_object() && j.contains("music_array") && j["music_array"].is_array(), "music '",
              path, "': expected an object with a 'music_array' list");
    const auto& rows = j["music_array"];
    const int64_t T = static_cast<int64_t>(rows.size());
    M2C_CHECK(T > 0 && rows[0].is_array(), "music '", path,
              "': 'music_array' must be a list of rows");
    const int64_t C = static_cast<int64_t>(rows[0].size());
    std::vector<double> v;
    v.reserve(T * C);
    for (int64_t i = 0; i < T; ++i) {
      M2C_CHECK(rows[i].is_array() && static_cast<int64_t>(rows[i].size()) == C, "music '", path,
                "': row ", i, " is not a list of ", C, " numbers");
      for (const auto& x : rows[i]) {
        M2C_CHECK(x.is_number(), "music '", path, "': non-numeric value in row ", i);
        v.push_back(x.get<double>());
      }
    }
    return io::make_f64({T, C}, v.data());
  }
  return io::parse_npy(io::read_file(path), path);
}

}  // namespace m2c::eval
