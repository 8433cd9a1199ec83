// PyTorch parity of the models (tools/gen_model_goldens.py): the C++ models load the golden
// weights BY NAME (strict) and agree within 1e-4 relative (of each tensor's scale) on outputs,
// losses and every parameter gradient at step 0, and on one EMA codebook update.
#include <gtest/gtest.h>

#include <cstdio>

#include "m2c/models/gpt.h"
#include "m2c/models/m2c_vqvae.h"
#include "m2c/models/pose_vqvae.h"
#include "m2c/ops/ops.h"
#include "models_test_util.h"

namespace m2c::models {
namespace {

using namespace m2c::models::testing;
constexpr double kRtol = 1e-4;

PoseVqvaeConfig tiny_pose(int stage) {
  PoseVqvaeConfig c;  // = the generator's hp
  c.stage = stage;
  c.width = 12;
  c.emb_width = 8;
  c.l_bins = 16;
  c.down_t = 3;
  c.depth = 3;
  return c;
}

std::vector<float> vec(const IndexTensor& t) {
  std::vector<float> v;
  for (int64_t i = 0; i < t.numel(); ++i) v.push_back(float(t.data()[i]));
  return v;
}

TEST(PoseVqvaeGolden, Stage1ForwardLossesGrads) {
  const auto& g = golden("pose_vqvae.safetensors");
  Rng rng(7);
  PoseVqvae m(tiny_pose(1), rng);
  const nn::ParamList ps = nn::named_params(m);
  nn::load_state_dict(params_of(g), "pose_vqvae.safetensors", ps);  // strict: names are Bailando's
  m.load_ema_state({});  // k_sum = k, k_elem = 1 (the generator's state before the step)
  m.train();
  PoseVqvaeOutput out = m.forward(PoseBatch{ten(g, "input.motion")}, rng);
  EXPECT_TRUE(close_rel(out.motion.to_vector(), nd(g, "out.motion").to_f32(), kRtol, "out.motion"));
  EXPECT_EQ(vec(out.codes_up), nd(g, "out.codes_up").to_f32());
  EXPECT_EQ(vec(out.codes_down), nd(g, "out.codes_down").to_f32());
  EXPECT_NEAR(out.losses.total.item(), scalar(g, "loss.total"), kRtol * scalar(g, "loss.total"));
  for (const char* half : {"up", "down"})
    for (const char* t : {"", ".recons", ".commit", ".velocity", ".acceleration"}) {
      const std::string name = std::string(half) + t;
      const double want = scalar(g, "loss." + name);
      EXPECT_NEAR(out.losses.term(name), want, kRtol * std::fabs(want)) << name;
    }
  out.losses.total.backward();
  const double worst = check_grads(g, ps, kRtol);
  std::printf("[pose_vqvae stage 1] worst grad rel err %.3g\n", worst);
}

TEST(PoseVqvaeGolden, OneEmaCodebookUpdate) {
  const auto& g = golden("pose_vqvae.safetensors");
  Rng rng(7);
  PoseVqvae m(tiny_pose(1), rng);
  nn::load_state_dict(params_of(g), "pose_vqvae.safetensors", nn::named_params(m));
  for (const char* half : {"up", "down"}) {
    const std::string h = half;
    const Tensor motion = ten(g, "input.motion");
    // the encoder output z_e agrees with PyTorch's
    const Tensor xh = ntc_to_nct(take_joints(motion, h == "up" ? kSmplUp : kSmplDown, h == "up" ? 15 : 9));
    const Tensor z = m.half(h == "up").encoder.forward(Var(xh)).data();
    const Tensor rows = nct_to_ntc(z).reshape(Shape{-1, 8});
    EXPECT_TRUE(close_rel(rows.to_vector(), nd(g, "ema." + h + ".z_e").to_f32(), kRtol, h + " z_e"));
    // one EMA step from k_sum = k, k_elem = 1 with PyTorch's z_e and replacement rows
    EmaCodebook cb(EmaCodebookConfig{16, 8, 0.99, 1.0f});
    cb.k.data().copy_from(ten(g, "param.vqvae_" + h + ".bottleneck.level_blocks.0.k"));
    cb.restore();
    const Tensor ze = ten(g, "ema." + h + ".z_e");
    const IndexTensor codes = ops::nearest_codes(ze, cb.k.data());
    EXPECT_EQ(vec(codes), nd(g, "out.codes_" + h).to_f32());
    cb.ema_update(ze, codes, ten(g, "ema." + h + ".k_rand"));
    EXPECT_TRUE(close_rel(cb.k.data().to_vector(), nd(g, "ema." + h + ".k").to_f32(), kRtol, h + " k after"));
    EXPECT_TRUE(close_rel(cb.k_sum.to_vector(), nd(g, "ema." + h + ".k_sum").to_f32(), kRtol, h + " k_sum"));
    EXPECT_EQ(cb.k_elem.to_vector(), nd(g, "ema." + h + ".k_elem").to_f32()) << h << " k_elem (exact)";
    int dead = 0;
    for (float e : cb.k_elem.to_vector()) dead += e < 1.0f;
    EXPECT_GT(dead, 0) << "the golden must exercise the dead-code reset";
  }
  // The model's own train-mode step updates its codebooks the same way on the live codes.
  m.load_ema_state({});
  m.train();
  m.forward(PoseBatch{ten(g, "input.motion")}, rng);
  for (const char* half : {"up", "down"}) {
    const std::string h = half;
    const std::vector<float> ke = nd(g, "ema." + h + ".k_elem").to_f32(), want = nd(g, "ema." + h + ".k").to_f32();
    const std::vector<float> got = m.half(h == "up").bottleneck.k.data().to_vector();
    for (int j = 0; j < 16; ++j) {
      if (ke[j] < 1.0f) continue;  // dead rows are random
      std::vector<float> a(got.begin() + j * 8, got.begin() + j * 8 + 8), b(want.begin() + j * 8, want.begin() + j * 8 + 8);
      EXPECT_TRUE(close_rel(a, b, kRtol, h + " live code row " + std::to_string(j)));
    }
  }
}

TEST(PoseVqvaeGolden, Stage2RootDecoder) {
  const auto& g = golden("pose_vqvae_root.safetensors");
  Rng rng(9);
  PoseVqvae m(tiny_pose(2), rng);
  const nn::ParamList ps = nn::named_params(m);
  nn::load_state_dict(params_of(g), "pose_vqvae_root.safetensors", ps);
  m.load_ema_state({});
  m.train();
  PoseVqvaeOutput out = m.forward(PoseBatch{ten(g, "input.motion")}, rng);
  EXPECT_TRUE(close_rel(out.motion.to_vector(), nd(g, "out.motion").to_f32(), kRtol, "out.motion"));
  EXPECT_EQ(vec(out.codes_down), nd(g, "out.codes_down").to_f32());
  EXPECT_NEAR(out.losses.total.item(), scalar(g, "loss.total"), kRtol * scalar(g, "loss.total"));
  EXPECT_NEAR(out.losses.term("down.acceleration"), scalar(g, "loss.down.acceleration"),
              kRtol * scalar(g, "loss.down.acceleration"));
  out.losses.total.backward();
  int trainable = 0;
  for (const auto& p : ps) {
    const bool root = p.name.find("decoders_root") != std::string::npos;
    EXPECT_EQ(p.var.requires_grad(), root) << p.name;
    trainable += root;
  }
  EXPECT_GT(trainable, 0);
  std::printf("[pose_vqvae stage 2] worst grad rel err %.3g\n", check_grads(g, ps, kRtol));
  // decode(encode(x)) is the eval-mode forward's reconstruction
  m.eval();
  const Tensor rec = m.decode(m.encode(ten(g, "input.motion")));
  EXPECT_TRUE(close_rel(rec.to_vector(), nd(g, "out.motion").to_f32(), kRtol, "decode(encode(x))"));
}

M2cConfig tiny_m2c() {
  M2cConfig c;
  c.width = 16;
  c.window = 8;
  return c;
}

TEST(M2cGolden, NormStatsForwardLossesGrads) {
  const auto& g = golden("m2c.safetensors");
  std::vector<Tensor> songs;
  for (int i = 0; i < 3; ++i) songs.push_back(ten(g, "input.train_song" + std::to_string(i)));
  const NormStats st = compute_norm_stats(songs);
  EXPECT_TRUE(close_rel(st.mean.to_vector(), nd(g, "out.norm_mean").to_f32(), 1e-6, "norm mean"));
  EXPECT_TRUE(close_rel(st.std.to_vector(), nd(g, "out.norm_std").to_f32(), 1e-6, "norm std"));

  Rng rng(3);
  M2cVqvae m(tiny_m2c(), rng);
  const nn::ParamList ps = nn::named_params(m);
  nn::load_state_dict(params_of(g), "m2c.safetensors", ps);
  m.train();
  M2cOutput out = m.forward(ten(g, "input.music"));
  EXPECT_TRUE(close_rel(out.recon.data().to_vector(), nd(g, "out.recon").to_f32(), kRtol, "recon"));
  EXPECT_EQ(vec(out.codes1), nd(g, "out.codes1").to_f32());
  EXPECT_EQ(vec(out.codes2), nd(g, "out.codes2").to_f32());
  for (const char* t : {"total", "recons", "commit", "codebook"}) {
    const double want = scalar(g, std::string("loss.") + t);
    EXPECT_NEAR(out.losses.term(t), want, kRtol * std::fabs(want)) << t;
  }
  out.losses.total.backward();
  std::printf("[m2c] worst grad rel err %.3g\n", check_grads(g, ps, kRtol));
  // whole-song extraction = the codes of the forward, frame by frame
  const Tensor music = ten(g, "input.music");
  const IndexTensor c = m.extract_codes(music.select0(1).clone());
  const std::vector<float> c1 = nd(g, "out.codes1").to_f32(), c2 = nd(g, "out.codes2").to_f32();
  for (int t = 0; t < 8; ++t) {
    EXPECT_EQ(c.data()[2 * t], int64_t(c1[8 + t]));
    EXPECT_EQ(c.data()[2 * t + 1], int64_t(c2[8 + t]));
  }
}

GptConfig tiny_gpt(const std::string& entry, bool rs) {
  GptConfig c;
  c.block_size = 8;
  c.n_embd = 32;
  c.n_head = 4;
  c.n_layer_base = 2;
  c.n_layer_head = 1;
  c.vocab_up = c.vocab_down = 16;
  c.embd_pdrop = c.attn_pdrop = c.resid_pdrop = 0.f;
  c.music_entry = entry;
  c.res_sampling = rs;
  return c;
}

void run_gpt_golden(const std::string& file, const std::string& entry, bool rs) {
  const auto& g = golden(file);
  Rng rng(5);
  CrossCondGpt m(tiny_gpt(entry, rs), rng);
  const nn::ParamList ps = nn::named_params(m);
  nn::load_state_dict(params_of(g), file, ps);  // includes Bailando's attn.mask buffers
  m.train();
  GptBatch b;
  b.x_up = idx(g, "input.x_up");
  b.x_down = idx(g, "input.x_down");
  b.y_up = idx(g, "input.y_up");
  b.y_down = idx(g, "input.y_down");
  if (entry == "dense") b.music = ten(g, "input.music");
  else b.music_codes = idx(g, "input.music");
  if (rs) b.eps = ten(g, "input.eps");
  GptOutput out = m.forward(b, rng, 0.5f);
  EXPECT_TRUE(close_rel(out.logits_up.data().to_vector(), nd(g, "out.logits_up").to_f32(), kRtol, "logits_up"));
  EXPECT_TRUE(close_rel(out.logits_down.data().to_vector(), nd(g, "out.logits_down").to_f32(), kRtol, "logits_down"));
  std::vector<std::string> terms = {"total", "ce_up", "ce_down"};
  if (rs) terms.push_back("kl");
  for (const auto& t : terms) {
    const double want = scalar(g, "loss." + t);
    EXPECT_NEAR(out.losses.term(t), want, kRtol * std::fabs(want)) << t;
  }
  out.losses.total.backward();
  std::printf("[%s] worst grad rel err %.3g\n", file.c_str(), check_grads(g, ps, kRtol));
  // the sampling step at a shorter context (t = 5), eval, prior z with the given eps
  GptBatch s;
  s.x_up = idx(g, "input.step_up");
  s.x_down = idx(g, "input.step_down");
  if (entry == "dense") s.music = ten(g, "input.step_music");
  else s.music_codes = idx(g, "input.step_music");
  if (rs) s.eps = ten(g, "input.step_eps");
  m.eval();
  const StepLogits l = m.step_logits(s, rng);
  EXPECT_TRUE(close_rel(l.up.to_vector(), nd(g, "out.step_logits_up").to_f32(), kRtol, "step logits up"));
  EXPECT_TRUE(close_rel(l.down.to_vector(), nd(g, "out.step_logits_down").to_f32(), kRtol, "step logits down"));
}

TEST(GptGolden, DenseEntry) { run_gpt_golden("gpt_dense.safetensors", "dense", false); }
TEST(GptGolden, CodesEntryWithResidualSampling) { run_gpt_golden("gpt_codes_rs.safetensors", "codes", true); }

}  // namespace
}  // namespace m2c::models
