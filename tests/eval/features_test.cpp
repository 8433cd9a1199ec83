// Kinetic and manual features against Bailando's own outputs on the reference fixture
// (tests/data/reference/metrics/features), plus the motion reader's validation.
#include "m2c/io/file.h"
#include "m2c/eval/features.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>

#include "eval_test_util.h"
#include "m2c/base/error.h"
#include "m2c/eval/motion.h"
#include "m2c/io/pickle.h"

namespace m2c::eval {
namespace {

using m2c::testing::reference_file;
using m2c::testing::test_data_file;
using testing::expected;
using testing::load_f32;
using testing::stems;
using testing::worst_ratio;

// Issue 4: every feature within 1e-5 relative or 1e-6 absolute.
constexpr double kRtol = 1e-5, kAtol = 1e-6;

void check_set(const std::string& key, const std::string& folder, int64_t crop) {
  double worst_k = 0, worst_m = 0;
  int n = 0;
  for (const std::string& stem : stems(key)) {
    const Motion m = load_motion(reference_file("metrics/" + folder + "/" + stem + ".npy"));
    ASSERT_EQ(m.frames, expected()[key][stem].get<int64_t>()) << stem;
    const SeqFeatures f = motion_features(m, crop, stem);
    const auto wk = load_f32(reference_file("metrics/features/" + stem + ".kinetic.npy"));
    const auto wm = load_f32(reference_file("metrics/features/" + stem + ".manual.npy"));
    ASSERT_EQ(wk.size(), 72u);
    ASSERT_EQ(wm.size(), 32u);
    const double rk = worst_ratio(f.kinetic.data(), wk, kRtol, kAtol);
    const double rm = worst_ratio(f.manual.data(), wm, kRtol, kAtol);
    EXPECT_LE(rk, 1.0) << stem << " kinetic";
    EXPECT_LE(rm, 1.0) << stem << " manual";
    worst_k = std::max(worst_k, rk);
    worst_m = std::max(worst_m, rm);
    ++n;
  }
  std::printf("[%s] %d sequences: worst kinetic error %.3g, manual %.3g of the allowance\n",
              key.c_str(), n, worst_k, worst_m);
}

TEST(EvalFeatures, GroundTruthMatchesBailandoFullLength) { check_set("gt_frames", "gt", 0); }

TEST(EvalFeatures, PredMatchesBailandoCroppedTo1200) { check_set("pred_frames", "pred", 1200); }

TEST(EvalFeatures, CropMattersForLongPred) {
  // pred_02_groove has 1500 frames: without the crop the features are not Bailando's.
  const Motion m = load_motion(reference_file("metrics/pred/pred_02_groove.npy"));
  ASSERT_EQ(m.frames, 1500);
  const auto wk = load_f32(reference_file("metrics/features/pred_02_groove.kinetic.npy"));
  EXPECT_GT(worst_ratio(motion_features(m, 0, "x").kinetic.data(), wk, kRtol, kAtol), 10.0);
  EXPECT_LE(worst_ratio(motion_features(m, 1200, "x").kinetic.data(), wk, kRtol, kAtol), 1.0);
}

TEST(EvalFeatures, Float64InputWithinTolerance) {
  // Bailando's code on float64 copies moves the kinetic features by <= 3.4e-7 relative and no
  // manual feature (expected.json cross_check); the float64 path must agree as closely.
  for (const std::string stem : {"gt_003_floor", "gt_010_jump", "gt_049_floor"}) {
    const Motion m32 = load_motion(reference_file("metrics/gt/" + stem + ".npy"));
    Motion m64;
    m64.frames = m32.frames;
    m64.is_f64 = true;
    m64.f64.assign(m32.f32.begin(), m32.f32.end());
    const SeqFeatures f = motion_features(m64, 0, stem);
    const auto wk = load_f32(reference_file("metrics/features/" + stem + ".kinetic.npy"));
    const auto wm = load_f32(reference_file("metrics/features/" + stem + ".manual.npy"));
    EXPECT_LE(worst_ratio(f.kinetic.data(), wk, kRtol, kAtol), 1.0) << stem;
    EXPECT_LE(worst_ratio(f.manual.data(), wm, kRtol, kAtol), 1.0) << stem;
  }
}

TEST(EvalFeatures, RootSubtractionChangesEnergyExpenditure) {
  // The precedence bug makes the third kinetic number depend on absolute position: features of
  // the raw (not root-relative) positions differ from the protocol's.
  const Motion m = load_motion(reference_file("metrics/gt/gt_001_groove.npy"));
  const KineticVec raw = kinetic_features(m.f32.data(), m.frames);
  const KineticVec rel = motion_features(m, 0, "x").kinetic;
  EXPECT_NEAR(raw[0], rel[0], 1e-4 * std::abs(rel[0]));  // velocities: position-free
  EXPECT_GT(std::abs(raw[2] - rel[2]), 1e-2 * std::abs(rel[2]));
}

TEST(EvalFeatures, ShortMotionsMatchGolden) {
  const io::NdArray motion = io::read_npy(test_data_file("eval/kinetic_short_motion.npy"));
  const auto want = load_f32(test_data_file("eval/kinetic_short_features.npy"));
  const auto p = motion.to_f32();
  int64_t off = 0;
  int row = 0;
  for (int64_t T : {3, 4, 5}) {
    const KineticVec k = kinetic_features(p.data() + off * 72, T);
    std::vector<float> w(want.begin() + row * 72, want.begin() + (row + 1) * 72);
    EXPECT_LE(worst_ratio(k.data(), w, kRtol, kAtol), 1.0) << "T=" << T;
    const ManualVec mf = manual_features(p.data() + off * 72, T);
    for (float v : mf) {  // a mean over T-1 frames of 0/1
      EXPECT_NEAR(v * (T - 1), std::round(v * (T - 1)), 1e-5) << "T=" << T;
    }
    off += T;
    ++row;
  }
}

TEST(EvalFeatures, PerFramePredicatesAreTheManualFeatures) {
  // manual_features is the per-bit mean of manual_predicates: the same floats, bit for bit.
  for (const std::string stem : {"gt_003_floor", "gt_010_jump", "gt_024_kick"}) {
    const Motion m = load_motion(reference_file("metrics/gt/" + stem + ".npy"));
    const std::vector<uint32_t> bits = manual_predicates(m.f32.data(), m.frames);
    ASSERT_EQ(static_cast<int64_t>(bits.size()), m.frames - 1);
    const ManualVec mf = manual_features(m.f32.data(), m.frames);
    int fired = 0;
    for (int f = 0; f < kManualDim; ++f) {
      int64_t n = 0;
      for (uint32_t b : bits) n += (b >> f) & 1u;
      EXPECT_EQ(mf[f], static_cast<float>(n) / static_cast<float>(m.frames - 1)) << stem << " " << f;
      fired += n > 0;
    }
    EXPECT_GT(fired, 10) << stem;
  }
}

TEST(EvalFeatures, RestPoseConstants) {
  const ManualConstants c = manual_constants();
  EXPECT_NEAR(c.hl, 0.2568381092, 1e-9);
  EXPECT_NEAR(c.sw, 0.3908483585, 1e-9);
  EXPECT_NEAR(c.hw, 0.1192470659, 1e-9);
}

io::NdArray make_motion(int64_t T, float value = 0.1f) {
  std::vector<float> v(T * 72);
  for (size_t i = 0; i < v.size(); ++i) v[i] = value + 0.001f * (i % 97);
  return io::make_f32({T, 72}, v.data());
}

TEST(EvalMotion, AcceptsBothLayoutsAndDtypes) {
  io::NdArray a = make_motion(10);
  EXPECT_EQ(motion_from_array(a, "a").frames, 10);
  a.shape = {10, 24, 3};
  EXPECT_EQ(motion_from_array(a, "a").frames, 10);
  const auto d = a.to_f64();
  const Motion m = motion_from_array(io::make_f64({10, 24, 3}, d.data()), "d");
  EXPECT_TRUE(m.is_f64);
  EXPECT_EQ(m.f64.size(), 720u);
}

void expect_error(const io::NdArray& a, const std::string& needle) {
  try {
    motion_from_array(a, "bad.npy");
    ADD_FAILURE() << "no error, expected '" << needle << "'";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("bad.npy"), std::string::npos) << e.what();
  }
}

TEST(EvalMotion, RejectsBadInput) {
  io::NdArray a = make_motion(10);
  reinterpret_cast<float*>(a.bytes.data())[5 * 72 + 3 * 3 + 1] =
      std::numeric_limits<float>::quiet_NaN();
  expect_error(a, "non-finite joint value nan at frame 5, joint 3, axis 1");
  a = make_motion(10);
  reinterpret_cast<float*>(a.bytes.data())[7] = std::numeric_limits<float>::infinity();
  expect_error(a, "non-finite joint value inf at frame 0, joint 2, axis 1");
  expect_error(make_motion(2), "2 frames, the features need at least 3");
  expect_error(make_motion(0), "0 frames");
  io::NdArray s = make_motion(10);
  s.shape = {10, 8, 9};
  expect_error(s, "shape (10, 8, 9), expected (T, 72) or (T, 24, 3)");
  s.shape = {720};
  expect_error(s, "shape (720,)");
  std::vector<int32_t> iv(720, 1);
  io::NdArray ia;
  ia.dtype = io::DType::kI32;
  ia.shape = {10, 72};
  ia.bytes.assign(reinterpret_cast<uint8_t*>(iv.data()),
                  reinterpret_cast<uint8_t*>(iv.data()) + 2880);
  expect_error(ia, "dtype int32, expected float32 or float64");
}

TEST(EvalMotion, ReadsBailandoPklNpy) {
  for (int i = 0; i < 3; ++i) {
    const std::string path = reference_file(str_cat("pickles/bailando_gen_", i, ".pkl.npy"));
    const auto bytes = io::read_file(path);
    EXPECT_TRUE(npy_is_object(bytes));
    const Motion m = parse_motion(bytes, path);
    const io::NdArray want = io::read_npy(
        reference_file(str_cat("pickles/expected/bailando_gen_", i, ".pred_position.npy")));
    ASSERT_EQ(m.frames, want.shape[0]);
    EXPECT_EQ(m.f32, want.to_f32());
    EXPECT_EQ(motion_stem(path), str_cat("bailando_gen_", i));
  }
  EXPECT_FALSE(npy_is_object(io::read_file(reference_file("metrics/gt/gt_001_groove.npy"))));
  EXPECT_EQ(motion_stem("/a/b/seq.npy"), "seq");
}

// An .npy v1.0 of dtype object whose payload is `pickle`, as np.save writes.
std::vector<uint8_t> object_npy(const std::vector<uint8_t>& pickle) {
  std::string header = "{'descr': '|O', 'fortran_order': False, 'shape': (), }";
  while ((10 + header.size() + 1) % 64 != 0) header += ' ';
  header += '\n';
  std::string prefix = "\x93NUMPY";
  prefix += '\x01';
  prefix += '\x00';
  prefix += static_cast<char>(header.size() & 0xff);
  prefix += static_cast<char>(header.size() >> 8);
  prefix += header;
  std::vector<uint8_t> out(prefix.size() + pickle.size());
  std::memcpy(out.data(), prefix.data(), prefix.size());
  std::memcpy(out.data() + prefix.size(), pickle.data(), pickle.size());
  return out;
}

TEST(EvalMotion, RejectsObjectNpyWithoutPredPosition) {
  io::PyDict d;
  d.set(std::string("smpl_poses"), io::PyValue(make_motion(5)));
  const auto no_key = object_npy(io::dump_pickle(io::PyValue(d)));
  ASSERT_TRUE(npy_is_object(no_key));
  try {
    parse_motion(no_key, "x.pkl.npy");
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("no key 'pred_position'"), std::string::npos) << e.what();
  }
  const auto not_dict = object_npy(io::dump_pickle(io::PyValue(io::PyList{io::PyValue(1)})));
  EXPECT_THROW(parse_motion(not_dict, "y.pkl.npy"), Error);
  io::PyDict bad;
  bad.set(std::string("pred_position"), io::PyValue(make_motion(2)));
  EXPECT_THROW(parse_motion(object_npy(io::dump_pickle(io::PyValue(bad))), "z.pkl.npy"), Error);
}

}  // namespace
}  // namespace m2c::eval
