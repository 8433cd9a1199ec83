// `m2c evaluate` end to end on the reference fixture (tests/data/reference/metrics): the JSON
// keys and values of DESIGN §2, the printed table, the GT cache on a second run, and the
// one-line errors for bad input.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "common/test_util.h"
#include "m2c/io/file.h"
#include "m2c/io/npy.h"

namespace {

namespace fs = std::filesystem;
using m2c::testing::reference_file;
using m2c::testing::run_m2c;
using m2c::testing::scratch_dir;

double rel(double got, double want) { return std::abs(got - want) / std::abs(want); }

TEST(CliEvaluate, ReferenceFixtureJsonTableAndCache) {
  const std::string ref = reference_file("metrics");
  const nlohmann::json want =
      nlohmann::json::parse(m2c::io::read_text_file(ref + "/expected.json"));
  const std::string dir = scratch_dir("cli_eval");
  const std::string out = dir + "/metrics.json";
  const std::vector<std::string> cmd = {"evaluate",  "--pred",  ref + "/pred",  "--gt",
                                        ref + "/gt", "--music", ref + "/music", "--json",
                                        out,         "--cache", dir + "/cache", "--per-seq"};
  auto r = run_m2c(cmd);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("FID_k"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("BAS"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("pred_07_energetic"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("0 cached, 100 computed"), std::string::npos) << r.out;
  nlohmann::json j = nlohmann::json::parse(m2c::io::read_text_file(out));
  for (const char* k : {"fid_k", "fid_g"}) EXPECT_LE(rel(j[k], want[k]), 1e-4) << k;
  for (const char* k : {"div_k", "div_g", "gt_div_k", "gt_div_g"})
    EXPECT_LE(rel(j[k], want[k]), 1e-5) << k;
  EXPECT_NEAR(j["bas"].get<double>(), want["bas"].get<double>(), 1e-6);
  EXPECT_EQ(j["n_pred"], 20);
  EXPECT_EQ(j["n_gt"], 100);
  ASSERT_EQ(j["per_seq"].size(), 20u);
  for (const auto& s : j["per_seq"]) {
    EXPECT_NEAR(s["bas"].get<double>(),
                want["bas_per_seq"][s["stem"].get<std::string>()].get<double>(), 1e-6);
  }
  // Second run: every GT feature comes from the cache, same numbers.
  r = run_m2c(cmd);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("100 cached, 0 computed"), std::string::npos) << r.out;
  const nlohmann::json j2 = nlohmann::json::parse(m2c::io::read_text_file(out));
  EXPECT_EQ(j2["fid_k"], j["fid_k"]);
  EXPECT_EQ(j2["bas"], j["bas"]);
}

TEST(CliEvaluate, ReadsBailandoPklNpyAndOmitsBasWithoutMusic) {
  const std::string dir = scratch_dir("cli_eval_pkl");
  fs::create_directories(dir + "/pred");
  for (int i = 0; i < 3; ++i) {
    const std::string name = "bailando_gen_" + std::to_string(i) + ".pkl.npy";
    fs::copy_file(reference_file("pickles/" + name), dir + "/pred/" + name);
  }
  const std::string out = dir + "/m.json";
  auto r = run_m2c({"evaluate", "--pred", dir + "/pred", "--gt", reference_file("metrics/gt"),
                    "--json", out, "--no-cache"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json j = nlohmann::json::parse(m2c::io::read_text_file(out));
  EXPECT_EQ(j["n_pred"], 3);
  EXPECT_FALSE(j.contains("bas"));
  for (const char* k : {"fid_k", "fid_g", "div_k", "div_g"})
    EXPECT_TRUE(std::isfinite(j[k].get<double>())) << k;
}

void expect_one_line_error(const std::vector<std::string>& args, const std::string& needle) {
  const auto r = run_m2c(args);
  EXPECT_EQ(r.exit_code, 1) << r.out;
  EXPECT_EQ(r.err.rfind("error: ", 0), 0u) << r.err;
  EXPECT_NE(r.err.find(needle), std::string::npos) << r.err;
  const auto nl = r.err.find('\n');
  const std::string rest = nl == std::string::npos ? "" : r.err.substr(nl + 1);
  EXPECT_TRUE(rest.empty() || rest.rfind("HINT: ", 0) == 0) << r.err;
}

TEST(CliEvaluate, BadInputIsAOneLineError) {
  const std::string ref = reference_file("metrics");
  const std::string dir = scratch_dir("cli_eval_bad");
  expect_one_line_error({"evaluate", "--gt", ref + "/gt"}, "missing required option --pred");
  expect_one_line_error({"evaluate", "--pred", dir + "/nope", "--gt", ref + "/gt"},
                        "does not exist");
  // Music folder without the pred's stems.
  fs::create_directories(dir + "/music");
  expect_one_line_error({"evaluate", "--pred", ref + "/pred", "--gt", ref + "/gt", "--music",
                         dir + "/music", "--no-cache"},
                        "has no music feature");
  // A pred with infinite joints.
  fs::create_directories(dir + "/pred");
  std::vector<float> v(30 * 72, 0.5f);
  m2c::io::write_npy_f32(dir + "/pred/a.npy", {30, 72}, v.data());
  v[100] = INFINITY;
  m2c::io::write_npy_f32(dir + "/pred/b.npy", {30, 72}, v.data());
  expect_one_line_error({"evaluate", "--pred", dir + "/pred", "--gt", ref + "/gt", "--no-cache"},
                        "b.npy': non-finite joint value inf");
  expect_one_line_error(
      {"evaluate", "--pred", ref + "/pred", "--gt", ref + "/gt", "--set", "crop_frames=-1"},
      "crop_frames");
  expect_one_line_error(
      {"evaluate", "--pred", ref + "/pred", "--gt", ref + "/gt", "--set", "no_such_key=1"},
      "no_such_key");
}

}  // namespace
