// `m2c train` and `m2c generate` through the executable: a micro pose VQ-VAE + Motion GPT trained
// on a synthetic cache made with `m2c synth` + `m2c prepare`, the run directory, resume, generate
// output shape and determinism, --export, and one-line errors for bad input.
#include <gtest/gtest.h>

#include "common/test_util.h"
#include "m2c/io/config.h"
#include "m2c/io/file.h"
#include "m2c/io/npy.h"
#include "m2c/motion/bvh.h"

using m2c::testing::run_m2c;

namespace {

void write(const std::string& path, const std::string& text) { m2c::io::atomic_write_text(path, text); }

TEST(CliTrainGenerate, TrainResumeGenerateAndErrors) {
  const std::string d = m2c::testing::scratch_dir("cli_train");
  auto r = run_m2c({"synth", "--out", d + "/corpus", "--seed", "3", "--set", "genres=[\"BR\",\"PO\"]",
                    "--set", "songs_per_genre=2", "--set", "seconds=6", "--set", "dancers_per_genre=2",
                    "--set", "choreos_per_song=2"});
  if (r.exit_code != 0) {  // older synth without --set: default corpus
    r = run_m2c({"synth", "--out", d + "/corpus", "--seed", "3"});
  }
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = run_m2c({"prepare", "--aistpp", d + "/corpus", "--out", d + "/cache"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const std::string common =
      R"("train": {"epochs": 3, "batch_size": 8, "log_every": 1, "keep_every": 0, "max_steps": 3})";
  write(d + "/pose.json", R"({"model": {"type": "pose_vqvae", "stage": 2, "width": 16, "emb_width": 16,
    "l_bins": 32, "depth": 1}, "data": {"cache": ")" + d + R"(/cache", "windows": {"window": 240, "stride": 120}}, )" +
                              common + "}");
  r = run_m2c({"train", "--config", d + "/pose.json", "--out", d + "/pose"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("stopped at max_steps"), std::string::npos) << r.out;
  for (const char* f : {"/pose/config.json", "/pose/checkpoint.safetensors", "/pose/metrics.jsonl"})
    EXPECT_TRUE(m2c::io::file_exists(d + f)) << f;
  r = run_m2c({"train", "--config", d + "/pose.json", "--out", d + "/pose", "--resume", "--set",
               "train.max_steps=4"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("4 steps"), std::string::npos) << r.out;

  write(d + "/gpt.json", R"({"model": {"type": "smgpt", "n_embd": 32, "n_head": 2, "n_layer_base": 1,
    "n_layer_head": 1, "vocab_up": 32, "vocab_down": 32, "music_entry": "dense"},
    "data": {"cache": ")" + d + R"(/cache", "pose_vqvae_run": ")" + d + R"(/pose"}, )" + common + "}");
  r = run_m2c({"train", "--config", d + "/gpt.json", "--out", d + "/gpt", "--set", "train.sampler=\"shuffle\""});
  ASSERT_EQ(r.exit_code, 0) << r.err;

  // A precomputed 7.5 fps feature of one of the songs.
  std::string music;
  for (const char* id : {"mBR0", "mBR1", "mPO0"})
    if (m2c::io::file_exists(d + "/cache/music/" + id + ".bailando7.5.npy")) {
      music = d + "/cache/music/" + id + ".bailando7.5.npy";
      break;
    }
  ASSERT_FALSE(music.empty());
  const int64_t T7 = m2c::io::read_npy(music).shape[0];
  r = run_m2c({"generate", "--run", d + "/gpt", "--music-features", music, "--out", d + "/a.npy",
               "--seed-codes", "1,2", "--codes", d + "/codes.npy"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  m2c::io::NdArray a = m2c::io::read_npy(d + "/a.npy");
  EXPECT_EQ(a.shape, (std::vector<int64_t>{8 * (T7 + 1), 24, 3}));
  EXPECT_EQ(m2c::io::read_npy(d + "/codes.npy").shape, (std::vector<int64_t>{2, T7 + 1}));
  {  // the generated codes decode (m2c decode, the GPT run's pose VQ-VAE) to the generated dance
    const auto dec = run_m2c({"decode", "--run", d + "/pose", "--codes", d + "/codes.npy", "--out", d + "/a_decoded.npy"});
    ASSERT_EQ(dec.exit_code, 0) << dec.err;
    EXPECT_TRUE(m2c::io::read_npy(d + "/a_decoded.npy").bytes == a.bytes) << "decode(generated codes) != generated dance";
  }
  r = run_m2c({"generate", "--run", d + "/gpt", "--music-features", music, "--out", d + "/b.npy",
               "--seed-codes", "1,2"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(m2c::io::read_npy(d + "/b.npy").bytes, a.bytes) << "same seed -> same dance";
  // --export: the same dance as BVH (issue 19), the music named in its comment.
  r = run_m2c({"generate", "--run", d + "/gpt", "--music-features", music, "--out", d + "/c.npy",
               "--seed-codes", "1,2", "--export", d + "/c.bvh", "--export-rest", "mean"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find(d + "/c.bvh: " + std::to_string(8 * (T7 + 1)) + " frames"), std::string::npos) << r.out;
  const m2c::motion::BvhFile bvh = m2c::motion::read_bvh(d + "/c.bvh");
  EXPECT_EQ(bvh.frames, 8 * (T7 + 1));
  ASSERT_EQ(bvh.comments.size(), 2u);
  EXPECT_NE(bvh.comments[1].find("music " + music), std::string::npos) << bvh.comments[1];
  EXPECT_NE(bvh.comments[0].find("rest mean"), std::string::npos) << bvh.comments[0];

  // Bad input: one "error: " line, exit 1.
  auto expect_error = [](const std::vector<std::string>& args, const std::string& needle) {
    auto e = run_m2c(args);
    EXPECT_EQ(e.exit_code, 1) << e.out;
    EXPECT_EQ(e.err.rfind("error: ", 0), 0u) << e.err;
    EXPECT_NE(e.err.find(needle), std::string::npos) << e.err;
  };
  expect_error({"train", "--config", d + "/pose.json", "--set", "model.type=\"vae\"", "--out", d + "/x"},
               "unknown model type 'vae'");
  expect_error({"train", "--config", d + "/pose.json", "--set", "train.bogus=1", "--out", d + "/x"}, "bogus");
  expect_error({"train", "--config", d + "/nope.json"}, "nope.json");
  expect_error({"generate", "--run", d + "/pose", "--music-features", music, "--out", d + "/x.npy"},
               "expected a smgpt run");
  expect_error({"generate", "--run", d + "/gpt", "--music-features", d + "/a.npy", "--out", d + "/x.npy"},
               "expected (T, 438)");
  expect_error({"generate", "--run", d + "/gpt", "--music-features", music, "--out", d + "/x.npy",
                "--seed-codes", "1;2"}, "UP,DOWN");
  expect_error({"generate", "--run", d + "/gpt", "--music-features", music, "--out", d + "/y.npy",
                "--export", d + "/y.fbx"}, "unknown extension");
  EXPECT_FALSE(m2c::io::file_exists(d + "/y.npy")) << "a bad --export fails before generating";
}

}  // namespace
