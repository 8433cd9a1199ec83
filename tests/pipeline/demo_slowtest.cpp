// End to end: `run_demo` at a reduced size (2 genres x 2 songs of 8 s, 1-2 epochs per stage)
// writes a report with real numbers for the four rows, the figures and the viewer; a second run
// reuses every stage (no checkpoint rewritten) and gives the same table.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <map>
#include <regex>

#include "common/test_util.h"
#include "m2c/io/config.h"
#include "m2c/io/file.h"
#include "m2c/pipeline/pipeline.h"
#include "m2c/train/run.h"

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
    EXPECT_TRUE(std::regex_search(line, std::regex(R"(\| [0-9]+\.[0-9]+ \| [0-9]+\.[0-9]+ \| [0-9]+\.[0-9]+ \| [0-9]+\.[0-9]+ \| [0-9]\.[0-9]{4} \| [0-9]+ / 32 \|$)")))
        << line;
  }
  for (const char* row : {"| (diagnostic) GT dances encoded + decoded by the pose VQ-VAE |",
                          "| (diagnostic) decoded body on the GT root path |",
                          "| (diagnostic) GT body on the decoded root path |"})
    EXPECT_NE(md.find(row), std::string::npos) << row;
  for (const char* s : {"## Training (did each stage finish?)", "| pose VQ-VAE stage 1 | 1 |", "Reconstruction R²",
                        "Genre accuracy", "| generated genre accuracy ≥ 0.6 |", "targets met"})
    EXPECT_NE(md.find(s), std::string::npos) << s;
  EXPECT_EQ(r.stages.size(), 4u);
  EXPECT_TRUE(std::isfinite(r.recon_r2_up) && r.recon_r2_up <= 1.0);
  EXPECT_TRUE(r.genre_accuracy >= 0.0 && r.genre_accuracy <= 1.0);
  EXPECT_TRUE(r.gt_genre_accuracy >= 0.0 && r.gt_genre_accuracy <= 1.0);
  for (double d : {r.gt_distinct4, r.model_distinct4}) EXPECT_TRUE(d > 0.0 && d <= 1.0) << d;
  EXPECT_NE(md.find("distinct 4-grams of codes"), std::string::npos);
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
  // M2C's code usage on the held-out songs, from its last validation row.
  EXPECT_EQ(r.m2c_codes, 55);
  for (int i = 0; i < 2; ++i) {
    EXPECT_TRUE(r.m2c_val_perplexity[i] >= 1.0 && r.m2c_val_perplexity[i] <= 55.0) << r.m2c_val_perplexity[i];
    EXPECT_TRUE(r.m2c_val_dead[i] >= 0.0 && r.m2c_val_dead[i] < 55.0) << r.m2c_val_dead[i];
    EXPECT_DOUBLE_EQ(metrics["m2c_val_codes"]["perplexity"][i].get<double>(), r.m2c_val_perplexity[i]);
  }
  EXPECT_NE(md.find("M2C's codes on the held-out songs (its last validation): perplexity "), std::string::npos);
  // The decoded root path per move: every move of the test choreographies, shares summing to 1.
  ASSERT_FALSE(r.recon_root_by_move.empty());
  double share = 0;
  for (const auto& m : r.recon_root_by_move) {
    EXPECT_GT(m.segments, 0) << m.move;
    EXPECT_TRUE(std::isfinite(m.error_h) && m.error_h >= 0.0) << m.move;
    share += m.share_h;
    EXPECT_NE(md.find("| " + m.move + " | " + std::to_string(m.segments) + " |"), std::string::npos) << m.move;
  }
  EXPECT_NEAR(share, 1.0, 1e-9);
  EXPECT_NE(md.find("## Where the decoded root path goes wrong"), std::string::npos);
  EXPECT_EQ(metrics["reconstruction_root_by_move"].size(), r.recon_root_by_move.size());

  // Re-running reuses every stage: no checkpoint is rewritten and the table is the same.
  const auto t0 = fs::last_write_time(out + "/runs/smgpt/checkpoint.safetensors");
  const auto t1 = fs::last_write_time(out + "/generated/stage.json");
  const m2c::pipeline::DemoResult r2 = m2c::pipeline::run_demo(out, cfg);
  EXPECT_EQ(fs::last_write_time(out + "/runs/smgpt/checkpoint.safetensors"), t0);
  EXPECT_EQ(fs::last_write_time(out + "/generated/stage.json"), t1);
  EXPECT_DOUBLE_EQ(r2.model.fid_k, r.model.fid_k);
  EXPECT_DOUBLE_EQ(*r2.random.bas, *r.random.bas);
}

