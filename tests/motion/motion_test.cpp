// SMPL skeleton + FK (rest pose vs REFERENCE §5, hand-computed poses, an independent scipy
// golden, small-angle stability), Bailando's representation and its decoding, the body halves,
// and the window / padding rules of REFERENCE §1.5-1.6.
#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>

#include "common/test_util.h"
#include "m2c/base/error.h"
#include "m2c/base/rng.h"
#include "m2c/io/file.h"
#include "m2c/io/npy.h"
#include "m2c/motion/representation.h"
#include "m2c/motion/skeleton.h"

namespace m2c::motion {
namespace {

using m2c::testing::all_close;
using m2c::testing::test_data_file;

// The absolute rest joints REFERENCE.md §5 lists (6 decimals).
const double kRestAbs[24][3] = {
    {-0.002174, -0.240789, 0.028584}, {0.056408, -0.323069, 0.010920}, {-0.062483, -0.331302, 0.015041},
    {0.002266, -0.116386, -0.009801}, {0.099859, -0.709539, 0.018957}, {-0.105740, -0.714990, 0.010198},
    {0.006754, 0.021571, 0.017019},   {0.085069, -1.136413, -0.018471}, {-0.086684, -1.135036, -0.024363},
    {0.004490, 0.077603, 0.019874},   {0.126123, -1.196699, 0.103571}, {-0.121524, -1.197142, 0.105960},
    {-0.008901, 0.289239, -0.013594}, {0.076192, 0.191603, 0.000976},  {-0.078464, 0.190076, -0.003833},
    {0.001213, 0.378176, 0.036816},   {0.199113, 0.236808, -0.018070}, {-0.191692, 0.236929, -0.012306},
    {0.454445, 0.221159, -0.041017},  {-0.451820, 0.222559, -0.043574}, {0.720155, 0.233857, -0.048391},
    {-0.720928, 0.229353, -0.049601}, {0.806845, 0.223221, -0.063986}, {-0.809682, 0.220702, -0.059708}};

TEST(Skeleton, RestPoseGivesReferenceRestCoordinates) {
  const std::vector<double> poses(72, 0.0), trans(3, 0.0);
  const auto j = forward_kinematics(poses, trans, 1, 1.0);
  const auto r = rest_joints();
  for (int i = 0; i < 24; ++i)
    for (int c = 0; c < 3; ++c) {
      // The listed values are rounded to 6 decimals: |error| <= 5e-7 + float noise.
      EXPECT_NEAR(j[i * 3 + c], kRestAbs[i][c], 1e-6) << kJointNames[i] << " " << c;
      EXPECT_DOUBLE_EQ(j[i * 3 + c], r[i * 3 + c]);
    }
}

TEST(Skeleton, HandComputedPoses) {
  // Root turned +90 deg about y: R maps (x, y, z) -> (z, y, -x); trans (9.3, 0, 0) / 3.1 = 3.
  std::vector<double> poses(72, 0.0);
  poses[1] = M_PI / 2;
  const std::vector<double> trans = {9.3, 0.0, 0.0};
  auto j = forward_kinematics(poses, trans, 1, 3.1);
  const double root[3] = {kPelvisRest[0] + 3.0, kPelvisRest[1], kPelvisRest[2]};
  for (int c = 0; c < 3; ++c) EXPECT_NEAR(j[c], root[c], 1e-12);
  const auto& o1 = kRestOffsets[1];
  EXPECT_NEAR(j[3 + 0], root[0] + o1[2], 1e-12);
  EXPECT_NEAR(j[3 + 1], root[1] + o1[1], 1e-12);
  EXPECT_NEAR(j[3 + 2], root[2] - o1[0], 1e-12);
  // Left knee (joint 4) bent 90 deg about x: the ankle offset (x, y, z) -> (x, -z, y) around the
  // knee; joints above the knee stay at rest.
  std::fill(poses.begin(), poses.end(), 0.0);
  poses[4 * 3 + 0] = M_PI / 2;
  j = forward_kinematics(poses, {}, 1, 1.0);
  const auto r = rest_joints();
  for (int c = 0; c < 3; ++c) EXPECT_NEAR(j[4 * 3 + c], r[4 * 3 + c], 1e-12);
  const auto& o7 = kRestOffsets[7];
  EXPECT_NEAR(j[7 * 3 + 0], r[4 * 3 + 0] + o7[0], 1e-12);
  EXPECT_NEAR(j[7 * 3 + 1], r[4 * 3 + 1] - o7[2], 1e-12);
  EXPECT_NEAR(j[7 * 3 + 2], r[4 * 3 + 2] + o7[1], 1e-12);
  for (int i : {2, 5, 8, 11, 15, 20})  // other limbs untouched
    for (int c = 0; c < 3; ++c) EXPECT_NEAR(j[i * 3 + c], r[i * 3 + c], 1e-12) << i;
  // A full turn about any axis is the identity.
  std::fill(poses.begin(), poses.end(), 0.0);
  const double n = std::sqrt(3.0);
  for (int k = 0; k < 3; ++k) poses[3 * 3 + k] = 2 * M_PI / n;
  j = forward_kinematics(poses, {}, 1, 1.0);
  for (int i = 0; i < 72; ++i) EXPECT_NEAR(j[i], r[i], 1e-12) << i;
}

TEST(Skeleton, MatchesIndependentScipyGolden) {
  const auto poses = io::read_npy(test_data_file("motion/fk_poses.npy")).to_f64();
  const auto trans = io::read_npy(test_data_file("motion/fk_trans.npy")).to_f64();
  const auto want = io::read_npy(test_data_file("motion/fk_joints.npy")).to_f64();
  const auto meta = nlohmann::json::parse(io::read_text_file(test_data_file("motion/fk_meta.json")));
  const int64_t T = static_cast<int64_t>(poses.size() / 72);
  const auto got = forward_kinematics(poses, trans, T, meta["scaling"].get<double>());
  EXPECT_TRUE(all_close(got, want, 1e-12, 0, "fk vs scipy"));
}

TEST(Skeleton, SmallAngleStability) {
  // Rodrigues near 0 vs the series I + K + K^2/2: continuous through the switch at 1e-6.
  for (double th : {0.0, 1e-14, 1e-9, 9.99e-7, 1.001e-6, 1e-4}) {
    const double aa[3] = {th * 0.6, -th * 0.8, 0.0};
    const auto R = axis_angle_to_matrix(aa);
    const double x = aa[0], y = aa[1], z = aa[2];
    const double K[9] = {0, -z, y, z, 0, -x, -y, x, 0};
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) {
        double k2 = 0;
        for (int m = 0; m < 3; ++m) k2 += K[r * 3 + m] * K[m * 3 + c];
        const double want = (r == c ? 1.0 : 0.0) + K[r * 3 + c] + 0.5 * k2;
        EXPECT_NEAR(R[r * 3 + c], want, 1e-17 + th * th * th) << th;
      }
    // Orthonormal to double precision.
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) {
        double d = 0;
        for (int m = 0; m < 3; ++m) d += R[r * 3 + m] * R[c * 3 + m];
        EXPECT_NEAR(d, r == c ? 1.0 : 0.0, 1e-15);
      }
  }
}

