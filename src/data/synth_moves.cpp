// The synthetic corpus's move repertoire (see synth_moves.h). Every key is the home pose plus
// the move's deviation; amplitudes scale the deviations, travel scales with the style's step.
#include "synth_moves.h"

#include <algorithm>
#include <cmath>

#include "m2c/base/error.h"
#include "m2c/motion/skeleton.h"

namespace m2c::data::moves {

using rig::Frame;
using rig::Pose;
using namespace rig;  // the control indices kRx, kEl, ...

namespace {

constexpr int L = 0, R = 1;
double sgn(int s) { return s == L ? 1.0 : -1.0; }

void arm(Pose& p, int s, double el, double az, double elbow, double twist = 0.0) {
  p[kEl + s] = el;
  p[kAz + s] = az;
  p[kElbow + s] = elbow;
  p[kArmTwist + s] = twist;
}

// Foot s at x (absolute) and dz ahead of its home position, lifted and pitched.
void foot(Pose& p, const Pose& home, int s, double x, double dz, double lift = 0.0,
          double pitch = 0.0) {
  p[kFx + s] = x;
  p[kFz + s] = home[kFz + s] + dz;
  p[kFh + s] = lift;
  p[kFpitch + s] = pitch;
}

struct Cycle {
  std::vector<Pose> keys;  // one per beat, in the cycle's frame
  Frame end;               // where the next cycle starts
  bool alternate = false;  // every other cycle mirrored (left, then right)
};

// Shifts the root over the feet by (dx, dz) and bounces it by dy (the knees take it).
void shift(Pose& p, double dx, double dz, double dy) {
  p[kRx] += dx;
  p[kRz] += dz;
  p[kDy] += dy;
}

// Foot s steps `out` metres further out to its side (home stance + out).
void step_out(Pose& p, const Style& st, int s, double out) {
  p[kFx + s] = sgn(s) * (st.stance + out);
}

// Foot s pivots on its toes by `dyaw` from its home facing: the ankle swings around the toes.
void toe_pivot(Pose& p, const Style& st, int s, double dyaw) {
  const auto& o = motion::kRestOffsets[static_cast<size_t>(10 + s)];
  const double y0 = sgn(s) * st.toe_out, y1 = y0 + dyaw;
  const auto t0 = rotate_ground(o[0], o[2], y0), t1 = rotate_ground(o[0], o[2], y1);
  p[kFx + s] = sgn(s) * st.stance + t0[0] - t1[0];
  p[kFz + s] = -sgn(s) * st.lead + t0[1] - t1[1];
  p[kFyaw + s] = y1;
}

// Facing `yaw`, standing on foot s (kept at (x, z)): the root and the other foot are placed
// around it as in the home stance, turned to `yaw`.
void pivot(Pose& p, const Style& st, int s, double x, double z, double yaw) {
  const int o = 1 - s;
  const Pose H = home_pose(st);
  const auto hs = rotate_ground(H[kFx + s], H[kFz + s], yaw);
  const auto ho = rotate_ground(H[kFx + o], H[kFz + o], yaw);
  p[kRx] = x - hs[0];
  p[kRz] = z - hs[1];
  p[kFx + s] = x;
  p[kFz + s] = z;
  p[kFx + o] = p[kRx] + ho[0];
  p[kFz + o] = p[kRz] + ho[1];
  p[kFyaw + s] = yaw + H[kFyaw + s];
  p[kFyaw + o] = yaw + H[kFyaw + o];
  p[kYaw] = yaw;
}

// Authors one cycle of move m for direction `dir` (+1: forward / left / turn left first; the
// caller mirrors lateral moves for -1). `a` scales the in-place positional deviations.
Cycle cycle_of(Move m, const Style& st, double a, int dir) {
  const Pose H = home_pose(st);
  const double w = st.stance, g = st.groove;
  Cycle c;
  Pose k0 = H, k1 = H, k2 = H, k3 = H;
  switch (m) {
    case Move::kBounce: {  // small step-touch with a deep bounce, arms pumping low
      step_out(k0, st, R, 0.14 * a);
      shift(k0, -0.13 * a, 0, -1.15 * g);
      k0[kRoll] = -0.04;
      k0[kNod] = 0.15;
      for (int s : {L, R}) k0[kElbow + s] += 0.35;
      shift(k1, 0.05 * a, 0, -0.2 * g);
      k1[kNod] = -0.05;
      c.keys = {k0, k1};
      c.alternate = true;
      break;
    }
    case Move::kStepTouch: {  // wide step out and back, arms swinging across
      step_out(k0, st, R, 0.24 * a);
      shift(k0, -0.16 * a, 0, -g);
      k0[kRoll] = -0.04;
      k0[kTwist] = -0.12;
      arm(k0, R, 1.25, 0.1, 0.45);
      arm(k0, L, 0.9, 1.3, 1.6);
      shift(k1, 0.04 * a, 0, -0.2 * g);
      c.keys = {k0, k1};
      c.alternate = true;
      break;
    }
    case Move::kSideTravel: {  // two step-togethers to the left, two back to the right
      const double s = 0.32 * st.step;
      step_out(k0, st, L, s);
      shift(k0, s / 2, 0, -g);
      k0[kTwist] = 0.12;
      arm(k0, L, 1.2, 0.0, 0.4);
      arm(k0, R, 0.8, 0.9, 1.4);
      step_out(k1, st, L, s);
      k1[kFx + R] = -w + s;
      shift(k1, s, 0, -0.2 * g);
      k2 = k1;
      k2[kFx + R] = -w;
      shift(k2, -s / 2, 0, -0.8 * g);
      k2[kTwist] = -0.12;
      arm(k2, R, 1.2, 0.0, 0.4);
      arm(k2, L, 0.8, 0.9, 1.4);
      shift(k3, 0, 0, -0.2 * g);
      c.keys = {k0, k1, k2, k3};
      break;
    }
    case Move::kWalk: {  // step-together forward (dir +1) or back, then the other way
      const double s = 0.3 * st.step * dir;
      k0[kFz + L] += s;
      shift(k0, 0, s / 2, -0.6 * g);
      arm(k0, R, 0.95, 1.35, 1.3);
      arm(k0, L, 0.6, -0.7, 0.9);
      k1[kFz + L] += s;
      k1[kFz + R] += s;
      shift(k1, 0, s, -0.1 * g);
      k2 = k1;
      k2[kFz + R] = H[kFz + R];
      shift(k2, 0, -s / 2, -0.5 * g);
      arm(k2, L, 0.95, 1.35, 1.3);
      arm(k2, R, 0.6, -0.7, 0.9);
      shift(k3, 0, 0, -0.1 * g);
      c.keys = {k0, k1, k2, k3};
      break;
    }
    case Move::kTurn: {  // to the left: pivot on the left foot, then on the right
      pivot(k0, st, L, H[kFx + L], H[kFz + L], M_PI / 2);
      k0[kDy] = -0.8 * g;
      for (int s : {L, R}) arm(k0, s, 1.3, 0.2, 0.6);
      pivot(k1, st, R, k0[kFx + R], k0[kFz + R], M_PI);
      k1[kDy] = -0.2 * g;
      for (int s : {L, R}) arm(k1, s, 1.2, 0.3, 0.6);
      c.keys = {k0, k1};
      c.end = {k1[kRx], k1[kRz], M_PI};
      break;
    }
    case Move::kSpin: {  // on the left foot: a quarter turn in, two half turns, a quarter out
      const double yaws[4] = {M_PI / 2, 1.5 * M_PI, 2.5 * M_PI, 3 * M_PI};
      Pose* ks[4] = {&k0, &k1, &k2, &k3};
      for (int j = 0; j < 4; ++j) {
        Pose& k = *ks[j];
        pivot(k, st, L, H[kFx + L], H[kFz + L], yaws[j]);
        k[kDy] = j % 2 == 0 ? -0.9 * g : -0.3 * g;
        for (int s : {L, R}) {
          if (j < 3) {
            arm(k, s, 0.7, 1.2, 2.0);  // arms pulled in while spinning fast
          } else {
            arm(k, s, 1.2, 0.5, 0.9);
          }
        }
      }
      c.keys = {k0, k1, k2, k3};
      c.end = {k3[kRx], k3[kRz], 3 * M_PI};
      break;
    }
    case Move::kLunge: {  // long step forward into a lunge, the opposite arm reaching forward
      foot(k0, H, R, -w, 0.46 * a);
      k0[kFpitch + L] = 0.3;  // back heel up
      shift(k0, 0, 0.21 * a, -0.1);
      k0[kYaw] = -0.25;  // hips open towards the back leg
      k0[kBend] = 0.15;
      k0[kTwist] = 0.2;
      arm(k0, L, 1.5, 1.4, 0.15);
      arm(k0, R, 0.7, -0.5, 1.0);
      shift(k1, 0, 0, -0.3 * g);
      c.keys = {k0, k1};
      c.alternate = true;
      break;
    }
    case Move::kKick: {  // front kick, the body leaning back over the standing leg
      foot(k0, H, L, 0.7 * w, 0.42 * a, 0.3, -0.2);
      k0[kPitch] = st.pitch - 0.15;
      shift(k0, -0.08 * a, -0.07 * a, -0.4 * g);
      arm(k0, R, 1.25, 1.4, 0.5);
      arm(k0, L, 0.75, -0.6, 0.6);
      shift(k1, 0.05 * a, 0, -1.2 * g);
      c.keys = {k0, k1};
      c.alternate = true;
      break;
    }
    case Move::kKneeLift: {  // high knee over the standing leg, arms pumping
      foot(k0, H, L, 0.9 * w, 0.1, 0.36, 0.25);
      shift(k0, -0.1 * a, 0, 0);
      k0[kBend] += 0.05;
      arm(k0, R, 1.05, 1.3, 1.7);
      arm(k0, L, 0.55, -0.8, 1.5);
      shift(k1, 0.02 * a, 0, -1.2 * g);
      c.keys = {k0, k1};
      c.alternate = true;
      break;
    }
    case Move::kRunningMan: {  // one knee up while the other foot slides back, every beat
      foot(k0, H, L, w, 0.15 * a, 0.24);
      foot(k0, H, R, -w, -0.26 * a);
      shift(k0, 0, 0.07 * a, -0.3 * g);
      k0[kPitch] = st.pitch - 0.04;
      arm(k0, R, 1.0, 1.2, 1.6);
      arm(k0, L, 0.6, -0.6, 1.4);
      k1 = mirrored(k0);  // the other side, in this dancer's (staggered) stance
      for (int s : {L, R}) k1[kFz + s] += H[kFz + s] - H[kFz + (1 - s)];
      shift(k1, 0, -0.07 * a, -1.2 * g);
      c.keys = {k0, k1};
      break;
    }
    case Move::kSquat: {  // step out into a deep squat, arms forward; up and back; other side
      step_out(k0, st, R, 0.16 * a);
      k0[kRx] = -0.08 * a;
      k0[kDy] = -0.33;
      k0[kPitch] = st.pitch + 0.2;
      k0[kBend] = 0.25;
      k0[kNod] = -0.15;
      for (int s : {L, R}) {
        k0[kFyaw + s] += sgn(s) * 0.2;
        arm(k0, s, 1.4, 1.35, 0.35);
      }
      k1[kDy] = -0.2 * g;
      c.keys = {k0, k1};
      c.alternate = true;
      break;
    }
    case Move::kJump: {  // crouch, then both feet leave the floor; arms up at the top
      k0[kDy] = -0.18;
      k0[kPitch] = st.pitch + 0.18;
      k0[kBend] = 0.2;
      for (int s : {L, R}) arm(k0, s, 0.6, -0.9, 0.35);
      k1[kDy] = -0.06;
      k1[kPitch] = st.pitch - 0.05;
      k1[kBend] = -0.05;
      for (int s : {L, R}) {
        k1[kFh + s] = 0.25;
        k1[kFpitch + s] = 0.3;
        arm(k1, s, 2.6, 0.4, 0.3);
      }
      c.keys = {k0, k1};
      break;
    }
    case Move::kArmsUp: {  // arms overhead pumping, marching in place
      k0[kFh + L] = 0.12;
      k0[kFpitch + L] = 0.2;
      shift(k0, -0.1 * a, 0, -0.5 * g);
      k0[kBend] = -0.08;
      k0[kNod] = -0.2;
      for (int s : {L, R}) arm(k0, s, 2.75, 0.3, 0.3, 0.6);
      shift(k1, 0.02 * a, 0, -1.2 * g);
      k1[kNod] = 0.1;
      for (int s : {L, R}) arm(k1, s, 2.2, 0.5, 1.6, 0.8);
      c.keys = {k0, k1};
      c.alternate = true;
      break;
    }
    case Move::kArmWave: {  // arms spread wide, then folded in, with a step-touch and a sway
      step_out(k0, st, L, 0.18 * a);
      shift(k0, 0.13 * a, 0, -0.5 * g);
      k0[kSide] = 0.15;
      k0[kRoll] = 0.06;
      k0[kTwist] = 0.1;
      for (int s : {L, R}) arm(k0, s, 1.5, 0.0, 0.15);
      shift(k1, -0.03 * a, 0, -1.2 * g);
      k1[kSide] = -0.15;
      k1[kRoll] = -0.06;
      for (int s : {L, R}) arm(k1, s, 0.85, 1.25, 2.05);
      c.keys = {k0, k1};
      c.alternate = true;
      break;
    }
    case Move::kPunch: {  // forward punch with a lunge, alternating
      arm(k0, L, 1.5, 1.45, 0.08);
      arm(k0, R, 0.55, 0.6, 2.2);
      k0[kTwist] = -0.3;
      k0[kFz + L] += 0.24 * a;
      shift(k0, 0, 0.12 * a, -1.2 * g);
      for (int s : {L, R}) arm(k1, s, 0.85, 1.15, 1.95);
      shift(k1, 0, -0.02 * a, -0.2 * g);
      c.keys = {k0, k1};
      c.alternate = true;
      break;
    }
    case Move::kLockPoint: {  // point up and out with a side step, then lock
      arm(k0, L, 2.35, 0.6, 0.05);
      arm(k0, R, 0.6, -0.45, 1.9);
      step_out(k0, st, L, 0.18 * a);
      shift(k0, 0.12 * a, 0, -0.3 * g);
      k0[kSide] = -0.18;
      k0[kRoll] = -0.05;
      k0[kHead] = 0.3;
      for (int s : {L, R}) arm(k1, s, 1.0, 0.95, 2.25);
      shift(k1, -0.02 * a, 0, -1.3 * g);
      k1[kBend] = 0.25;
      k1[kNod] = 0.25;
      c.keys = {k0, k1};
      c.alternate = true;
      break;
    }
    case Move::kLean: {  // side bend and lean onto a step out, one arm out
      step_out(k0, st, L, 0.2 * a);
      shift(k0, 0.14 * a, 0, -0.6 * g);
      k0[kSide] = 0.35;
      k0[kRoll] = 0.1;
      arm(k0, L, 1.9, -0.1, 0.15);
      arm(k0, R, 0.9, 1.4, 1.7);
      shift(k1, -0.02 * a, 0, -1.2 * g);
      c.keys = {k0, k1};
      c.alternate = true;
      break;
    }
    case Move::kFloorTouch: {  // bend down, hands to the floor, sweep, come back up
      a = 1 + 0.3 * (a - 1);   // as deep for every dancer: the hands reach the floor
      k0[kDy] = -0.28;
      k0[kPitch] = st.pitch + 0.5;
      k0[kBend] = 1.2;
      k0[kNod] = 0.3;
      for (int s : {L, R}) arm(k0, s, 1.6, 1.55, 0.1);
      k1[kDy] = -0.3;
      k1[kPitch] = st.pitch + 0.52;
      k1[kBend] = 1.28;
      k1[kNod] = 0.3;
      for (int s : {L, R}) arm(k1, s, 1.7, 1.2, 0.15);
      k2[kDy] = -0.12;
      k2[kPitch] = st.pitch + 0.3;
      k2[kBend] = 0.4;
      for (int s : {L, R}) arm(k2, s, 1.1, 0.8, 0.6);
      for (int s : {L, R}) arm(k3, s, 1.3, 0.1, 0.3);
      c.keys = {k0, k1, k2, k3};
      break;
    }
    case Move::kToprock: {  // cross step in front, arms open, alternating
      foot(k0, H, R, 0.08, H[kFz + L] - H[kFz + R] + 0.34 * a);  // in front of the left foot
      k0[kFyaw + R] = 0.3;
      k0[kTwist] = 0.25;
      shift(k0, 0.03 * a, 0.12 * a, -1.2 * g);
      arm(k0, L, 1.2, 0.2, 0.8);
      arm(k0, R, 1.0, 0.9, 1.2);
      shift(k1, 0, -0.02 * a, -0.2 * g);
      for (int s : {L, R}) arm(k1, s, 0.9, 0.4, 1.0);
      c.keys = {k0, k1};
      c.alternate = true;
      break;
    }
    case Move::kSwivel: {  // both heels swivel on the toes, knees bouncing, hips swaying
      for (int s : {L, R}) {
        toe_pivot(k0, st, s, 0.45 * a);
        toe_pivot(k1, st, s, -0.45 * a);
        k0[kEl + s] += 0.15;
        k0[kElbow + s] += 0.2;
      }
      shift(k0, 0.08 * a, 0, -g);
      k0[kYaw] = 0.12 * a;
      k0[kRoll] = 0.03;
      k0[kTwist] = -0.1;
      shift(k1, -0.08 * a, 0, -0.3 * g);
      k1[kYaw] = -0.12 * a;
      k1[kRoll] = -0.03;
      k1[kTwist] = 0.1;
      c.keys = {k0, k1};
      break;
    }
    case Move::kJack: {  // chest jack on a step-touch
      step_out(k0, st, R, 0.15 * a);
      shift(k0, -0.11 * a, 0, -1.15 * g);
      k0[kBend] = 0.35;
      k0[kNod] = 0.35;
      k0[kPitch] = st.pitch + 0.1;
      for (int s : {L, R}) arm(k0, s, 0.5, 0.7, 1.6);
      shift(k1, 0.02 * a, 0, -0.1 * g);
      k1[kBend] = -0.1;
      k1[kPitch] = st.pitch - 0.05;
      k1[kNod] = -0.1;
      for (int s : {L, R}) arm(k1, s, 0.85, 0.3, 1.1);
      c.keys = {k0, k1};
      c.alternate = true;
      break;
    }
  }
  // Amplitude: body deviations from home scale with a; ground positions and facings do not
  // (in-place positional deviations carry `a` above; travel scales with the style's step, so
  // the cycle's end frame stays exact).
  for (Pose& k : c.keys) {
    for (int i = 0; i < kCount; ++i) {
      const bool ground =
          i == kRx || i == kRz || i == kYaw || (i >= kFx && i < kFh) || (i >= kFyaw && i < kFpitch);
      if (!ground) k[i] = H[i] + a * (k[i] - H[i]);
    }
    for (int s : {L, R}) {
      k[kEl + s] = std::clamp(k[kEl + s], 0.05, 2.9);
      k[kElbow + s] = std::clamp(k[kElbow + s], 0.0, 2.35);
      k[kFh + s] = std::max(0.0, k[kFh + s]);
    }
    k[kDy] = std::clamp(k[kDy], -0.38, 0.0);
    k[kBend] = std::clamp(k[kBend], -0.3, 1.3);
    k[kPitch] = std::clamp(k[kPitch], -0.3, 0.8);
    k[kSide] = std::clamp(k[kSide], -0.45, 0.45);
  }
  return c;
}

Frame mirrored_frame(const Frame& f) { return {-f.x, f.z, -f.yaw}; }

}  // namespace

const char* move_name(Move m) {
  switch (m) {
    case Move::kBounce:
      return "bounce";
    case Move::kStepTouch:
      return "step_touch";
    case Move::kSideTravel:
      return "side_travel";
    case Move::kWalk:
      return "walk";
    case Move::kTurn:
      return "turn";
    case Move::kKick:
      return "kick";
    case Move::kKneeLift:
      return "knee_lift";
    case Move::kSquat:
      return "squat";
    case Move::kJump:
      return "jump";
    case Move::kArmsUp:
      return "arms_up";
    case Move::kArmWave:
      return "arm_wave";
    case Move::kPunch:
      return "punch";
    case Move::kLockPoint:
      return "lock_point";
    case Move::kLean:
      return "lean";
    case Move::kFloorTouch:
      return "floor_touch";
    case Move::kToprock:
      return "toprock";
    case Move::kRunningMan:
      return "running_man";
    case Move::kSpin:
      return "spin";
    case Move::kLunge:
      return "lunge";
    case Move::kSwivel:
      return "swivel";
    case Move::kJack:
      return "jack";
  }
  return "?";
}

bool move_has_direction(Move m) {
  return m == Move::kSideTravel || m == Move::kWalk || m == Move::kTurn || m == Move::kSpin;
}

Pose home_pose(const Style& st) {
  Pose h;
  h[kPitch] = st.pitch;
  h[kBend] = 0.05;
  for (int s : {L, R}) {
    h[kFx + s] = sgn(s) * st.stance;
    h[kFz + s] = -sgn(s) * st.lead;  // the right foot ahead for lead > 0
    h[kFyaw + s] = sgn(s) * st.toe_out;
    arm(h, s, st.arm_el, st.arm_az, st.arm_elbow);
  }
  return h;
}

Frame compose(const Frame& f, const Frame& local) {
  const auto r = rotate_ground(local.x, local.z, f.yaw);
  return {f.x + r[0], f.z + r[1], f.yaw + local.yaw};
}

void author(Move m, const Style& st, const MoveArgs& args, std::vector<Pose>& keys, Frame& end) {
  // A mirrored cycle is authored for the mirror image of the dancer's stagger, so that after
  // mirroring it starts and ends in the dancer's own stance. Lateral directions (side travel,
  // turns) are mirror images of the +1 cycle; walk takes its direction itself.
  const bool turning = m == Move::kTurn || m == Move::kSpin;
  const bool lateral = m == Move::kSideTravel || turning;
  const int dir = lateral ? 1 : args.dir;
  Style own = st;
  own.lead += args.lead;
  Style flipped = own;
  flipped.lead = -own.lead;
  const Cycle plain = cycle_of(m, own, args.amp * st.amp, dir);
  const Cycle mirror_src = cycle_of(m, flipped, args.amp * st.amp, dir);
  const bool base_mirror = args.mirror != (lateral && args.dir < 0);
  const int n = static_cast<int>(plain.keys.size());
  M2C_CHECK(args.beats % n == 0, "synth: move ", move_name(m), " needs a multiple of ", n,
            " beats");
  keys.clear();
  Frame f{};
  for (int cyc = 0; cyc < args.beats / n; ++cyc) {
    const bool mir = base_mirror != (plain.alternate && cyc % 2 == 1);
    const Cycle& c = mir ? mirror_src : plain;
    for (const Pose& k : c.keys) {
      Pose w = mir ? mirrored(k) : k;
      if (!turning) w[kYaw] += args.angle;  // the body turned against the feet
      keys.push_back(to_world(w, f));
    }
    f = compose(f, mir ? mirrored_frame(c.end) : c.end);
  }
  end = f;
}

}  // namespace m2c::data::moves
