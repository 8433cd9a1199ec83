// Generation from micro runs trained on the synthetic cache: output shape and length (REFERENCE
// §3.4-3.5), determinism per seed, residual sampling (two seeds -> two dances; without it the
// same dance), GT / given / random seed codes, the 28-token sliding window, and bad input.
#include <gtest/gtest.h>

#include "m2c/data/cache.h"
#include "m2c/generate/generate.h"
#include "m2c/io/npy.h"
#include "train/synth_runs.h"

namespace m2c::generate {
namespace {

using testing::synth_cache;
using testing::trained_run;

// The 7.5 fps feature of the first test song of the cache, tiled to `frames` frames.
std::vector<float> test_music(int64_t frames, int64_t* T7) {
  data::Cache cache(synth_cache());
  const std::string seq = cache.split("test_set").at(0);
  io::NdArray a = io::read_npy(cache.music_path(cache.music_of(seq), "bailando7.5"));
  std::vector<float> f = a.to_f32();
  const int64_t T = a.shape[0];
  std::vector<float> out;
  for (int64_t t = 0; t < frames; ++t) out.insert(out.end(), f.begin() + (t % T) * 438, f.begin() + (t % T + 1) * 438);
  *T7 = frames;
  return out;
}

TEST(Generate, ShapeLengthAndDeterminism) {
  Generator g(trained_run("smgpt"));
  int64_t T7 = 0;
  // 70 frames: longer than the 28-token context, so the window slides.
  std::vector<float> music = test_music(70, &T7);
  GenerateOptions o;
  o.seed = 1;
  o.seed_mode = "given";
  o.seed_up = 3;
  o.seed_down = 5;
  Dance a = g.generate(music, T7, o);
  EXPECT_EQ(a.up.size(), static_cast<size_t>(T7 + 1));  // seed + one code per cond frame
  EXPECT_EQ(a.down.size(), static_cast<size_t>(T7 + 1));
  EXPECT_EQ(a.up[0], 3);
  EXPECT_EQ(a.down[0], 5);
  EXPECT_EQ(a.frames, 8 * (T7 + 1));
  ASSERT_EQ(a.joints.size(), static_cast<size_t>(a.frames * 72));
  for (float v : a.joints) ASSERT_TRUE(std::isfinite(v));
  // The root starts at the origin (velocity integration from 0, REFERENCE §1.4).
  EXPECT_EQ(a.joints[0], 0.f);
  EXPECT_EQ(a.joints[1], 0.f);
  EXPECT_EQ(a.joints[2], 0.f);
  Dance b = g.generate(music, T7, o);
  EXPECT_EQ(a.joints, b.joints) << "same seed -> same dance";
  EXPECT_EQ(a.up, b.up);
}

// A run dir holding the config of trained run `kind` and the weights of a freshly initialised
// model (Rng(init_seed)). The micro runs train for a few steps only and collapse onto their most
// frequent code, so the effect of z is shown on an untrained model, where c = h + z dominates.
std::string fresh_run(const std::string& kind, uint64_t init_seed) {
  const std::string src = trained_run(kind);
  const std::string dir = testing::scratch_dir("fresh_" + kind);
  io::atomic_write_text(train::run_config_path(dir), io::read_text_file(train::run_config_path(src)));
  train::RunConfig c = train::load_run_dir_config(dir);
  Rng rng(init_seed);
  models::Model m = models::create_model(c.model, rng);
  models::save_model(train::checkpoint_path(dir), m, c.model);
  return dir;
}

TEST(Generate, ResidualSamplingTwoSeedsTwoDances) {
  Generator g(fresh_run("smgpt", 11));
  int64_t T7 = 0;
  std::vector<float> music = test_music(40, &T7);
  GenerateOptions o;
  o.seed_mode = "given";
  o.seed_up = 3;
  o.seed_down = 5;
  o.seed = 1;
  Dance a = g.generate(music, T7, o), a2 = g.generate(music, T7, o);
  o.seed = 2;
  Dance b = g.generate(music, T7, o);
  EXPECT_EQ(a.joints, a2.joints) << "same seed -> same dance";
  EXPECT_NE(a.up, b.up) << "residual sampling: two seeds -> two code sequences";
  EXPECT_NE(a.joints, b.joints) << "residual sampling: two seeds -> two dances";
  // Without residual sampling (dense Motion GPT), greedy decoding ignores the seed.
  Generator h(fresh_run("motion_gpt", 11));
  o.seed = 1;
  Dance c = h.generate(music, T7, o);
  o.seed = 2;
  Dance d = h.generate(music, T7, o);
  EXPECT_EQ(c.up, d.up);
  EXPECT_EQ(c.joints, d.joints);
}

TEST(Generate, WithoutResidualSamplingTheSeedDoesNotMatter) {
  Generator g(trained_run("motion_gpt"));
  int64_t T7 = 0;
  std::vector<float> music = test_music(40, &T7);
  GenerateOptions o;
  o.seed_mode = "given";
  o.seed_up = 1;
  o.seed_down = 2;
  o.seed = 1;
  Dance a = g.generate(music, T7, o);
  o.seed = 99;
  Dance b = g.generate(music, T7, o);
  EXPECT_EQ(a.joints, b.joints);
  EXPECT_EQ(a.up, b.up);
  // Multinomial sampling (temperature > 0) does depend on it.
  o.temperature = 1.0f;
  Dance c = g.generate(music, T7, o);
  o.seed = 100;
  Dance d = g.generate(music, T7, o);
  EXPECT_NE(c.up, d.up);
}

TEST(Generate, NewNormStatisticsTravelWithTheRun) {
  Generator g(trained_run("motion_gpt_norm"));
  int64_t T7 = 0;
  std::vector<float> music = test_music(35, &T7);
  GenerateOptions o;
  o.seed_mode = "random";
  Dance a = g.generate(music, T7, o);
  EXPECT_EQ(a.frames, 8 * 36);
  EXPECT_LT(a.up[0], 32);
}

TEST(Generate, GtSeedIsTheFirstCodeOfTheGtDance) {
  Generator g(trained_run("smgpt"));
  data::Cache cache(synth_cache());
  const std::string seq = cache.split("test_set").at(0);
  io::NdArray j = io::read_npy(cache.joints_path(seq));
  auto [u, d] = g.gt_seed(j.to_f32(), j.shape[0]);
  EXPECT_GE(u, 0);
  EXPECT_LT(u, 32);
  EXPECT_GE(d, 0);
  EXPECT_LT(d, 32);
  // Shifting the dance's global position does not change the codes (root-relative input).
  std::vector<float> moved = j.to_f32();
  for (size_t i = 0; i < moved.size(); i += 3) moved[i] += 1.5f;
  EXPECT_EQ(g.gt_seed(moved, j.shape[0]), std::make_pair(u, d));
}

TEST(Generate, BadInput) {
  Generator g(trained_run("smgpt"));
  int64_t T7 = 0;
  std::vector<float> music = test_music(10, &T7);
  GenerateOptions o;
  o.seed_mode = "given";
  o.seed_up = 1;
  o.seed_down = 1;
  try {
    g.generate(music, T7, o);
    FAIL() << "music shorter than one window must be refused";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("shorter than one window"), std::string::npos) << e.what();
  }
  music = test_music(40, &T7);
  o.seed_up = 32;  // vocab is 32
  EXPECT_THROW(g.generate(music, T7, o), Error);
  o.seed_mode = "fixed";  // Bailando's 423/12 do not fit a 32-code vocabulary
  o.seed_up = 423;
  o.seed_down = 12;
  EXPECT_THROW(g.generate(music, T7, o), Error);
  EXPECT_THROW(Generator(trained_run("m2c")), Error);  // not an smgpt run
  EXPECT_THROW(Generator(testing::scratch_dir("empty")), Error);
}

}  // namespace
}  // namespace m2c::generate