TEST(Skeleton, BadInputIsNamed) {
  std::vector<double> poses(2 * 72, 0.0);
  poses[72 + 5] = std::nan("");
  try {
    forward_kinematics(poses, {}, 2, 1.0);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("non-finite pose at frame 1"), std::string::npos) << e.what();
  }
  EXPECT_THROW(forward_kinematics(std::vector<double>(71), {}, 1, 1.0), Error);
  EXPECT_THROW(forward_kinematics(std::vector<double>(72), {}, 1, 0.0), Error);
}

std::vector<double> random_joints(int64_t T, uint64_t seed) {
  Rng rng(seed);
  std::vector<double> poses(T * 72), trans(T * 3);
  for (auto& p : poses) p = 0.5 * (rng.uniform_double() - 0.5);
  for (int64_t t = 0; t < T; ++t)
    for (int c = 0; c < 3; ++c) trans[t * 3 + c] = 10.0 * std::sin(0.05 * t + c) + 0.3 * t;
  return forward_kinematics(poses, trans, T, 10.0);
}

TEST(Representation, EncodeDecode) {
  const int64_t T = 17;
  const auto j = random_joints(T, 5);
  const auto rel = encode_motion(j, T, RootMode::kAbsolute);
  for (int64_t t = 0; t < T; ++t) {
    for (int c = 0; c < 3; ++c) EXPECT_EQ(rel[t * 72 + c], j[t * 72 + c]);
    for (int i = 1; i < 24; ++i)
      for (int c = 0; c < 3; ++c)
        EXPECT_EQ(rel[t * 72 + i * 3 + c], j[t * 72 + i * 3 + c] - j[t * 72 + c]);
  }
  EXPECT_TRUE(all_close(decode_motion(rel, T, RootMode::kAbsolute), j, 1e-15, 0, "absolute"));
  const auto zero = encode_motion(j, T, RootMode::kZero);
  for (int64_t t = 0; t < T; ++t)
    for (int c = 0; c < 3; ++c) EXPECT_EQ(zero[t * 72 + c], 0.0);
  // Velocity: v[t] = r[t+1] - r[t], v[T-1] = v[T-2]; decoding gives the motion with the first
  // root at the origin.
  const auto vel = encode_motion(j, T, RootMode::kVelocity);
  for (int c = 0; c < 3; ++c) {
    EXPECT_EQ(vel[3 * 72 + c], j[4 * 72 + c] - j[3 * 72 + c]);
    EXPECT_EQ(vel[(T - 1) * 72 + c], vel[(T - 2) * 72 + c]);
  }
  auto shifted = j;
  for (int64_t t = 0; t < T; ++t)
    for (int i = 0; i < 24; ++i)
      for (int c = 0; c < 3; ++c) shifted[t * 72 + i * 3 + c] -= j[c];
  EXPECT_TRUE(all_close(decode_motion(vel, T, RootMode::kVelocity), shifted, 1e-12, 0, "velocity"));
  EXPECT_THROW(root_mode_from_string("vel"), Error);
}

