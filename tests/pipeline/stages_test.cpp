// Training stages are identified by their key (resolved config + upstream key): a finished run
// with the same key in a sibling folder (an earlier demo or another table in the same output
// dir) is reused where it is, not retrained; another config or upstream key trains anew.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include "common/test_util.h"
#include "m2c/io/file.h"
#include "m2c/io/npy.h"
#include "m2c/io/safetensors.h"
#include "m2c/pipeline/pipeline.h"
#include "m2c/train/loop.h"
#include "m2c/train/run.h"
#include "train/synth_runs.h"

namespace fs = std::filesystem;
namespace p = m2c::pipeline;

namespace {

TEST(Stages, AFinishedRunWithTheSameKeyIsReusedFromASiblingFolder) {
  const std::string d = m2c::testing::scratch_dir("pipeline_stages");
  fs::remove_all(d + "/runs");
  m2c::io::Json j = m2c::testing::micro_config("pose_vqvae", {});
  j["train"]["epochs"] = 1;
  const std::string cfg = d + "/pose.json";
  m2c::io::atomic_write_text(cfg, j.dump(2));

  const p::StageRun a = p::run_train_stage({"first", cfg, d + "/runs/first", {}}, "upstream");
  EXPECT_FALSE(a.reused);
  EXPECT_EQ(a.run_dir, d + "/runs/first");
  const std::string ck = m2c::train::checkpoint_path(a.run_dir);
  ASSERT_TRUE(fs::exists(ck));
  const auto t0 = fs::last_write_time(ck);
  EXPECT_EQ(p::train_stage_key({"x", cfg, "anywhere", {}}, "upstream"), a.key);
  EXPECT_EQ(p::find_finished_run(d + "/runs", a.key), a.run_dir);

  // The same stage under another name: found by its key, nothing trained or created.
  const p::StageRun b = p::run_train_stage({"second", cfg, d + "/runs/second", {}}, "upstream");
  EXPECT_TRUE(b.reused);
  EXPECT_EQ(b.run_dir, a.run_dir);
  EXPECT_EQ(b.key, a.key);
  EXPECT_FALSE(fs::exists(d + "/runs/second"));
  // Its own folder again: reused in place.
  const p::StageRun a2 = p::run_train_stage({"first", cfg, d + "/runs/first", {}}, "upstream");
  EXPECT_TRUE(a2.reused);
  EXPECT_EQ(a2.run_dir, a.run_dir);

  // Another upstream key (other data) or another resolved config is another stage.
  EXPECT_NE(p::train_stage_key({"x", cfg, "", {}}, "other data"), a.key);
  const p::StageRun c = p::run_train_stage({"third", cfg, d + "/runs/third", {"train.seed=9"}}, "upstream");
  EXPECT_FALSE(c.reused);
  EXPECT_NE(c.key, a.key);
  EXPECT_EQ(c.run_dir, d + "/runs/third");
  EXPECT_TRUE(fs::exists(m2c::train::checkpoint_path(c.run_dir)));
  EXPECT_EQ(fs::last_write_time(ck), t0) << "the first run was not retrained";
  // A run whose outputs changed is not "finished" any more: not reused.
  m2c::io::atomic_write_text(m2c::train::metrics_path(a.run_dir), "{}\n");
  EXPECT_EQ(p::find_finished_run(d + "/runs", a.key), "");
  EXPECT_EQ(p::find_finished_run(d + "/no_such_dir", a.key), "");
}

// TrainRunOptions::pose_codes_run (m2c demo's SM-GPT beside stage 2): stage 2 keeps stage 1's
// encoder and codebook bit for bit, so a GPT that takes its codes from the stage-1 run is the
// same run, tensor for tensor; check_same_encoder accepts that pair and nothing else.
TEST(Stages, GptCodesFromTheStageOneRunTrainTheSameGpt) {
  using m2c::testing::trained_run;
  const std::string s1 = trained_run("pose_vqvae"), s2 = trained_run("pose_vqvae_root");
  EXPECT_NO_THROW(p::check_same_encoder(s1, s2));
  EXPECT_THROW(p::check_same_encoder(s1, trained_run("m2c")), m2c::Error);  // no such tensors
  m2c::io::Safetensors changed = m2c::io::read_safetensors(m2c::train::checkpoint_path(s2));
  bool flipped = false;
  for (auto& [name, t] : changed.tensors)
    if (!flipped && name.find("encoders") != std::string::npos && name.rfind("state.", 0) != 0) {
      for (size_t i = 3; i < t.bytes.size(); i += 4) t.bytes[i] ^= 0x40;  // every weight's exponent
      flipped = true;
    }
  ASSERT_TRUE(flipped);
  const std::string d = m2c::testing::scratch_dir("pipeline_codes_run");  // s2 with that encoder
  m2c::io::write_safetensors(m2c::train::checkpoint_path(d), changed);
  fs::copy_file(m2c::train::run_config_path(s2), m2c::train::run_config_path(d),
                fs::copy_options::overwrite_existing);
  try {
    p::check_same_encoder(s1, d);
    ADD_FAILURE() << "a changed encoder passed";
  } catch (const m2c::Error& e) {
    EXPECT_NE(std::string(e.what()).find("differs"), std::string::npos) << e.what();
  }

  m2c::io::Json j = m2c::testing::micro_config(
      "smgpt", {{"pose_vqvae_root", s2}, {"m2c", trained_run("m2c")}});
  j["train"]["epochs"] = 1;
  const m2c::train::RunConfig c = m2c::train::run_config_from_json(j);
  const std::string da = m2c::testing::scratch_dir("codes_from_stage2"),
                    db = m2c::testing::scratch_dir("codes_from_stage1");
  m2c::train::train_run(c, da, false);
  m2c::train::TrainRunOptions opts;
  opts.pose_codes_run = s1;
  m2c::train::train_run(c, db, false, opts);
  const m2c::io::Safetensors a = m2c::io::read_safetensors(m2c::train::checkpoint_path(da));
  const m2c::io::Safetensors b = m2c::io::read_safetensors(m2c::train::checkpoint_path(db));
  ASSERT_EQ(a.tensors.size(), b.tensors.size());
  for (const auto& [name, t] : a.tensors) {
    ASSERT_TRUE(b.tensors.count(name)) << name;
    EXPECT_EQ(t.bytes, b.tensors.at(name).bytes) << name;
  }
  EXPECT_GT(a.tensors.size(), 10u);
  // The option is what made the codes: another encoder's codes train another GPT.
  opts.pose_codes_run = d;
  const std::string dc = m2c::testing::scratch_dir("codes_from_other");
  m2c::train::train_run(c, dc, false, opts);
  const m2c::io::Safetensors o = m2c::io::read_safetensors(m2c::train::checkpoint_path(dc));
  int differ = 0;
  for (const auto& [name, t] : a.tensors) differ += o.tensors.count(name) && t.bytes != o.tensors.at(name).bytes;
  EXPECT_GT(differ, 0);
  // The run records data.pose_vqvae_run (stage 2), whichever run made the codes.
  EXPECT_EQ(m2c::train::load_run_dir_config(db).gpt_data.pose_vqvae_run,
            m2c::train::load_run_dir_config(da).gpt_data.pose_vqvae_run);
}

TEST(Demo, ValDropPerEpochIsTheRelativeSlopeOfTheLastFiveEpochs) {
  using m2c::pipeline::val_drop_per_epoch;
  EXPECT_TRUE(std::isnan(val_drop_per_epoch({})));
  EXPECT_TRUE(std::isnan(val_drop_per_epoch({3.0})));
  EXPECT_DOUBLE_EQ(val_drop_per_epoch({2.0, 1.0}), 1.0 / 1.5);
  // Only the last 5 count: slope -1 around a mean of 8.
  EXPECT_DOUBLE_EQ(val_drop_per_epoch({100.0, 50.0, 10.0, 9.0, 8.0, 7.0, 6.0}), 1.0 / 8.0);
  // Noise around a flat end averages out; a rising end is negative.
  EXPECT_NEAR(val_drop_per_epoch({1.0, 1.05, 0.95, 1.05, 0.95}), 0.01, 1e-12);
  EXPECT_LT(val_drop_per_epoch({5.0, 5.5, 6.0}), 0.0);
  m2c::pipeline::StageConvergence c;
  c.last_drop = 0.0199;
  EXPECT_TRUE(c.converged());
  c.last_drop = 0.02;
  EXPECT_FALSE(c.converged());
}

TEST(Ablate, SynthKeysAreParsedStrictly) {
  m2c::io::Json j = m2c::io::load_config_file(std::string(M2C_SOURCE_DIR) + "/configs/ablation/table2.json");
  j["synth"] = {{"genres", {"BR", "PO"}}, {"songs_per_genre", 2}};
  j["synth_seed"] = 4;
  const p::AblationConfig c = p::ablation_config_from_json(j, "t");
  EXPECT_EQ(c.synth.genres, (std::vector<std::string>{"BR", "PO"}));
  EXPECT_EQ(c.synth.songs_per_genre, 2);
  EXPECT_EQ(c.synth_seed, 4);
  j["synth"]["bogus"] = 1;
  EXPECT_THROW(p::ablation_config_from_json(j, "t"), m2c::Error);
}

}  // namespace

