// BVH export of SMPL motions (for viewing in Blender & co.): the 24-joint hierarchy with the
// rest offsets of skeleton.h, root channels "Xposition Yposition Zposition Zrotation Xrotation
// Yrotation", joint channels "Zrotation Xrotation Yrotation" (R = Rz * Rx * Ry, degrees), one
// End Site per leaf joint.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace m2c::motion {

struct BvhConfig {
  double scale = 100.0;  // metres -> centimetres
  double fps = 60.0;
  template <class V>
  void fields(V& v) {
    v(scale, "scale", "(0,inf)", "length unit multiplier (100: centimetres)");
    v(fps, "fps", "(0,inf)", "frame rate written as Frame Time = 1/fps");
  }
};

// poses (T, 72) axis-angle, root (T, 3) = joint-0 position in metres (e.g. kPelvisRest + trans /
// scaling). Returns the BVH text.
std::string bvh_text(const std::vector<double>& poses, const std::vector<double>& root, int64_t T,
                     const BvhConfig& cfg = {});
void write_bvh(const std::string& path, const std::vector<double>& poses,
               const std::vector<double>& root, int64_t T, const BvhConfig& cfg = {});

// Z-X-Y Euler angles (radians) of a row-major rotation matrix: R = Rz(z) Rx(x) Ry(y).
void matrix_to_euler_zxy(const double R[9], double* z, double* x, double* y);

}  // namespace m2c::motion
