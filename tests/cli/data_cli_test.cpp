// `m2c synth` and `m2c prepare` through the executable: a small corpus, its cache, the
// per-sequence report, --strict, and one-line errors for bad input.
#include <gtest/gtest.h>

#include <filesystem>

#include "common/test_util.h"
#include "m2c/io/file.h"

using m2c::testing::run_m2c;
using m2c::testing::scratch_dir;

namespace {

const std::vector<std::string> kSmall = {"--set", "genres=[\"PO\",\"LO\"]", "--set", "songs_per_genre=2",
                                         "--set", "seconds=6", "--set", "dancers_per_genre=2",
                                         "--set", "choreos_per_song=2"};

TEST(DataCli, SynthThenPrepare) {
  const std::string d = scratch_dir("cli_synth");
  std::vector<std::string> a = {"synth", "--out", d + "/corpus", "--seed", "3"};
  a.insert(a.end(), kSmall.begin(), kSmall.end());
  auto r = run_m2c(a);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("16 sequences"), std::string::npos) << r.out;
  EXPECT_TRUE(m2c::io::file_exists(d + "/corpus/motions/gPO_sBM_cAll_d10_mPO0_ch01.pkl"));
  EXPECT_TRUE(m2c::io::file_exists(d + "/corpus/all_musics/mLO1.wav"));

  // Joints only (music=false) keeps this test fast; music features are covered in tests/data.
  std::filesystem::remove(d + "/corpus/motions/gLO_sBM_cAll_d13_mLO0_ch01.pkl");
  r = run_m2c({"prepare", "--aistpp", d + "/corpus", "--out", d + "/cache", "--set", "music=false"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("skipped gLO_sBM_cAll_d13_mLO0_ch01: listed in crossmodal_train.txt"),
            std::string::npos) << r.err;
  EXPECT_NE(r.out.find("15 sequences"), std::string::npos) << r.out;
  EXPECT_TRUE(m2c::io::file_exists(d + "/cache/manifest.json"));
  EXPECT_TRUE(m2c::io::file_exists(d + "/cache/motions/gPO_sBM_cAll_d10_mPO0_ch01.joints.npy"));
  r = run_m2c({"prepare", "--aistpp", d + "/corpus", "--out", d + "/cache", "--set", "music=false", "--strict"});
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.out.find("15 reused"), std::string::npos) << r.out;
  std::filesystem::remove_all(d);
}

TEST(DataCli, BadInputIsAOneLineError) {
  const std::string d = scratch_dir("cli_prep_bad");
  auto r = run_m2c({"prepare", "--out", d + "/c"});
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_EQ(r.err.rfind("error: give exactly one of --aistpp", 0), 0u) << r.err;
  r = run_m2c({"prepare", "--aistpp", d + "/none", "--out", d + "/c"});
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_EQ(r.err.rfind("error: missing split file '", 0), 0u) << r.err;
  r = run_m2c({"synth", "--out", d + "/s", "--set", "genres=[\"XX\"]"});
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("XX"), std::string::npos) << r.err;
  r = run_m2c({"synth", "--out", d + "/s", "--set", "secondz=3"});
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("secondz"), std::string::npos) << r.err;
  r = run_m2c({"synth", "--out", d + "/s", "--seed", "-4"});
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.err.find("--seed"), std::string::npos) << r.err;
}

}  // namespace