namespace {

// Two hand-made dances with known statistics: A moves every joint by +-0.05 about a 0.2 offset
// while the root travels 0.3 m along x; B holds every joint at 0.1 while the root rises 0.05 m
// per frame, and has one frame more (only the common first 4 frames count).
TEST(DemoReport, MotionStatsOfHandMadeDances) {
  const std::string d = m2c::testing::scratch_dir("pipeline_motion_stats");
  auto dance = [&](const std::string& name, int64_t T, bool a) {
    std::vector<float> x(static_cast<size_t>(T * 72));
    for (int64_t t = 0; t < T; ++t) {
      float* p = x.data() + t * 72;
      const float root[3] = {a ? 0.1f * static_cast<float>(t) : 0.0f, a ? 1.0f : 1.0f + 0.05f * static_cast<float>(t),
                             0.0f};
      for (int k = 0; k < 3; ++k) p[k] = root[k];
      for (int j = 1; j < 24; ++j)
        for (int k = 0; k < 3; ++k) p[j * 3 + k] = root[k] + (a ? (t % 2 == 0 ? 0.25f : 0.15f) : 0.1f);
    }
    const std::string f = d + "/" + name + ".npy";
    m2c::io::write_npy_f32(f, {T, 24, 3}, x.data());
    return f;
  };
  const std::string fa = dance("a", 4, true), fb = dance("b", 5, false);
  const p::MotionStats m = p::motion_stats({fa, fb});
  EXPECT_EQ(m.dances, 2);
  EXPECT_EQ(m.frames, 4);
  EXPECT_NEAR(m.body_std, 0.025, 1e-6);   // (0.05 + 0) / 2
  EXPECT_NEAR(m.root_end_h, 0.15, 1e-6);  // (0.3 + 0) / 2
  EXPECT_NEAR(m.root_end_v, 0.075, 1e-6); // (0 + 0.15) / 2
  EXPECT_NEAR(m.pair_diff, 0.1, 1e-6);    // |0.2 +- 0.05 - 0.1|
  const p::MotionStats one = p::motion_stats({fa});
  EXPECT_TRUE(std::isnan(one.pair_diff));
  EXPECT_NEAR(one.body_std, 0.05, 1e-6);
  EXPECT_TRUE(std::isnan(p::motion_stats({}).body_std));
}

// distinct-4 of hand-made code sequences: a loop of period 3 over 12 tokens has 3 distinct
// 4-grams of 9; a sequence without repeats has 1; a pair counts as one token (same up codes,
// other down codes are other 4-grams); too-short sequences are skipped.
TEST(DemoReport, DistinctNgramsOfHandMadeCodes) {
  std::vector<int64_t> loop_up, loop_down, fresh;
  for (int64_t t = 0; t < 12; ++t) {
    loop_up.push_back(t % 3);
    loop_down.push_back(7);
    fresh.push_back(t);
  }
  EXPECT_NEAR(p::distinct_ngrams({{loop_up, loop_down}}, 4), 3.0 / 9.0, 1e-12);
  EXPECT_NEAR(p::distinct_ngrams({{fresh, fresh}}, 4), 1.0, 1e-12);
  EXPECT_NEAR(p::distinct_ngrams({{loop_up, fresh}}, 4), 1.0, 1e-12);
  EXPECT_NEAR(p::distinct_ngrams({{loop_up, loop_down}, {fresh, fresh}, {{1, 2}, {3, 4}}}, 4), (3.0 / 9.0 + 1.0) / 2,
              1e-12);
  EXPECT_NEAR(p::distinct_ngrams({{loop_up, loop_down}}, 1), 3.0 / 12.0, 1e-12);
  EXPECT_TRUE(std::isnan(p::distinct_ngrams({{{1, 2}, {3, 4}}}, 4)));
  EXPECT_THROW(p::distinct_ngrams({{{1, 2}, {3}}}, 1), m2c::Error);
}

TEST(DemoReport, RootErrorByMoveOfHandMadePaths) {
  // Dance 1 (100 frames, beats at 10, 30, ...): a walk from beat 0 (frames 0-30) and a jump from
  // beat 2 (frames 30-99). The GT root walks +x 1 cm a frame throughout; the decoded one follows it
  // to frame 30, then stops in x and rises 1 mm a frame.
  std::vector<double> g1(300, 0.0), d1(300, 0.0);
  for (int t = 0; t < 100; ++t) {
    g1[static_cast<size_t>(3 * t)] = 0.01 * t;
    d1[static_cast<size_t>(3 * t)] = 0.01 * std::min(t, 30);
    d1[static_cast<size_t>(3 * t + 1)] = t > 30 ? 0.001 * (t - 30) : 0.0;
  }
  // Dance 2 (50 frames, beats at 10, 30): a walk from beat 1 (frames 10-49); the GT root stands,
  // the decoded one drifts +z 2 mm a frame.
  std::vector<double> g2(150, 0.0), d2(150, 0.0);
  for (int t = 0; t < 50; ++t) d2[static_cast<size_t>(3 * t + 2)] = 0.002 * t;
  const std::vector<p::Choreography> ch = {{{{0, "walk"}, {2, "jump"}}, {10, 30, 50, 70, 90}},
                                           {{{1, "walk"}}, {10, 30}}};
  const std::vector<p::MoveRootError> r = p::root_error_by_move(ch, {g1, g2}, {d1, d2});
  ASSERT_EQ(r.size(), 2u);
  EXPECT_EQ(r[0].move, "jump");  // the larger share first
  EXPECT_EQ(r[0].segments, 1);
  EXPECT_NEAR(r[0].gt_travel_h, 0.69, 1e-12);
  EXPECT_NEAR(r[0].error_h, 0.69, 1e-12);
  EXPECT_NEAR(r[0].error_v, 0.069, 1e-12);
  EXPECT_NEAR(r[0].share_h, 0.69 / (0.69 + 0.078), 1e-12);
  EXPECT_EQ(r[1].move, "walk");
  EXPECT_EQ(r[1].segments, 2);
  EXPECT_NEAR(r[1].gt_travel_h, (0.30 + 0.0) / 2, 1e-12);
  EXPECT_NEAR(r[1].error_h, (0.0 + 0.078) / 2, 1e-12);
  EXPECT_NEAR(r[1].error_v, 0.0, 1e-12);
  EXPECT_NEAR(r[0].share_h + r[1].share_h, 1.0, 1e-12);
  // Beats past the song's clamp to the last frame: the walk then spans frames 0-99 and the jump
  // (99-99) is empty, so it is not counted. Bad input throws.
  const std::vector<p::MoveRootError> past = p::root_error_by_move({{{{0, "walk"}, {9, "jump"}}, {10, 30}}}, {g1}, {d1});
  ASSERT_EQ(past.size(), 1u);
  EXPECT_EQ(past[0].move, "walk");
  EXPECT_NEAR(past[0].error_h, 0.69, 1e-12);
  EXPECT_THROW(p::root_error_by_move(ch, {g1}, {d1}), m2c::Error);
  EXPECT_THROW(p::root_error_by_move({{{{2, "walk"}, {1, "jump"}}, {10, 30}}}, {g1}, {d1}), m2c::Error);
}

}  // namespace
