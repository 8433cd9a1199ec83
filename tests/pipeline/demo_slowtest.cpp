// End to end: `run_demo` at a reduced size (2 genres x 2 songs of 8 s, 1-2 epochs per stage)
// writes a report with real numbers for the four rows, the figures and the viewer; a second run
// reuses every stage (no checkpoint rewritten) and gives the same table.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <regex>

#include "common/test_util.h"
#include "m2c/io/config.h"
#include "m2c/io/file.h"
#include "m2c/pipeline/pipeline.h"

namespace fs = std::filesystem;

namespace {

m2c::pipeline::DemoConfig small_demo() {
  m2c::pipeline::DemoConfig c;
  c.synth.genres = {"BR", "PO"};
  c.synth.songs_per_genre = 2;
  c.synth.seconds = 8;
  c.synth.dancers_per_genre = 2;
  c.synth.choreos_per_song = 2;
  c.epochs_pose = 1;
  c.epochs_root = 1;
  c.epochs_m2c = 1;
  c.epochs_gpt = 2;
  c.viewer_clips = 2;
  return c;
}

void expect_finite(const m2c::pipeline::MetricSet& m, const std::string& what) {
  for (double v : {m.fid_k, m.fid_g, m.div_k, m.div_g}) EXPECT_TRUE(std::isfinite(v)) << what;
  ASSERT_TRUE(m.bas.has_value()) << what;
  EXPECT_GE(*m.bas, 0.0) << what;
  EXPECT_LE(*m.bas, 1.0) << what;
}

TEST(DemoSlow, ReducedDemoWritesReportFiguresViewerAndResumes) {
  const std::string d = m2c::testing::scratch_dir("pipeline_demo");
  fs::remove_all(d + "/out");
  const auto cfg = small_demo();
  const m2c::pipeline::DemoResult r = m2c::pipeline::run_demo(d + "/out", cfg);
  expect_finite(r.model, "model");
  expect_finite(r.gt, "gt");
  expect_finite(r.random, "random");
  expect_finite(r.mismatched, "mismatched");
  EXPECT_GT(r.gt.div_k, 0.0) << "GT test dances differ from each other";
  EXPECT_LT(r.gt.fid_k, r.random.fid_k) << "GT dances must be closer to the GT set than random codes";
  EXPECT_GT(*r.gt.bas, *r.random.bas) << "GT dances are on the beat, random codes are not";

  const std::string out = d + "/out";
  const std::string md = m2c::io::read_text_file(out + "/report.md");
  EXPECT_NE(md.find("SYNTHETIC"), std::string::npos);
  for (const char* row : {"| M2C + SM-GPT (trained, tiny) |", "| GT test dances |", "| random pose codes, decoded |",
                          "| GT dances of other songs + test music |"}) {
    const size_t p = md.find(row);
    ASSERT_NE(p, std::string::npos) << row;
    const std::string line = md.substr(p, md.find('\n', p) - p);
    EXPECT_TRUE(std::regex_search(line, std::regex(R"(\| [0-9]+\.[0-9]+ \| [0-9]+\.[0-9]+ \| [0-9]+\.[0-9]+ \| [0-9]+\.[0-9]+ \| [0-9]\.[0-9]{4} \|$)")))
        << line;
  }
  EXPECT_NE(md.find("FID_k: "), std::string::npos);
  for (const char* f : {"fig3_mfcc_before", "fig3_mfcc_after", "curve_pose_vqvae", "curve_pose_vqvae_root", "curve_m2c",
                        "curve_smgpt"}) {
    const std::string s = m2c::io::read_text_file(out + "/figures/" + f + ".svg");
    EXPECT_NE(s.find("<polyline class=\"series\""), std::string::npos) << f;
    EXPECT_NE(md.find(std::string("figures/") + f + ".svg"), std::string::npos) << f;
  }
  for (const char* f : {"fig5_codes_c1", "fig5_codes_c2"}) {
    const std::string s = m2c::io::read_text_file(out + "/figures/" + f + ".svg");
    EXPECT_NE(s.find("<rect class=\"seg\""), std::string::npos) << f;
    EXPECT_NE(s.find(">BR</text>"), std::string::npos) << f;
  }
  const std::string v = m2c::io::read_text_file(out + "/viewer.html");
  EXPECT_NE(v.find("data:audio/wav;base64,"), std::string::npos);
  EXPECT_NE(v.find("\"gt_frames\":"), std::string::npos);
  const auto metrics = m2c::io::parse_json_text(m2c::io::read_text_file(out + "/eval/metrics.json"), "metrics.json");
  EXPECT_TRUE(metrics["synthetic"].get<bool>());
  EXPECT_DOUBLE_EQ(metrics["model"]["fid_k"].get<double>(), r.model.fid_k);

  // Re-running reuses every stage: no checkpoint is rewritten and the table is the same.
  const auto t0 = fs::last_write_time(out + "/runs/smgpt/checkpoint.safetensors");
  const auto t1 = fs::last_write_time(out + "/generated/stage.json");
  const m2c::pipeline::DemoResult r2 = m2c::pipeline::run_demo(out, cfg);
  EXPECT_EQ(fs::last_write_time(out + "/runs/smgpt/checkpoint.safetensors"), t0);
  EXPECT_EQ(fs::last_write_time(out + "/generated/stage.json"), t1);
  EXPECT_DOUBLE_EQ(r2.model.fid_k, r.model.fid_k);
  EXPECT_DOUBLE_EQ(*r2.random.bas, *r.random.bas);
}

}  // namespace