TEST(Representation, HalvesScatterByIndex) {
  const int64_t T = 3;
  std::vector<double> rep(T * 72);
  for (size_t i = 0; i < rep.size(); ++i) rep[i] = static_cast<double>(i);
  const auto down = split_down(rep, T), up = split_up(rep, T);
  ASSERT_EQ(down.size(), size_t(T * 27));
  ASSERT_EQ(up.size(), size_t(T * 45));
  // down[1] joint = lhip (1), down[3] = lknee (4); up[0] = belly (3).
  EXPECT_EQ(down[72 * 0 + 1 * 3 + 0], rep[1 * 3]);
  EXPECT_EQ(down[3 * 3 + 2], rep[4 * 3 + 2]);
  EXPECT_EQ(up[27 * 0 + 0], rep[3 * 3]);
  EXPECT_EQ(up[45 + 14 * 3 + 1], rep[72 + 23 * 3 + 1]);
  EXPECT_EQ(merge_halves(up, down, T), rep);
}

TEST(Windows, VqvaeStrides) {
  WindowConfig c;  // 240 / 40
  EXPECT_EQ(window_starts(239, c), std::vector<int64_t>{});
  EXPECT_EQ(window_starts(240, c), std::vector<int64_t>{0});
  EXPECT_EQ(window_starts(400, c), (std::vector<int64_t>{0, 40, 80, 120, 160}));
  c.stride = 8;
  EXPECT_EQ(window_starts(256, c), (std::vector<int64_t>{0, 8, 16}));
}

TEST(Windows, GptQuirkBoundsStartsByMusicLength) {
  // A 20 s song: 1200 dance frames at 60 fps, 151 music frames at 7.5 fps.
  GptWindowConfig c;
  auto w = gpt_windows(1200, 151, c);
  // Reference: i in range(0, 151, 8) -> 0..144, all full (i/8 + 30 <= 151, i + 240 <= 1200).
  ASSERT_EQ(w.size(), 19u);
  EXPECT_EQ(w.back().dance_start, 144);
  EXPECT_EQ(w.back().music_start, 18);
  c.reference_start_bound = false;
  w = gpt_windows(1200, 151, c);
  // Fixed: starts up to 960 (960 + 240 = 1200; music 120 + 30 = 150 <= 151).
  EXPECT_EQ(w.size(), 121u);
  EXPECT_EQ(w.back().dance_start, 960);
  EXPECT_EQ(w.back().music_start, 120);
}

TEST(Windows, TestPadding) {
  EXPECT_EQ(padded_length(100, 8), 104);
  EXPECT_EQ(padded_length(96, 8), 104);  // already divisible: +8
  EXPECT_EQ(padded_length(97, 8), 104);
  EXPECT_EQ(padded_length(151, 1), 152);  // 7.5 fps music: always +1
  const std::vector<double> x = {1, 2, 3, 4};  // (2, 2)
  EXPECT_EQ(pad_with_last(x, 2, 2, 4), (std::vector<double>{1, 2, 3, 4, 3, 4, 3, 4}));
  EXPECT_THROW(pad_with_last(x, 2, 2, 1), Error);
}

}  // namespace
}  // namespace m2c::motion
