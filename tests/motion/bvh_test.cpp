// BVH export: a small BVH reader (hierarchy from the text, Z-X-Y Euler channels) recomputes the
// joints of the written file, which must equal forward_kinematics of the same poses.
#include <gtest/gtest.h>

#include <cmath>
#include <sstream>

#include "common/test_util.h"
#include "m2c/base/rng.h"
#include "m2c/motion/bvh.h"
#include "m2c/motion/skeleton.h"

namespace m2c::motion {
namespace {

void mat_mul(const double* a, const double* b, double* o) {
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c)
      o[r * 3 + c] = a[r * 3] * b[c] + a[r * 3 + 1] * b[3 + c] + a[r * 3 + 2] * b[6 + c];
}

void euler_zxy(double z, double x, double y, double* R) {
  const double Rz[9] = {std::cos(z), -std::sin(z), 0, std::sin(z), std::cos(z), 0, 0, 0, 1};
  const double Rx[9] = {1, 0, 0, 0, std::cos(x), -std::sin(x), 0, std::sin(x), std::cos(x)};
  const double Ry[9] = {std::cos(y), 0, std::sin(y), 0, 1, 0, -std::sin(y), 0, std::cos(y)};
  double t[9];
  mat_mul(Rz, Rx, t);
  mat_mul(t, Ry, R);
}

TEST(Bvh, ReaderRecomputesForwardKinematics) {
  const int64_t T = 6;
  Rng rng(3);
  std::vector<double> poses(T * 72), root(T * 3);
  for (auto& p : poses) p = 1.4 * (rng.uniform_double() - 0.5);
  for (auto& r : root) r = rng.uniform_double();
  poses[72 + 9 * 3 + 0] = M_PI / 2;  // a joint exactly at the Z-X-Y gimbal point
  const std::string text = bvh_text(poses, root, T, {});
  // Parse the hierarchy: names in order, parent by brace nesting, offsets; End Sites skipped.
  std::istringstream is(text);
  std::string tok;
  std::vector<int> parent;
  std::vector<std::array<double, 3>> offset;
  std::vector<int> stack;
  bool end_site = false;
  int pending = -1;
  while (is >> tok && tok != "MOTION") {
    if (tok == "ROOT" || tok == "JOINT") {
      is >> tok;
      parent.push_back(stack.empty() ? -1 : stack.back());
      offset.push_back({0, 0, 0});
      pending = static_cast<int>(parent.size()) - 1;
    } else if (tok == "End") {
      is >> tok;
      end_site = true;
    } else if (tok == "{") {
      stack.push_back(end_site ? -2 : pending);
    } else if (tok == "}") {
      if (stack.back() == -2) end_site = false;
      stack.pop_back();
    } else if (tok == "OFFSET") {
      double a, b, c;
      is >> a >> b >> c;
      if (!end_site) offset[static_cast<size_t>(pending)] = {a / 100, b / 100, c / 100};
    }
  }
  ASSERT_EQ(parent.size(), 24u);
  int64_t frames;
  double ft;
  is >> tok >> frames >> tok >> tok >> ft;
  ASSERT_EQ(frames, T);
  EXPECT_NEAR(ft, 1.0 / 60, 1e-8);
  // Joint order in the file is the DFS order; map it back to SMPL indices by rest offsets.
  std::vector<int> smpl_of(24, -1);
  for (size_t k = 0; k < 24; ++k)
    for (int j = 0; j < 24; ++j)
      if (std::fabs(offset[k][0] - kRestOffsets[j][0]) < 1e-8 && std::fabs(offset[k][1] - kRestOffsets[j][1]) < 1e-8 &&
          std::fabs(offset[k][2] - kRestOffsets[j][2]) < 1e-8)
        smpl_of[k] = j;
  const auto want = forward_kinematics(poses, {}, T, 1.0);
  const auto rest = rest_joints();
  double max_err = 0;
  for (int64_t t = 0; t < T; ++t) {
    double pos[24][3], rot[24][9];
    double rp[3];
    is >> rp[0] >> rp[1] >> rp[2];
    for (size_t k = 0; k < 24; ++k) {
      double z, x, y;
      is >> z >> x >> y;
      double R[9];
      euler_zxy(z * M_PI / 180, x * M_PI / 180, y * M_PI / 180, R);
      const int p = parent[k];
      if (p < 0) {
        std::copy(R, R + 9, rot[k]);
        for (int c = 0; c < 3; ++c) pos[k][c] = rp[c] / 100;
      } else {
        mat_mul(rot[p], R, rot[k]);
        for (int c = 0; c < 3; ++c)
          pos[k][c] = pos[p][c] + rot[p][c * 3] * offset[k][0] + rot[p][c * 3 + 1] * offset[k][1] +
                      rot[p][c * 3 + 2] * offset[k][2];
      }
    }
    for (size_t k = 0; k < 24; ++k) {
      const int j = smpl_of[k];
      ASSERT_GE(j, 0);
      for (int c = 0; c < 3; ++c) {
        // want has the pelvis rest at joint 0; the BVH root is at `root`.
        const double w = want[(t * 24 + j) * 3 + c] - rest[c] + root[t * 3 + c];
        max_err = std::max(max_err, std::fabs(pos[k][c] - w));
      }
    }
  }
  std::printf("[bvh] max joint error after text round trip: %.2e m\n", max_err);
  EXPECT_LT(max_err, 2e-6);  // 6 decimals of degrees and centimetres
}

TEST(Bvh, EulerDecompositionInvertsComposition) {
  for (double x : {-1.2, -0.3, 0.0, 0.7, 1.5})
    for (double z : {-2.0, 0.4})
      for (double y : {-0.9, 2.5}) {
        double R[9], z2, x2, y2, R2[9];
        euler_zxy(z, x, y, R);
        matrix_to_euler_zxy(R, &z2, &x2, &y2);
        euler_zxy(z2, x2, y2, R2);
        for (int k = 0; k < 9; ++k) EXPECT_NEAR(R2[k], R[k], 1e-12);
      }
}

}  // namespace
}  // namespace m2c::motion
