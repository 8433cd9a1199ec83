// Bailando's kinetic (72-d) and manual/geometric (32-d) motion features, with the upstream
// quirks that published numbers depend on (see features.h and REFERENCE.md §4.3-4.4).
#include "m2c/eval/features.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "m2c/base/error.h"

namespace m2c::eval {

// ---------------------------------------------------------------------------------------------
// Kinetic features. For joint j and frame i in 1..T-1 (d[k] = p[k] - p[k-1], in R):
//   velocity = Σ_{k=max(1,i-2)}^{min(T-1,i+2)} d[k] / (count · dt)            (double sum)
//   h += |velocity_xz|², v += velocity_y²
//   accel term a[k] = ((p[k+1]-p[k])/dt - (p[k] - p[k-1]/dt)) / dt  (R; the precedence bug)
//   e += ‖Σ_{k=max(1,i-2)}^{min(T-2,i+2)} a[k] / count‖
// and each sum is divided by T-1. dt = 1/60 (in R where numpy divides a float array by it).
template <class R>
KineticVec kinetic_features(const R* p, int64_t T) {  // p: (T, 24, 3)
  M2C_CHECK(T >= kMinFrames, "kinetic features: ", T, " frames, need at least ", kMinFrames);
  const double dt = 1.0 / 60.0;
  const R dt_r = static_cast<R>(dt);
  std::vector<R> d(static_cast<size_t>(T) * 3), a(static_cast<size_t>(T) * 3);
  KineticVec out{};
  auto at = [&](int64_t t, int j, int c) { return p[(t * kJoints + j) * 3 + c]; };
  for (int j = 0; j < kJoints; ++j) {
    for (int64_t k = 1; k < T; ++k) {
      for (int c = 0; c < 3; ++c) d[k * 3 + c] = at(k, j, c) - at(k - 1, j, c);
    }
    for (int64_t k = 1; k + 1 < T; ++k) {
      for (int c = 0; c < 3; ++c) {
        const R v2 = (at(k + 1, j, c) - at(k, j, c)) / dt_r;
        const R v1 = at(k, j, c) - at(k - 1, j, c) / dt_r;  // sic: upstream precedence
        a[k * 3 + c] = (v2 - v1) / dt_r;
      }
    }
    double h = 0, v = 0, e = 0;
    for (int64_t i = 1; i < T; ++i) {
      const int64_t lo = std::max<int64_t>(1, i - 2);
      const int64_t hi_v = std::min<int64_t>(T - 1, i + 2);
      double s[3] = {0, 0, 0};
      for (int64_t k = lo; k <= hi_v; ++k) {
        for (int c = 0; c < 3; ++c) s[c] += static_cast<double>(d[k * 3 + c]);
      }
      const double denom = static_cast<double>(hi_v - lo + 1) * dt;
      const double vx = s[0] / denom, vy = s[1] / denom, vz = s[2] / denom;
      h += vx * vx + vz * vz;
      v += vy * vy;
      const int64_t hi_a = std::min<int64_t>(T - 2, i + 2);
      double acc[3] = {0, 0, 0};
      for (int64_t k = lo; k <= hi_a; ++k) {
        for (int c = 0; c < 3; ++c) acc[c] += static_cast<double>(a[k * 3 + c]);
      }
      const double cnt = static_cast<double>(hi_a - lo + 1);
      const double ax = acc[0] / cnt, ay = acc[1] / cnt, az = acc[2] / cnt;
      e += std::sqrt(ax * ax + ay * ay + az * az);
    }
    const double n = static_cast<double>(T) - 1.0;
    out[j * 3 + 0] = static_cast<float>(h / n);
    out[j * 3 + 1] = static_cast<float>(v / n);
    out[j * 3 + 2] = static_cast<float>(e / n);
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// Manual features: 32 boolean predicates per frame (cur = frame t, prev = t-1), in double.
namespace {

struct V3 {
  double x, y, z;
};
inline V3 operator-(V3 a, V3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
inline double dot(V3 a, V3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline double norm(V3 a) { return std::sqrt(dot(a, a)); }
inline V3 cross(V3 a, V3 b) {  // np.cross
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}

// SMPL joint ids (manual_new.py's names) and the pseudo-points.
enum J : int {
  kRoot = 0,
  kLHip = 1,
  kRHip = 2,
  kBelly = 3,
  kLKnee = 4,
  kRKnee = 5,
  kLAnkle = 7,
  kRAnkle = 8,
  kChest = 9,
  kLToes = 10,
  kRToes = 11,
  kNeck = 12,
  kLShoulder = 16,
  kRShoulder = 17,
  kLElbow = 18,
  kRElbow = 19,
  kLWrist = 20,
  kRWrist = 21,
  kZero = -1,
  kYUnit = -2,
  kMinusYUnit = -3,
  kYMin = -4,
};

enum class Kind { kMove, kNMove, kPlane, kNPlane, kAngle, kFast };

struct Predicate {
  Kind kind;
  int j1, j2, j3, j4;
  double th, lo, hi;  // th for move/nmove/plane/nplane/fast; (lo, hi) for angle
};

const double kTimePerFrame = 1 / 120.0;  // utils.py's default, never overridden (data is 60 fps)

// clang-format off
std::vector<Predicate> make_predicates() {
  const ManualConstants c = manual_constants();
  const double hl = c.hl, sw = c.sw, hw = c.hw;
  using K = Kind;
  auto P = [](K k, int a, int b, int c3, int d, double th) {
    return Predicate{k, a, b, c3, d, th, 0, 0};
  };
  auto mv = [&](int a, int b, int c3, int d, double th) { return P(K::kMove, a, b, c3, d, th); };
  auto nmv = [&](int a, int b, int c3, int d, double th) { return P(K::kNMove, a, b, c3, d, th); };
  auto pl = [&](int a, int b, int c3, int d, double th) { return P(K::kPlane, a, b, c3, d, th); };
  auto npl = [&](int a, int b, int c3, int d, double th) { return P(K::kNPlane, a, b, c3, d, th); };
  auto ang = [](int a, int b, int c3, int d, double lo, double hi) {
    return Predicate{K::kAngle, a, b, c3, d, 0, lo, hi};
  };
  auto fst = [&](int a, double th) { return P(K::kFast, a, a, a, a, th); };
  return {
      nmv(kNeck, kRHip, kLHip, kRWrist, 1.8 * hl),         // 1
      nmv(kNeck, kLHip, kRHip, kLWrist, 1.8 * hl),         // 2
      npl(kChest, kNeck, kNeck, kRWrist, 0.2 * hl),        // 3
      npl(kChest, kNeck, kNeck, kLWrist, 0.2 * hl),        // 4
      mv(kBelly, kChest, kChest, kRWrist, 1.8 * hl),       // 5
      mv(kBelly, kChest, kChest, kLWrist, 1.8 * hl),       // 6
      ang(kRElbow, kRShoulder, kRElbow, kRWrist, 0, 110),  // 7
      ang(kLElbow, kLShoulder, kLElbow, kLWrist, 0, 110),  // 8
      npl(kLShoulder, kRShoulder, kLWrist, kRWrist, 2.5 * sw),  // 9
      mv(kLWrist, kRWrist, kRWrist, kLWrist, 1.4 * hl),    // 10
      mv(kRWrist, kRoot, kLWrist, kRoot, 1.4 * hl),        // 11
      mv(kLWrist, kRoot, kRWrist, kRoot, 1.4 * hl),        // 12
      fst(kRWrist, 2.5 * hl),                              // 13
      fst(kLWrist, 2.5 * hl),                              // 14
      pl(kRoot, kLHip, kLToes, kRAnkle, 0.38 * hl),        // 15
      pl(kRoot, kRHip, kRToes, kLAnkle, 0.38 * hl),        // 16
      npl(kZero, kYUnit, kYMin, kRAnkle, 1.2 * hl),        // 17
      npl(kZero, kYUnit, kYMin, kLAnkle, 1.2 * hl),        // 18
      npl(kLHip, kRHip, kLAnkle, kRAnkle, 2.1 * hw),       // 19
      ang(kRKnee, kRHip, kRKnee, kRAnkle, 0, 110),         // 20
      ang(kLKnee, kLHip, kLKnee, kLAnkle, 0, 110),         // 21
      fst(kRAnkle, 2.5 * hl),                              // 22
      fst(kLAnkle, 2.5 * hl),                              // 23
      ang(kNeck, kRoot, kRShoulder, kRElbow, 25, 180),     // 24
      ang(kNeck, kRoot, kLShoulder, kLElbow, 25, 180),     // 25
      ang(kNeck, kRoot, kRHip, kRKnee, 50, 180),           // 26
      ang(kNeck, kRoot, kLHip, kLKnee, 50, 180),           // 27
      pl(kRAnkle, kNeck, kLAnkle, kRoot, 0.5 * hl),        // 28
      ang(kNeck, kRoot, kZero, kYUnit, 70, 110),           // 29
      npl(kZero, kMinusYUnit, kYMin, kRWrist, -1.2 * hl),  // 30
      npl(kZero, kMinusYUnit, kYMin, kLWrist, -1.2 * hl),  // 31
      fst(kRoot, 2.3 * hl),                                // 32
  };
}
// clang-format on

const std::vector<Predicate>& predicates() {
  static const std::vector<Predicate> kPredicates = make_predicates();
  return kPredicates;
}

}  // namespace

ManualConstants manual_constants() {
  // manual_new.py's hard-coded rest-pose joints (the SMPL template, REFERENCE.md §4.4).
  const V3 lshoulder{1.99113488e-01, 2.36807942e-01, -1.80702247e-02};
  const V3 lelbow{4.54445392e-01, 2.21158922e-01, -4.10167128e-02};
  const V3 rshoulder{-1.91692337e-01, 2.36928746e-01, -1.23055102e-02};
  const V3 lhip{5.64076714e-02, -3.23069185e-01, 1.09197125e-02};
  const V3 rhip{-6.24834076e-02, -3.31302464e-01, 1.50412619e-02};
  return {norm(lshoulder - lelbow), norm(lshoulder - rshoulder), norm(lhip - rhip)};
}

template <class R>
std::vector<uint32_t> manual_predicates(const R* p, int64_t T) {  // p: (T, 24, 3)
  M2C_CHECK(T >= 2, "manual features: ", T, " frames, need at least 2");
  const auto& preds = predicates();
  std::vector<uint32_t> bits(static_cast<size_t>(T - 1), 0u);
  V3 cur[kJoints], prev[kJoints];
  auto load = [&](int64_t t, V3* out) {
    const R* f = p + t * kJoints * 3;
    for (int j = 0; j < kJoints; ++j)
      out[j] = {double(f[3 * j]), double(f[3 * j + 1]), double(f[3 * j + 2])};
  };
  load(0, cur);
  for (int64_t t = 1; t < T; ++t) {
    std::copy(cur, cur + kJoints, prev);
    load(t, cur);
    double ymin = cur[0].y;
    for (int j = 1; j < kJoints; ++j) ymin = std::min(ymin, cur[j].y);
    auto pos = [&](int j) -> V3 {
      switch (j) {
        case kZero:
          return {0, 0, 0};
        case kYUnit:
          return {0, 1, 0};
        case kMinusYUnit:
          return {0, -1, 0};
        case kYMin:
          return {0, ymin, 0};
        default:
          return cur[j];
      }
    };
    uint32_t mask = 0;
    for (int f = 0; f < kManualDim; ++f) {
      const Predicate& q = preds[f];
      bool hit = false;
      switch (q.kind) {
        case Kind::kMove: {  // the moving point is j3; j4 is ignored (upstream)
          const V3 vel = (cur[q.j3] - cur[q.j1]) - (prev[q.j3] - prev[q.j1]);
          const V3 dir = cur[q.j2] - cur[q.j1];
          hit = dot(vel, dir) / norm(dir) / kTimePerFrame > q.th;
          break;
        }
        case Kind::kNMove: {
          const V3 vel = (cur[q.j4] - cur[q.j1]) - (prev[q.j4] - prev[q.j1]);
          const V3 dir = cross(cur[q.j3] - cur[q.j1], cur[q.j2] - cur[q.j1]);
          hit = dot(vel, dir) / norm(dir) / kTimePerFrame > q.th;
          break;
        }
        case Kind::kPlane: {
          const V3 a = pos(q.j1);
          const V3 n = cross(pos(q.j3) - a, pos(q.j2) - a);
          hit = dot(n, pos(q.j4) - a) / norm(n) > q.th;
          break;
        }
        case Kind::kNPlane: {
          const V3 n = pos(q.j2) - pos(q.j1);
          hit = dot(n, pos(q.j4) - pos(q.j3)) / norm(n) > q.th;
          break;
        }
        case Kind::kAngle: {
          const V3 u = pos(q.j2) - pos(q.j1), w = pos(q.j4) - pos(q.j3);
          const double deg = std::acos(dot(u, w) / (norm(u) * norm(w))) * (180.0 / M_PI);
          hit = deg > q.lo && deg < q.hi;  // strict; NaN is false
          break;
        }
        case Kind::kFast:
          hit = norm(cur[q.j1] - prev[q.j1]) / kTimePerFrame > q.th;
          break;
      }
      if (hit) mask |= 1u << f;
    }
    bits[static_cast<size_t>(t - 1)] = mask;
  }
  return bits;
}

template <class R>
ManualVec manual_features(const R* p, int64_t T) {  // p: (T, 24, 3)
  const std::vector<uint32_t> bits = manual_predicates(p, T);
  std::array<int64_t, kManualDim> count{};
  for (uint32_t mask : bits)
    for (int f = 0; f < kManualDim; ++f) count[f] += (mask >> f) & 1u;
  ManualVec out{};
  for (int f = 0; f < kManualDim; ++f) {
    out[f] = static_cast<float>(count[f]) / static_cast<float>(T - 1);  // float32 mean
  }
  return out;
}

template KineticVec kinetic_features<float>(const float*, int64_t);
template KineticVec kinetic_features<double>(const double*, int64_t);
template ManualVec manual_features<float>(const float*, int64_t);
template ManualVec manual_features<double>(const double*, int64_t);
template std::vector<uint32_t> manual_predicates<float>(const float*, int64_t);
template std::vector<uint32_t> manual_predicates<double>(const double*, int64_t);

namespace {

template <class R>
SeqFeatures features_of(const std::vector<R>& src, int64_t frames, int64_t crop,
                        const std::string& name) {
  const int64_t T = crop > 0 ? std::min(frames, crop) : frames;
  M2C_CHECK(T >= kMinFrames, "'", name, "': ", T, " frames after the crop, need at least ",
            kMinFrames);
  std::vector<R> q(static_cast<size_t>(T) * kJoints * 3);
  const R r0 = src[0], r1 = src[1], r2 = src[2];  // first-frame root
  for (int64_t i = 0; i < T * kJoints; ++i) {
    q[3 * i + 0] = src[3 * i + 0] - r0;
    q[3 * i + 1] = src[3 * i + 1] - r1;
    q[3 * i + 2] = src[3 * i + 2] - r2;
  }
  SeqFeatures f;
  f.kinetic = kinetic_features(q.data(), T);
  f.manual = manual_features(q.data(), T);
  for (int i = 0; i < kKineticDim; ++i) {
    M2C_CHECK(std::isfinite(f.kinetic[i]), "'", name, "': kinetic feature ", i, " is ",
              f.kinetic[i], " (positions too large for float32 features?)");
  }
  return f;
}

}  // namespace

SeqFeatures motion_features(const Motion& m, int64_t crop_frames, const std::string& name) {
  return m.is_f64 ? features_of(m.f64, m.frames, crop_frames, name)
                  : features_of(m.f32, m.frames, crop_frames, name);
}

}  // namespace m2c::eval
