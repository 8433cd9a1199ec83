// The synthetic corpus's move repertoire (internal to src/data): each move is a cycle of key
// poses, one per beat, in the rig's pose controls (synth_rig.h), authored in the frame where the
// cycle starts (root at the origin, facing +z). Travel and turns are part of the move: a cycle
// ends in a frame moved along the body's own axes (forward/back, left/right) or turned, and the
// feet step there, so the legs and the facing show where the root goes.
#pragma once

#include <vector>

#include "synth_rig.h"

namespace m2c::data::moves {

enum class Move {
  kBounce,      // knee bounce with a side-to-side weight shift
  kStepTouch,   // step out to the side and back, alternating sides
  kSideTravel,  // step-together to the side (travels left or right)
  kWalk,        // step-together forward or back (travels)
  kTurn,        // pivot turn, 90 degrees a beat, alternating pivot feet (turns left or right)
  kKick,        // front kick, alternating legs
  kKneeLift,    // high knee lift with arm pumps, alternating
  kSquat,       // deep squat and up, arms forward
  kJump,        // crouch and jump (both feet leave the floor), arms up at the top
  kArmsUp,      // arms overhead, pumping the elbows
  kArmWave,     // arms spread wide, then folded in, with a chest sway
  kPunch,       // forward punches, alternating, with a small lunge
  kLockPoint,   // point up and out, then lock (elbows bent), alternating
  kLean,        // side bend and lean with one arm out, alternating
  kFloorTouch,  // bend down to touch the floor, sweep, come back up
  kToprock,     // cross step in front, alternating, arms open
  kSwivel,      // heel swivels of both feet with a knee bounce
  kJack,        // chest jack: torso pumps forward and back with the knees, on a step-touch
  kRunningMan,  // one knee up while the other foot slides back, every beat
  kSpin,        // spin on one foot, up to half a turn a beat (turns left or right)
  kLunge,       // long step forward into a lunge, alternating legs
};
const char* move_name(Move m);
// Whether the move's direction argument matters (it travels or turns).
bool move_has_direction(Move m);

// How one dancer (or a genre's nominal dancer) moves.
struct Style {
  double amp = 1.0;      // amplitude factor of every move
  double stance = 0.15;  // half the ankle spacing of the home stance (m)
  double lead = 0.0;     // stagger: the right foot this far ahead, the left this far back (m)
  double toe_out = 0.2;  // rad
  double groove = 0.06;  // knee bounce depth (m)
  double arm_el = 0.7;   // arm carriage: elevation, azimuth, elbow (rad)
  double arm_az = 0.35;
  double arm_elbow = 1.15;
  double pitch = 0.06;  // forward tilt of the pelvis
  double step = 1.0;    // travel step length factor
};

struct MoveArgs {
  int beats = 4;        // keys to author (a multiple of the cycle length)
  double amp = 1.0;     // this segment's amplitude factor
  bool mirror = false;  // start on the other side
  int dir = 1;          // +1 / -1: forward/back, left/right, turn left/right
  double lead = 0.0;    // extra stagger of this segment's stance (added to the style's)
  double angle = 0.0;   // the body (pelvis) turned against the feet (rad, left +; not in turns)
};

// The home pose of a style (feet under the hips, arms carried): where every cycle starts.
rig::Pose home_pose(const Style& st);
// Keys (in the segment's frame) for args.beats beats, and the frame where the next segment
// starts, relative to this segment's frame.
void author(Move m, const Style& st, const MoveArgs& args, std::vector<rig::Pose>& keys,
            rig::Frame& end);
// Frame composition: `local` given in frame `f`, expressed in f's parent.
rig::Frame compose(const rig::Frame& f, const rig::Frame& local);

}  // namespace m2c::data::moves
