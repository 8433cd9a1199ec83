// BVH writer for SMPL motions.
#include "m2c/motion/bvh.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "m2c/base/error.h"
#include "m2c/io/file.h"
#include "m2c/motion/skeleton.h"

namespace m2c::motion {

void matrix_to_euler_zxy(const double R[9], double* z, double* x, double* y) {
  // R = Rz Rx Ry: R[2][1] = sin x, R[2][0] = -cos x sin y, R[2][2] = cos x cos y,
  // R[0][1] = -sin z cos x, R[1][1] = cos z cos x.
  const double sx = std::clamp(R[7], -1.0, 1.0);
  *x = std::asin(sx);
  if (std::fabs(sx) < 1.0 - 1e-12) {
    *y = std::atan2(-R[6], R[8]);
    *z = std::atan2(-R[1], R[4]);
  } else {  // gimbal lock: put everything in z
    *y = 0.0;
    *z = std::atan2(R[3], R[0]);
  }
}

namespace {

void write_joint(std::ostringstream& os, int j, int depth, const BvhConfig& cfg) {
  const std::string ind(static_cast<size_t>(depth) * 2, ' ');
  const auto& o = kRestOffsets[j];
  char buf[128];
  if (j == 0) {
    os << "ROOT " << kJointNames[j] << "\n" << ind << "{\n";
    os << ind << "  OFFSET 0.000000 0.000000 0.000000\n";
    os << ind << "  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n";
  } else {
    os << ind << "JOINT " << kJointNames[j] << "\n" << ind << "{\n";
    std::snprintf(buf, sizeof(buf), "%s  OFFSET %.6f %.6f %.6f\n", ind.c_str(), o[0] * cfg.scale,
                  o[1] * cfg.scale, o[2] * cfg.scale);
    os << buf << ind << "  CHANNELS 3 Zrotation Xrotation Yrotation\n";
  }
  bool leaf = true;
  for (int c = 0; c < kNumJoints; ++c) {
    if (kParents[c] != j) continue;
    leaf = false;
    write_joint(os, c, depth + 1, cfg);
  }
  if (leaf) {  // a short End Site continuing the bone direction
    std::snprintf(buf, sizeof(buf), "%s  End Site\n%s  {\n%s    OFFSET %.6f %.6f %.6f\n%s  }\n",
                  ind.c_str(), ind.c_str(), ind.c_str(), 0.3 * o[0] * cfg.scale,
                  0.3 * o[1] * cfg.scale, 0.3 * o[2] * cfg.scale, ind.c_str());
    os << buf;
  }
  os << ind << "}\n";
}

// Depth-first joint order of the hierarchy as written (the channel order of each frame line).
void dfs_order(int j, std::vector<int>& out) {
  out.push_back(j);
  for (int c = 0; c < kNumJoints; ++c)
    if (kParents[c] == j) dfs_order(c, out);
}

}  // namespace

std::string bvh_text(const std::vector<double>& poses, const std::vector<double>& root, int64_t T,
                     const BvhConfig& cfg) {
  M2C_CHECK(static_cast<int64_t>(poses.size()) == T * 72 && static_cast<int64_t>(root.size()) == T * 3,
            "bvh: poses (", poses.size(), " values) and root (", root.size(),
            " values) must be (T, 72) and (T, 3) with T = ", T);
  std::ostringstream os;
  os << "HIERARCHY\n";
  write_joint(os, 0, 0, cfg);
  char buf[64];
  std::snprintf(buf, sizeof(buf), "MOTION\nFrames: %lld\nFrame Time: %.8f\n",
                static_cast<long long>(T), 1.0 / cfg.fps);
  os << buf;
  std::vector<int> order;
  dfs_order(0, order);
  for (int64_t t = 0; t < T; ++t) {
    for (int c = 0; c < 3; ++c) {
      std::snprintf(buf, sizeof(buf), "%.6f ", root[t * 3 + c] * cfg.scale);
      os << buf;
    }
    for (size_t k = 0; k < order.size(); ++k) {
      const int j = order[k];
      const auto R = axis_angle_to_matrix(poses.data() + t * 72 + j * 3);
      double z, x, y;
      matrix_to_euler_zxy(R.data(), &z, &x, &y);
      const double d = 180.0 / M_PI;
      std::snprintf(buf, sizeof(buf), "%.6f %.6f %.6f%s", z * d, x * d, y * d,
                    k + 1 < order.size() ? " " : "");
      os << buf;
    }
    os << "\n";
  }
  return os.str();
}

void write_bvh(const std::string& path, const std::vector<double>& poses,
               const std::vector<double>& root, int64_t T, const BvhConfig& cfg) {
  io::atomic_write_text(path, bvh_text(poses, root, T, cfg));
}

}  // namespace m2c::motion
