// `m2c import`, `m2c encode` / `m2c decode` and `m2c generate --step-logits` through the
// executable, on the torch.save fixtures of tools/gen_torch_checkpoints.py (tiny SepVQVAER and
// CrossCondGPT2 in Bailando's layout): the imported weights equal the source bit for bit, the
// dance generated from imported runs equals the one from run folders made from the same weights
// given as safetensors, CLI decode of CLI encode equals the library call bit for bit, a moved
// runs/ tree still generates, and every bad input is a one-line error naming the file with
// nothing written to RUN_DIR.
#include <gtest/gtest.h>

#include <filesystem>

#include "common/test_util.h"
#include "m2c/generate/generate.h"
#include "m2c/io/file.h"
#include "m2c/io/npy.h"
#include "m2c/io/safetensors.h"
#include "m2c/io/sha256.h"
#include "m2c/nn/state_dict.h"
#include "m2c/train/loop.h"
#include "m2c/train/run.h"

namespace m2c {
namespace {

namespace fs = std::filesystem;
using m2c::testing::run_m2c;
using m2c::testing::test_data_file;

std::string fixture(const std::string& name) { return test_data_file("io/torch/" + name); }

// A run folder made without `m2c import`: the config + the twin's weights through the library.
void hand_made_run(const std::string& dir, const std::string& config, const std::string& twin,
                   const std::vector<std::string>& sets) {
  const train::RunConfig c = train::load_run_config(fixture(config), sets);
  Rng rng(1);
  models::Model m = models::create_model(c.model, rng);
  nn::load_state_dict(io::read_safetensors(fixture(twin)).tensors, twin, m.params());
  io::make_dirs(dir);
  models::save_model(train::checkpoint_path(dir), m, c.model);
  train::write_run_dir_config(c, dir);
}

std::vector<float> smooth_dance(int64_t T) {
  std::vector<float> j(static_cast<size_t>(T * 72));
  for (int64_t t = 0; t < T; ++t)
    for (int k = 0; k < 72; ++k)
      j[t * 72 + k] = 0.3f * std::sin(0.05f * t * (1 + k % 5) + k) + (k % 3 == 1 ? 0.9f : 0.f) +
                      (k % 3 == 0 ? 0.002f * t : 0.f);
  return j;
}

TEST(CliImport, ImportGenerateEncodeDecodeAndMovedRuns) {
  const std::string d = testing::scratch_dir("cli_import");
  // import both checkpoints (the GPT names the imported pose run)
  auto r = run_m2c({"import", "--checkpoint", fixture("pose_root.pt"), "--config", fixture("pose_root_config.json"),
                    "--out", d + "/runs/pose"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("'module.' stripped"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("agrees with RUN_CONFIG"), std::string::npos) << r.out;
  r = run_m2c({"import", "--checkpoint", fixture("gpt_dense.pt"), "--config", fixture("gpt_dense_config.json"),
               "--out", d + "/runs/gpt", "--set", "data.pose_vqvae_run=" + d + "/runs/pose"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  // bit for bit equal to the source, no optimizer state, the source recorded
  for (const auto& [run, twin, src] : {std::tuple{"pose", "pose_root.safetensors", "pose_root.pt"},
                                       std::tuple{"gpt", "gpt_dense.safetensors", "gpt_dense.pt"}}) {
    const io::Safetensors got = io::read_safetensors(d + "/runs/" + run + "/checkpoint.safetensors");
    const io::Safetensors want = io::read_safetensors(fixture(twin));
    ASSERT_EQ(got.tensors.size(), want.tensors.size()) << run;
    for (const auto& [n, t] : want.tensors) {
      ASSERT_TRUE(got.tensors.count(n)) << n;
      EXPECT_TRUE(got.tensors.at(n).bytes == t.bytes) << run << " " << n;
    }
    EXPECT_EQ(got.metadata.at("m2c.import.source"), src);
    EXPECT_EQ(got.metadata.at("m2c.import.sha256"), io::sha256_file_hex(fixture(src)));
  }
  // config.json records the pose run relative to the GPT run
  const io::Json gj = io::parse_json_text(io::read_text_file(d + "/runs/gpt/config.json"), "gpt");
  EXPECT_EQ(gj["data"]["pose_vqvae_run"], "../pose");

  // the same weights as safetensors in hand-made run folders
  hand_made_run(d + "/hand/pose", "pose_root_config.json", "pose_root.safetensors", {});
  hand_made_run(d + "/hand/gpt", "gpt_dense_config.json", "gpt_dense.safetensors",
                {"data.pose_vqvae_run=" + d + "/hand/pose"});
  std::vector<float> music(40 * 438);
  for (size_t i = 0; i < music.size(); ++i) music[i] = std::sin(0.37f * i) * 2.f;
  io::write_npy_f32(d + "/music.npy", {40, 438}, music.data());
  for (const char* run : {"runs", "hand"}) {
    r = run_m2c({"generate", "--run", d + "/" + run + "/gpt", "--music-features", d + "/music.npy", "--out",
                 d + "/" + run + "_dance.npy", "--seed-codes", "3,5", "--codes", d + "/" + run + "_codes.npy",
                 "--step-logits", d + "/" + run + "_logits.npy"});
    ASSERT_EQ(r.exit_code, 0) << run << ": " << r.err;
  }
  const io::NdArray a = io::read_npy(d + "/runs_dance.npy"), b = io::read_npy(d + "/hand_dance.npy");
  EXPECT_EQ(a.shape, (std::vector<int64_t>{8 * 41, 24, 3}));
  EXPECT_TRUE(a.bytes == b.bytes) << "imported and safetensors runs generate different dances";
  const io::NdArray la = io::read_npy(d + "/runs_logits.npy"), lb = io::read_npy(d + "/hand_logits.npy");
  EXPECT_EQ(la.shape, (std::vector<int64_t>{40, 32}));
  EXPECT_TRUE(la.bytes == lb.bytes);
  // the step logits choose the codes (greedy): argmax of step k = code k + 1
  const std::vector<float> lg = la.to_f32();
  const std::vector<int64_t> codes = io::read_npy(d + "/runs_codes.npy").to_i64();  // (2, 41)
  for (int64_t k = 0; k < 40; ++k)
    for (int s = 0; s < 2; ++s) {
      const float* p = lg.data() + k * 32 + s * 16;
      EXPECT_EQ(std::max_element(p, p + 16) - p, codes[s * 41 + k + 1]) << "step " << k;
    }

  // encode / decode through the CLI == the library, bit for bit
  const int64_t T = 61;
  const std::vector<float> dance = smooth_dance(T);
  io::write_npy_f32(d + "/gt.npy", {T, 24, 3}, dance.data());
  r = run_m2c({"encode", "--run", d + "/runs/pose", "--joints", d + "/gt.npy", "--codes", d + "/gt_codes.npy"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = run_m2c({"decode", "--run", d + "/runs/pose", "--codes", d + "/gt_codes.npy", "--out", d + "/gt_dec.npy"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const generate::PoseCoder coder(d + "/runs/pose");
  const models::PoseCodes pc = coder.encode(dance, T);
  const io::NdArray cc = io::read_npy(d + "/gt_codes.npy");
  ASSERT_EQ(cc.shape, (std::vector<int64_t>{2, 8}));
  EXPECT_EQ(cc.dtype, io::DType::kI64);
  const std::vector<int64_t> cv = cc.to_i64();
  EXPECT_EQ(std::vector<int64_t>(cv.begin(), cv.begin() + 8), std::vector<int64_t>(pc.up.data(), pc.up.data() + 8));
  EXPECT_EQ(std::vector<int64_t>(cv.begin() + 8, cv.end()), std::vector<int64_t>(pc.down.data(), pc.down.data() + 8));
  int64_t frames = 0;
  const std::vector<float> lib = coder.decode(pc, &frames);
  const io::NdArray dec = io::read_npy(d + "/gt_dec.npy");
  EXPECT_EQ(dec.shape, (std::vector<int64_t>{64, 24, 3}));
  EXPECT_EQ(dec.to_f32(), lib);

  // a moved runs/ tree still generates, and the same dance
  fs::rename(d + "/runs", d + "/moved");
  r = run_m2c({"generate", "--run", d + "/moved/gpt", "--music-features", d + "/music.npy", "--out",
               d + "/moved_dance.npy", "--seed-codes", "3,5"});
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(io::read_npy(d + "/moved_dance.npy").bytes == a.bytes);
}

TEST(CliImport, BadInputIsOneLineNamingTheFileAndWritesNothing) {
  const std::string d = testing::scratch_dir("cli_import_bad");
  // a truncated zip
  std::vector<uint8_t> b = io::read_file(fixture("pose_root.pt"));
  b.resize(b.size() / 2);
  io::atomic_write(d + "/truncated.pt", b);
  const std::string pose_cfg = fixture("pose_root_config.json"), gpt_cfg = fixture("gpt_dense_config.json");
  const std::vector<std::tuple<std::string, std::string, std::string>> cases = {
      {d + "/truncated.pt", pose_cfg, "not a readable zip archive"},
      {fixture("bad_missing_member.pt"), pose_cfg, "is missing"},
      {fixture("bad_short_storage.pt"), pose_cfg, "elements need"},
      {fixture("bad_offset.pt"), pose_cfg, "reaches element"},
      {fixture("bad_stride.pt"), pose_cfg, "reaches element"},
      {fixture("bad_size_overflow.pt"), pose_cfg, "overflows"},
      {fixture("bad_os_system.pt"), gpt_cfg, "posix.system"},
      {fixture("bad_eval.pt"), gpt_cfg, "builtins.eval"},
      {fixture("bad_deep.pt"), gpt_cfg, "nesting deeper"},
      {fixture("bad_bomb.pt"), gpt_cfg, "memory limit"},
      {fixture("gpt_critic.pt"), gpt_cfg, "unexpected: [critic.fc.bias, critic.fc.weight]"},
      {fixture("pose_root.pt"), gpt_cfg, "missing"},
      {d + "/none.pt", pose_cfg, "cannot open"},
  };
  int i = 0;
  for (const auto& [file, cfg, want] : cases) {
    const std::string out = d + "/run" + std::to_string(i++);
    const auto r = run_m2c({"import", "--checkpoint", file, "--config", cfg, "--out", out});
    EXPECT_EQ(r.exit_code, 1) << file;
    EXPECT_EQ(r.err.rfind("error: ", 0), 0u) << file << ": " << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), r.err.find("\nHINT: ") == std::string::npos ? 1 : 2)
        << file << ": " << r.err;
    EXPECT_NE(r.err.find(file), std::string::npos) << file << ": " << r.err;
    EXPECT_NE(r.err.find(want), std::string::npos) << file << ": " << r.err;
    EXPECT_FALSE(fs::exists(out)) << file << ": RUN_DIR was written";
  }
  // --ignore lets the actor-critic checkpoint in
  const auto r = run_m2c({"import", "--checkpoint", fixture("gpt_critic.pt"), "--config", gpt_cfg, "--out",
                          d + "/critic", "--ignore", "critic."});
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("ignored 2 tensors"), std::string::npos) << r.out;
  // an existing run is never overwritten
  const auto again = run_m2c({"import", "--checkpoint", fixture("gpt_critic.pt"), "--config", gpt_cfg, "--out",
                              d + "/critic", "--ignore", "critic."});
  EXPECT_EQ(again.exit_code, 1);
  EXPECT_NE(again.err.find("already holds a run"), std::string::npos) << again.err;
}

}  // namespace
}  // namespace m2c