// `m2c ablate` after `m2c demo` in the same output dir reuses the demo's corpus, cache, pose
// VQ-VAE (stages 1, 2) and M2C runs (same keys); only the GPT of each variant is trained. A second
// table sharing a variant reuses that GPT run and its result.
TEST(DemoSlow, AblateReusesTheDemosRuns) {
  const std::string d = m2c::testing::scratch_dir("pipeline_demo_ablate");
  fs::remove_all(d);
  fs::create_directories(d + "/configs");
  // The tiny configs with 1 epoch each (the demo's epochs_* = 0: the configs' own).
  const std::string tiny = std::string(M2C_SOURCE_DIR) + "/configs/tiny/";
  for (const char* n : {"pose_vqvae", "pose_vqvae_root", "m2c", "smgpt"}) {
    const m2c::io::Json j = {{"extends", tiny + n + ".json"}, {"train", {{"epochs", 1}}}};
    m2c::io::atomic_write_text(d + "/configs/" + n + ".json", j.dump(2));
  }
  m2c::pipeline::DemoConfig cfg = small_demo();
  cfg.config_dir = d + "/configs";
  cfg.epochs_pose = cfg.epochs_root = cfg.epochs_m2c = cfg.epochs_gpt = 0;
  const std::string out = d + "/out";
  m2c::pipeline::run_demo(out, cfg);
  std::map<std::string, fs::file_time_type> t;
  for (const char* r : {"pose_vqvae", "pose_vqvae_root", "m2c"})
    t[r] = fs::last_write_time(out + "/runs/" + r + "/checkpoint.safetensors");
  const auto t_cache = fs::last_write_time(out + "/cache/manifest.json");

  m2c::io::Json aj = {{"name", "t3"}, {"config_dir", cfg.config_dir}, {"seeds", {0}},
                      {"synth", m2c::io::to_json(cfg.synth)}, {"synth_seed", cfg.synth_seed},
                      {"variants", {{{"name", "all"}, {"m2c", true}, {"new_norm", true}, {"res_sampling", true}}}}};
  const auto rows = m2c::pipeline::run_ablate(m2c::pipeline::ablation_config_from_json(aj, "t3"), "", out);
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_TRUE(rows[0].failures.empty()) << rows[0].failures.front();
  EXPECT_EQ(rows[0].fid_k.n, 1);
  EXPECT_TRUE(std::isfinite(rows[0].fid_k.mean));
  for (const auto& [r, t0] : t)
    EXPECT_EQ(fs::last_write_time(out + "/runs/" + r + "/checkpoint.safetensors"), t0) << r << " was retrained";
  EXPECT_EQ(fs::last_write_time(out + "/cache/manifest.json"), t_cache);
  EXPECT_FALSE(fs::exists(out + "/runs/m2c_norm")) << "the demo's M2C (new norm on) is the same run";
  EXPECT_FALSE(fs::exists(out + "/data")) << "the ablation uses the demo's corpus and cache";
  EXPECT_TRUE(fs::exists(out + "/runs/all_s0/checkpoint.safetensors"));
  const std::string gpt = m2c::io::read_text_file(out + "/runs/all_s0/config.json");
  // recorded relative to the run folder (a runs/ tree can move)
  EXPECT_NE(gpt.find("\"../m2c\""), std::string::npos) << "the GPT reads the demo's M2C run";
  EXPECT_NE(gpt.find("\"../pose_vqvae_root\""), std::string::npos);
  EXPECT_TRUE(fs::exists(out + "/t3.md"));

  // Another table with the same variant under another name: GPT run and result reused.
  const auto t_gpt = fs::last_write_time(out + "/runs/all_s0/checkpoint.safetensors");
  aj["name"] = "t2";
  aj["variants"][0]["name"] = "same";
  const auto rows2 = m2c::pipeline::run_ablate(m2c::pipeline::ablation_config_from_json(aj, "t2"), "", out);
  ASSERT_EQ(rows2.size(), 1u);
  EXPECT_DOUBLE_EQ(rows2[0].fid_k.mean, rows[0].fid_k.mean);
  EXPECT_FALSE(fs::exists(out + "/runs/same_s0"));
  EXPECT_FALSE(fs::exists(out + "/generated/same_s0")) << "the result was found by its key";
  EXPECT_EQ(fs::last_write_time(out + "/runs/all_s0/checkpoint.safetensors"), t_gpt);
  EXPECT_TRUE(fs::exists(out + "/t2.md"));

  // A given pose VQ-VAE run (as an imported Bailando SepVQVAER would be): no stage 1 or 2 is
  // trained in the new output folder, and the GPT uses that run.
  const std::string given = d + "/given";
  m2c::io::Json gj = {{"name", "tg"}, {"config_dir", cfg.config_dir}, {"seeds", {0}},
                      {"pose_vqvae_run", out + "/runs/pose_vqvae_root"},
                      {"variants", {{{"name", "base"}, {"m2c", false}, {"new_norm", false}, {"res_sampling", false}}}}};
  const auto rows3 = m2c::pipeline::run_ablate(m2c::pipeline::ablation_config_from_json(gj, "tg"), out + "/cache", given);
  ASSERT_EQ(rows3.size(), 1u);
  EXPECT_TRUE(rows3[0].failures.empty()) << rows3[0].failures.front();
  EXPECT_EQ(rows3[0].fid_k.n, 1);
  EXPECT_FALSE(fs::exists(given + "/runs/pose_vqvae")) << "stage 1 was trained";
  EXPECT_FALSE(fs::exists(given + "/runs/pose_vqvae_root")) << "stage 2 was trained";
  EXPECT_EQ(m2c::train::load_run_dir_config(given + "/runs/base_s0").gpt_data.pose_vqvae_run,
            out + "/runs/pose_vqvae_root");
  EXPECT_EQ(fs::last_write_time(out + "/runs/pose_vqvae_root/checkpoint.safetensors"), t.at("pose_vqvae_root"));
}

}  // namespace
