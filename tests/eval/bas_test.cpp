// Beat Align Score against Bailando's beat_align_score.py on the reference fixture, and the
// Gaussian filter against scipy.ndimage (tests/data/eval goldens).
#include "m2c/eval/bas.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "eval_test_util.h"
#include "m2c/base/error.h"

namespace m2c::eval {
namespace {

using m2c::testing::reference_file;
using m2c::testing::test_data_file;
using testing::expected;

template <class R>
void check_gaussian(const std::string& tag, double rtol) {
  const auto lengths = io::read_npy(test_data_file("eval/gauss_lengths.npy")).to_i64();
  const io::NdArray in = io::read_npy(test_data_file("eval/gauss_" + tag + "_in.npy"));
  const io::NdArray out = io::read_npy(test_data_file("eval/gauss_" + tag + "_out.npy"));
  const auto x = in.to_f64(), y = out.to_f64();
  size_t off = 0, exact = 0, total = 0;
  for (int64_t n : lengths) {
    std::vector<R> xi(x.begin() + off, x.begin() + off + n);
    const std::vector<R> got = gaussian_filter1d(xi, 5.0);
    ASSERT_EQ(static_cast<int64_t>(got.size()), n);
    for (int64_t i = 0; i < n; ++i) {
      const double want = y[off + i];
      EXPECT_LE(std::abs(got[i] - want), rtol * std::abs(want)) << tag << " n=" << n << " i=" << i;
      exact += static_cast<R>(want) == got[i];
      ++total;
    }
    off += n;
  }
  std::printf("gaussian %s: %zu of %zu samples bit-identical to scipy\n", tag.c_str(), exact,
              total);
}

TEST(EvalBas, GaussianFilterMatchesScipy) {
  check_gaussian<float>("f32", 0.0);  // scipy rounds a double result: the same bits
  check_gaussian<double>("f64", 1e-14);
}

TEST(EvalBas, StrictMinimaExcludePlateausAndEnds) {
  const std::vector<float> x = {0, 1, 0.5f, 1, 1, 0.2f, 0.2f, 1, 0.1f};
  EXPECT_EQ(strict_local_minima(x), (std::vector<int64_t>{2}));
  EXPECT_TRUE(strict_local_minima(std::vector<double>{1, 0}).empty());
}

TEST(EvalBas, ScoreByHand) {
  EXPECT_DOUBLE_EQ(beat_align_score({10}, {13, 30}), std::exp(-9.0 / 18.0));
  EXPECT_DOUBLE_EQ(beat_align_score({10, 30}, {10, 30}), 1.0);
  EXPECT_DOUBLE_EQ(beat_align_score({10, 40}, {12}),
                   0.5 * (std::exp(-4.0 / 18) + std::exp(-784.0 / 18)));
  EXPECT_EQ(beat_align_score({10}, {}), 0.0);  // stated: no motion beat scores 0
  EXPECT_THROW(beat_align_score({}, {3}), Error);
}

TEST(EvalBas, MatchesBailandoPerSequence) {
  double sum = 0;
  int n = 0;
  for (const auto& [stem, want] : expected()["bas_per_seq"].items()) {
    const Motion m = load_motion(reference_file("metrics/pred/" + stem + ".npy"));
    const io::NdArray music = load_music(reference_file("metrics/music/" + stem + ".npy"));
    const BasDetail d = motion_bas(m, music, BasConfig{}, stem);
    const auto& det = expected()["bas_detail"][stem];
    EXPECT_EQ(d.n_curve, det["n_curve"].get<int64_t>()) << stem;
    EXPECT_EQ(d.motion_beats, det["motion_beats"].get<std::vector<int64_t>>()) << stem;
    EXPECT_EQ(d.music_beats, det["music_beats"].get<std::vector<int64_t>>()) << stem;
    EXPECT_NEAR(d.score, want.get<double>(), 1e-6) << stem;  // issue 4: 1e-6 absolute
    sum += d.score;
    ++n;
  }
  EXPECT_EQ(n, 20);
  EXPECT_NEAR(sum / n, expected()["bas"].get<double>(), 1e-6);
}

TEST(EvalBas, Float64MotionGivesTheSameBeats) {
  const Motion m32 = load_motion(reference_file("metrics/pred/pred_00_groove.npy"));
  Motion m64{m32.frames, true, {}, std::vector<double>(m32.f32.begin(), m32.f32.end())};
  const io::NdArray music = load_music(reference_file("metrics/music/pred_00_groove.npy"));
  EXPECT_EQ(motion_bas(m64, music, {}, "x").motion_beats,
            motion_bas(m32, music, {}, "x").motion_beats);
}

TEST(EvalBas, MusicErrors) {
  const Motion m = load_motion(reference_file("metrics/pred/pred_00_groove.npy"));
  std::vector<float> silent(600 * 438, 0.0f);
  try {
    motion_bas(m, io::make_f32({600, 438}, silent.data()), {}, "silent.npy");
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("'silent.npy' has no beat"), std::string::npos)
        << e.what();
  }
  std::vector<float> narrow(600 * 20, 1.0f);
  EXPECT_THROW(motion_bas(m, io::make_f32({600, 20}, narrow.data()), {}, "narrow"), Error);
  EXPECT_THROW(motion_bas(m, io::make_f32({600 * 20}, narrow.data()), {}, "flat"), Error);
  silent[3 * 438 + 53] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_THROW(motion_bas(m, io::make_f32({600, 438}, silent.data()), {}, "nan"), Error);
}

TEST(EvalBas, BeatsAfterTheMotionAreIgnored) {
  // Music beats at frames >= T-1 are cut (Bailando truncates the music to the curve length).
  std::vector<float> mus(100 * 54, 0.0f);
  for (int f : {5, 20, 60, 99}) mus[f * 54 + 53] = 1.0f;
  EXPECT_EQ(music_beat_frames(io::make_f32({100, 54}, mus.data()), 53, 60, "m"),
            (std::vector<int64_t>{5, 20}));
}

}  // namespace
}  // namespace m2c::eval
