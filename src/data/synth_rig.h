// The synthetic dancer's rig (internal to src/data): a small set of pose controls (root, trunk,
// feet, arms) mapped to SMPL axis-angles and a root position. Legs are solved by two-bone IK
// from foot targets on (or above) the floor, so squats bend the knees, jumps lift the feet and
// planted feet do not slide; arms are aimed by direction (elevation, azimuth) plus elbow flexion.
// Every map is smooth in the controls, so C1 controls give C1 joint angles.
//
// Frames: y up; the dancer faces +z at yaw 0 and its left is +x (SMPL's). Yaw turns +z towards +x.
#pragma once

#include <array>
#include <cstddef>
#include <functional>

namespace m2c::data::rig {

// Pose controls. Positions are metres, angles radians; index s: 0 = left, 1 = right.
// clang-format off
enum : int {
  kRx, kRz, kYaw,        // root ground position and facing (in the frame the key lives in)
  kDy, kPitch, kRoll,    // root height above its planted-feet height; forward tilt; lean left
  kBend, kSide, kTwist,  // trunk forward bend, side bend to the left, twist to the left (spine)
  kNod, kHead,           // head nod (down +), head turn (left +)
  kFx, kFz = kFx + 2,    // foot (ankle) ground position, per side
  kFh = kFz + 2,         // foot lift: ankle above its flat-foot height
  kFyaw = kFh + 2,       // foot facing (in the key's frame, like kYaw)
  kFpitch = kFyaw + 2,   // toes pointed down (+)
  kEl = kFpitch + 2,     // upper arm elevation from hanging (0 down, pi/2 level, pi up)
  kAz = kEl + 2,         // upper arm azimuth (0 = out to the side, pi/2 = forward, < 0 back)
  kElbow = kAz + 2,      // elbow flexion (0 straight)
  kArmTwist = kElbow + 2,  // upper arm twist about its own axis (elbow plane)
  kCount = kArmTwist + 2,
};
// clang-format on

struct Pose {
  std::array<double, kCount> v{};
  double& operator[](int i) { return v[static_cast<std::size_t>(i)]; }
  double operator[](int i) const { return v[static_cast<std::size_t>(i)]; }
};

// A ground frame: origin (x, z) and facing yaw.
struct Frame {
  double x = 0, z = 0, yaw = 0;
};

// Body-frame ground offset (x left, z forward) of a frame with facing `yaw`, in world axes.
std::array<double, 2> rotate_ground(double x, double z, double yaw);
// The key expressed in world: root and feet positions/facings moved from frame `f`.
Pose to_world(const Pose& p, const Frame& f);
// Left/right mirror (x -> -x): sides swap, lateral quantities change sign.
Pose mirrored(const Pose& p);

// The pose at u in [0, 1] between key a (u = 0) and key b (u = 1), with progress ease(u) (0 -> 0,
// 1 -> 1, zero slope at both ends). Controls move linearly in the progress, except:
//   * feet: a foot stepping floor to floor is lifted on a sin^2 arc; when both feet move in one
//     beat (other than a jump's take-off or landing) they move one after the other, half a beat
//     each (first the one that ends on the floor), so one foot stays on the floor;
//   * when the facing changes, the root and the feet are carried on arcs around the turn's centre
//     (the point the change of facing rotates about: the pivot foot of a pivot turn), plus the
//     linear remainder, so neither cuts through the turn.
// `arc` (if given) receives each foot's arc lift (included in kFh), for solve().
Pose blend(const Pose& a, const Pose& b, double u, const std::function<double(double)>& ease,
           std::array<double, 2>* arc = nullptr);

// Rest-skeleton quantities the rig uses (metres): ankle height of a flat foot above its toes.
double flat_ankle_height(int side);
// The hip-ankle distance at which the standing knee bend is reached.
double standing_leg_length(int side);

struct RigOutput {
  std::array<double, 72> aa{};   // SMPL axis-angles
  std::array<double, 3> root{};  // pelvis position (world, metres)
};
// Poses the rig. `world` is the pose in world frame (to_world), `floor` the floor height, `arc`
// the part of each foot's lift that is a step's arc (from blend); the root height is the highest
// at which both feet are reached with the standing knee bend (a smooth minimum; a stepping foot
// counted on the floor), plus kDy.
RigOutput solve(const Pose& world, double floor, const std::array<double, 2>& arc = {0, 0});

}  // namespace m2c::data::rig
