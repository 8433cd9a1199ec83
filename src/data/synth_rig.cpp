// The synthetic dancer's rig: pose controls -> SMPL axis-angles (see synth_rig.h).
#include "synth_rig.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <utility>

#include "m2c/motion/skeleton.h"

namespace m2c::data::rig {

namespace {

using Vec3 = std::array<double, 3>;
using Mat3 = std::array<double, 9>;  // row-major

Vec3 sub(const Vec3& a, const Vec3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
Vec3 add(const Vec3& a, const Vec3& b) { return {a[0] + b[0], a[1] + b[1], a[2] + b[2]}; }
Vec3 scale(const Vec3& a, double s) { return {a[0] * s, a[1] * s, a[2] * s}; }
double dot(const Vec3& a, const Vec3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
double norm(const Vec3& a) { return std::sqrt(dot(a, a)); }
Vec3 cross(const Vec3& a, const Vec3& b) {
  return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
Vec3 unit(const Vec3& a) { return scale(a, 1.0 / norm(a)); }

Mat3 mul(const Mat3& a, const Mat3& b) {
  Mat3 o{};
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c)
      o[r * 3 + c] = a[r * 3] * b[c] + a[r * 3 + 1] * b[3 + c] + a[r * 3 + 2] * b[6 + c];
  return o;
}
Vec3 mul(const Mat3& a, const Vec3& v) {
  return {a[0] * v[0] + a[1] * v[1] + a[2] * v[2], a[3] * v[0] + a[4] * v[1] + a[5] * v[2],
          a[6] * v[0] + a[7] * v[1] + a[8] * v[2]};
}
Mat3 transpose(const Mat3& a) { return {a[0], a[3], a[6], a[1], a[4], a[7], a[2], a[5], a[8]}; }
Mat3 rot(const Vec3& aa) { return motion::axis_angle_to_matrix(aa.data()); }
Mat3 rot_x(double t) { return rot({t, 0, 0}); }
Mat3 rot_y(double t) { return rot({0, t, 0}); }
Mat3 rot_z(double t) { return rot({0, 0, t}); }

// Axis-angle of a rotation matrix (|result| in [0, pi]).
Vec3 log_map(const Mat3& R) {
  const double c = std::clamp((R[0] + R[4] + R[8] - 1.0) / 2.0, -1.0, 1.0);
  const double th = std::acos(c);
  const Vec3 w = {R[7] - R[5], R[2] - R[6], R[3] - R[1]};  // 2 sin(th) axis
  if (th < 1e-6) return scale(w, 0.5);
  if (th < M_PI - 1e-4) return scale(w, th / (2.0 * std::sin(th)));
  // Near pi: R ~ 2 a a^T - I; the axis from the largest diagonal entry, the sign from w.
  int k = 0;
  for (int i = 1; i < 3; ++i)
    if (R[i * 4] > R[k * 4]) k = i;
  Vec3 a{};
  a[k] = std::sqrt(std::max(0.0, (R[k * 4] + 1.0) / 2.0));
  for (int j = 0; j < 3; ++j)
    if (j != k) a[j] = (R[k * 3 + j] + R[j * 3 + k]) / (4.0 * a[k]);
  a = unit(a);
  if (dot(a, w) < 0) a = scale(a, -1.0);
  return scale(a, th);
}

// Orthonormal frame (columns): a, b made orthogonal to a, a x b.
Mat3 frame_of(const Vec3& a_in, const Vec3& b_in) {
  const Vec3 a = unit(a_in);
  const Vec3 b = unit(sub(b_in, scale(a, dot(a, b_in))));
  const Vec3 c = cross(a, b);
  return {a[0], b[0], c[0], a[1], b[1], c[1], a[2], b[2], c[2]};
}

Vec3 offset(int j) {
  const auto& o = motion::kRestOffsets[static_cast<size_t>(j)];
  return {o[0], o[1], o[2]};
}

double smoothstep(double x) {
  x = std::clamp(x, 0.0, 1.0);
  return x * x * (3 - 2 * x);
}

// Two-bone leg geometry of one side: hip -> knee (thigh) -> ankle (shin); the knee flexes about
// the thigh's x axis. dist(theta) = |thigh + R_x(theta) shin|.
struct Leg {
  Vec3 hip, thigh, shin, toe;
  double a, r, phi, l2;  // |thigh + R_x(t) shin|^2 = l2 + 2 (a + r cos(t - phi))
  double d_stand, d_top, d_min;
  explicit Leg(int s)
      : hip(offset(1 + s)), thigh(offset(4 + s)), shin(offset(7 + s)), toe(offset(10 + s)) {
    a = thigh[0] * shin[0];
    const double b = thigh[1] * shin[1] + thigh[2] * shin[2];
    const double c = thigh[2] * shin[1] - thigh[1] * shin[2];
    r = std::hypot(b, c);
    phi = std::atan2(c, b);
    l2 = dot(thigh, thigh) + dot(shin, shin);
    d_stand = dist(kStandingKnee);
    d_top = dist(phi + 0.06);
    d_min = dist(2.45);
  }
  static constexpr double kStandingKnee = 0.22;  // rad of knee flexion when standing
  double dist(double t) const { return std::sqrt(l2 + 2 * (a + r * std::cos(t - phi))); }
  double knee_for(double d) const {
    const double q = ((d * d - l2) / 2 - a) / r;
    return phi + std::acos(std::clamp(q, -1.0, 1.0));
  }
  // Reach: exact up to the standing length, then a smooth saturation towards d_top (a jump's
  // extended leg), never below d_min.
  double reach(double d) const {
    if (d > d_stand) {
      const double span = d_top - d_stand;
      return d_stand + span * std::tanh((d - d_stand) / span);
    }
    return std::max(d, d_min);
  }
};

const Leg& leg(int s) {
  static const Leg kLegs[2] = {Leg(0), Leg(1)};
  return kLegs[s];
}

double softmin(double x, double y, double tau) {
  const double m = std::min(x, y);
  return m - tau * std::log1p(std::exp(-std::fabs(x - y) / tau));
}

// Smooth max(0, x - at) (softplus of width k): how far x is past a limit.
double soft_excess(double x, double at, double k) { return k * std::log1p(std::exp((x - at) / k)); }

void put(std::array<double, 72>& aa, int j, const Vec3& v) {
  for (int c = 0; c < 3; ++c) aa[static_cast<size_t>(j * 3 + c)] = v[c];
}

}  // namespace

std::array<double, 2> rotate_ground(double x, double z, double yaw) {
  const double c = std::cos(yaw), s = std::sin(yaw);
  return {x * c + z * s, -x * s + z * c};
}

Pose to_world(const Pose& p, const Frame& f) {
  Pose w = p;
  const auto r = rotate_ground(p[kRx], p[kRz], f.yaw);
  w[kRx] = f.x + r[0];
  w[kRz] = f.z + r[1];
  w[kYaw] = p[kYaw] + f.yaw;
  for (int s = 0; s < 2; ++s) {
    const auto q = rotate_ground(p[kFx + s], p[kFz + s], f.yaw);
    w[kFx + s] = f.x + q[0];
    w[kFz + s] = f.z + q[1];
    w[kFyaw + s] = p[kFyaw + s] + f.yaw;
  }
  return w;
}

Pose mirrored(const Pose& p) {
  Pose m = p;
  for (int i : {kRx, kYaw, kRoll, kSide, kTwist, kHead}) m[i] = -p[i];
  for (int base = kFx; base < kCount; base += 2) std::swap(m[base], m[base + 1]);
  for (int s = 0; s < 2; ++s) {
    m[kFx + s] = -m[kFx + s];
    m[kFyaw + s] = -m[kFyaw + s];
  }
  return m;
}

Pose blend(const Pose& a, const Pose& b, double u, const std::function<double(double)>& ease,
           std::array<double, 2>* arc) {
  const double e = ease(u);
  const double early = ease(std::min(1.0, 2 * u)), late = ease(std::max(0.0, 2 * u - 1));
  Pose p;
  for (int i = 0; i < kCount; ++i) p[i] = a[i] + (b[i] - a[i]) * e;
  // Feet: each has its own progress. When both feet move in one beat (other than taking off or
  // landing together: a jump), they move one after the other, half a beat each: first the one
  // that ends on the floor (a foot coming down lands while the other is still planted), else the
  // longer step; so one foot stays on the floor.
  double dist[2], prog[2] = {e, e};
  bool grounded[2], moving[2], lands[2];
  for (int s = 0; s < 2; ++s) {
    dist[s] = std::hypot(b[kFx + s] - a[kFx + s], b[kFz + s] - a[kFz + s]);
    grounded[s] = a[kFh + s] < 1e-9 && b[kFh + s] < 1e-9;
    moving[s] = dist[s] > 0.01 || std::fabs(b[kFh + s] - a[kFh + s]) > 1e-3;
    lands[s] = b[kFh + s] < 1e-9;
  }
  const bool jump = (a[kFh] > 1e-9 && a[kFh + 1] > 1e-9) || (b[kFh] > 1e-9 && b[kFh + 1] > 1e-9);
  const bool turning = std::fabs(b[kYaw] - a[kYaw]) > 0.2;  // feet step around the pivot together
  if (moving[0] && moving[1] && !jump && !turning) {
    const int first = lands[0] != lands[1] ? (lands[0] ? 0 : 1) : (dist[0] >= dist[1] ? 0 : 1);
    prog[first] = early;
    prog[1 - first] = late;
  }
  for (int s = 0; s < 2; ++s) {
    for (int i : {kFx + s, kFz + s, kFyaw + s, kFpitch + s}) p[i] = a[i] + (b[i] - a[i]) * prog[s];
    p[kFh + s] = a[kFh + s] + (b[kFh + s] - a[kFh + s]) * prog[s];
    double lift = 0;
    if (grounded[s]) {  // a step is lifted on an arc, zero speed at both ends
      const double sn = std::sin(M_PI * prog[s]);
      lift = 0.15 * (1 - std::exp(-dist[s] / 0.15)) * sn * sn;
    }
    p[kFh + s] += lift;
    if (arc) (*arc)[static_cast<size_t>(s)] = lift;
  }
  const double turn = b[kYaw] - a[kYaw];
  if (std::fabs(turn) < 1e-6) return p;
  // Centre c of the rotation by `turn` that takes a's root to b's: (I - R) c = rb - R ra; the
  // root and the feet are carried around it, plus the linear remainder.
  const auto ra = rotate_ground(a[kRx], a[kRz], turn);
  const double bx = b[kRx] - ra[0], bz = b[kRz] - ra[1];
  const double cs = std::cos(turn), sn = std::sin(turn);
  // R = [[cs, sn], [-sn, cs]] on (x, z); I - R = [[1 - cs, -sn], [sn, 1 - cs]].
  const double det = (1 - cs) * (1 - cs) + sn * sn;
  const double cx = ((1 - cs) * bx + sn * bz) / det, cz = (-sn * bx + (1 - cs) * bz) / det;
  auto carry = [&](int ix, int iz, double f) {
    const auto full = rotate_ground(a[ix] - cx, a[iz] - cz, turn);
    const auto part = rotate_ground(a[ix] - cx, a[iz] - cz, turn * f);
    p[ix] = cx + part[0] + f * (b[ix] - (cx + full[0]));
    p[iz] = cz + part[1] + f * (b[iz] - (cz + full[1]));
  };
  carry(kRx, kRz, e);
  for (int s = 0; s < 2; ++s) carry(kFx + s, kFz + s, prog[s]);
  return p;
}

double flat_ankle_height(int side) { return -leg(side).toe[1]; }
double standing_leg_length(int side) { return leg(side).d_stand; }

RigOutput solve(const Pose& p, double floor, const std::array<double, 2>& arc) {
  RigOutput out;
  // Root orientation: facing, then forward tilt, then lean (R_z(+) leans to the right).
  const Mat3 R0 = mul(rot_y(p[kYaw]), mul(rot_x(p[kPitch]), rot_z(-p[kRoll])));
  put(out.aa, 0, log_map(R0));

  // Feet: flat-foot orientation (facing, toes pointed), ankle targets with the toes on the floor.
  Mat3 F[2];
  Vec3 target[2];
  for (int s = 0; s < 2; ++s) {
    F[s] = mul(rot_y(p[kFyaw + s]), rot_x(p[kFpitch + s]));
    const double drop = -mul(F[s], leg(s).toe)[1];  // ankle above the toes
    target[s] = {p[kFx + s], floor + drop + p[kFh + s], p[kFz + s]};
  }
  // Root height: the highest at which each foot is reached with the standing knee bend (a
  // smooth minimum over the feet), plus kDy. A stepping foot counts as if it slid along the
  // floor (its arc lift left out), so the body lowers into a long step while the foot travels,
  // not when it lands.
  auto root_at = [&](const Vec3* tgt) {
    double h[2];
    for (int s = 0; s < 2; ++s) {
      const Vec3 ho = mul(R0, leg(s).hip);
      const double hx = tgt[s][0] - (p[kRx] + ho[0]), hz = tgt[s][2] - (p[kRz] + ho[2]);
      const double ds = leg(s).d_stand;
      double q = ds * ds - (hx * hx + hz * hz);
      const double q0 = 0.35 * 0.35;
      if (q < q0) q = q0 * std::exp((q - q0) / q0);  // smooth floor for feet far to the side
      h[s] = tgt[s][1] - arc[static_cast<size_t>(s)] - ho[1] + std::sqrt(q);
    }
    return Vec3{p[kRx], softmin(h[0], h[1], 0.025) + p[kDy], p[kRz]};
  };

  // Legs: two-bone IK; the knee flexes about the foot's lateral axis (knees over the toes).
  auto solve_leg = [&](int s, const Vec3& root, const Vec3& tgt, Mat3& Rh, double& knee) {
    const Leg& L = leg(s);
    const Vec3 dv = sub(tgt, add(root, mul(R0, L.hip)));
    knee = L.knee_for(L.reach(norm(dv)));
    const Vec3 v = add(L.thigh, mul(rot_x(knee), L.shin));  // ankle in the thigh frame
    Rh = mul(frame_of(dv, mul(F[s], Vec3{1, 0, 0})), transpose(frame_of(v, {1, 0, 0})));
  };
  // The foot: flat (pitched by kFpitch); when its shin leans far forward over it, the foot
  // points its toes down by the excess (a planted foot lifts its heel, the toes stay on the
  // floor), so the ankle stays near human dorsiflexion. Then the root height and the legs are
  // solved again for the new feet (rising on the toes lifts the body).
  Vec3 root = root_at(target);
  Mat3 foot[2];
  Vec3 tgt[2];
  for (int s = 0; s < 2; ++s) {
    Mat3 Rh;
    double knee;
    solve_leg(s, root, target[s], Rh, knee);
    const Mat3 shin = mul(Rh, rot_x(knee));
    const double dorsi = -log_map(mul(transpose(shin), F[s]))[0];
    const double heel = soft_excess(dorsi, 0.5, 0.05);
    foot[s] = mul(F[s], rot_x(heel));
    tgt[s] = {target[s][0], floor - mul(foot[s], leg(s).toe)[1] + p[kFh + s], target[s][2]};
  }
  root = root_at(tgt);
  out.root = root;
  for (int s = 0; s < 2; ++s) {
    Mat3 Rh;
    double knee;
    solve_leg(s, root, tgt[s], Rh, knee);
    put(out.aa, 1 + s, log_map(mul(transpose(R0), Rh)));
    put(out.aa, 4 + s, {knee, 0, 0});
    // Plantarflexion stops near 55 degrees: past kPlantarMax (softly) the foot follows the shin,
    // its toes rising about the ankle (a kick's raised leg with a level foot would go beyond).
    const Mat3 shin = mul(Rh, rot_x(knee));
    const double plantar = log_map(mul(transpose(shin), foot[s]))[0];
    const double over = soft_excess(plantar, /*kPlantarMax=*/0.95, 0.02);
    put(out.aa, 7 + s, log_map(mul(transpose(shin), mul(foot[s], rot_x(-over)))));
  }

  // Spine: bend, side bend and twist spread over belly, spine and chest; head over neck + head.
  const double w[3] = {0.3, 0.35, 0.35};
  const int spine[3] = {3, 6, 9};
  for (int i = 0; i < 3; ++i)
    put(out.aa, spine[i], {p[kBend] * w[i], p[kTwist] * w[i], -p[kSide] * w[i]});
  put(out.aa, 12, {0.4 * p[kNod], 0.4 * p[kHead], 0});
  put(out.aa, 15, {0.6 * p[kNod], 0.6 * p[kHead], 0});

  // Arms: the collar lifts when the arm goes above level; the upper arm is swung from its rest
  // direction to the target direction (chest frame), then twisted; the elbow is a hinge.
  for (int s = 0; s < 2; ++s) {
    const double sg = s == 0 ? 1.0 : -1.0;
    const double el = p[kEl + s], az = p[kAz + s];
    const double lift = 0.3 * smoothstep((el - 1.3) / 1.4);
    const Mat3 C = rot_z(sg * lift);
    put(out.aa, 13 + s, {0, 0, sg * lift});
    const Vec3 d_chest = {sg * std::sin(el) * std::cos(az), -std::cos(el),
                          std::sin(el) * std::sin(az)};
    const Vec3 d = mul(transpose(C), d_chest);
    const Vec3 r = unit(offset(18 + s));
    const Vec3 ax = cross(r, d);
    const double sn = norm(ax);
    Mat3 swing = rot({0, 0, 0});
    if (sn > 1e-12) swing = rot(scale(ax, std::atan2(sn, dot(r, d)) / sn));
    const Mat3 sh = mul(rot(scale(unit(d), sg * p[kArmTwist + s])), swing);
    put(out.aa, 16 + s, log_map(sh));
    put(out.aa, 18 + s, {0, -sg * p[kElbow + s], 0});
  }
  return out;
}

}  // namespace m2c::data::rig
