// Models: the registry and configs, weights files (type and shape checks, EMA state round
// trip), bad input, code-usage statistics, the KL annealing schedule, word dropout on the input
// codes and sampling helpers.
#include <gtest/gtest.h>

#include <cmath>

#include "common/test_util.h"
#include "m2c/base/parallel.h"
#include "m2c/models/registry.h"
#include "m2c/nn/state_dict.h"

namespace m2c::models {
namespace {

ModelConfig tiny(const std::string& type) {
  ModelConfig c;
  c.type = type;
  c.pose_vqvae.width = c.pose_vqvae.emb_width = 8;
  c.pose_vqvae.l_bins = 16;
  c.pose_vqvae.depth = 2;
  c.m2c.width = 8;
  c.smgpt.block_size = 6;
  c.smgpt.n_embd = 16;
  c.smgpt.n_head = 2;
  c.smgpt.n_layer_base = c.smgpt.n_layer_head = 1;
  c.smgpt.vocab_up = c.smgpt.vocab_down = 16;
  return c;
}

template <class F>
std::string error_of(F f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

TEST(Registry, TypesAndUnknownType) {
  EXPECT_EQ(model_types(), (std::vector<std::string>{"pose_vqvae", "m2c", "smgpt"}));
  const std::string e = error_of([] { model_config_from_json(io::Json::parse(R"({"type": "gpt3"})")); });
  EXPECT_NE(e.find("unknown model type 'gpt3'"), std::string::npos) << e;
  EXPECT_NE(e.find("pose_vqvae, m2c, smgpt"), std::string::npos) << e;
  const std::string e2 = error_of([] { model_config_from_json(io::Json::parse(R"({"width": 3})")); });
  EXPECT_NE(e2.find("\"type\""), std::string::npos) << e2;
}

TEST(Registry, ConfigKeysAreCheckedAndRoundTrip) {
  const std::string e = error_of([] { model_config_from_json(io::Json::parse(R"({"type": "m2c", "widht": 3})")); });
  EXPECT_NE(e.find("widht"), std::string::npos) << e;
  EXPECT_NE(e.find("width"), std::string::npos) << "the allowed keys are listed: " << e;
  const std::string e3 =
      error_of([] { model_config_from_json(io::Json::parse(R"({"type": "smgpt", "music_entry": "mel"})")); });
  EXPECT_NE(e3.find("music_entry"), std::string::npos) << e3;
  const ModelConfig c = model_config_from_json(io::Json::parse(R"({"type": "smgpt", "res_sampling": true})"));
  EXPECT_TRUE(c.smgpt.res_sampling);
  EXPECT_EQ(c.smgpt.block_size, 29);  // Bailando's defaults
  EXPECT_EQ(c.smgpt.n_embd, 768);
  const ModelConfig back = model_config_from_json(model_config_to_json(c));
  EXPECT_EQ(model_config_to_json(back), model_config_to_json(c));
  // the paper/Bailando defaults
  EXPECT_EQ(PoseVqvaeConfig{}.l_bins, 512);
  EXPECT_FLOAT_EQ(PoseVqvaeConfig{}.commit, 0.02f);
  EXPECT_EQ(PoseVqvaeConfig{}.hop(), 8);
  EXPECT_EQ(M2cConfig{}.n_codes, 55);
  EXPECT_EQ(M2cConfig{}.code_dim, 55);
  EXPECT_EQ(M2cConfig{}.rec_loss, "l1");
  EXPECT_EQ(GptConfig{}.music_entry, "dense");
  EXPECT_FALSE(model_config_help("pose_vqvae").empty());
}

TEST(Registry, FullSizeParameterCountsMatchReference) {
  // REFERENCE §2.2 / §3.1 counts (weights + biases)
  Rng rng(0);
  ModelConfig c;
  c.type = "pose_vqvae";
  Model p = create_model(c, rng);
  int64_t up_enc = 0, up_dec = 0;
  for (const auto& np : p.params()) {
    if (np.name.rfind("vqvae_up.encoders", 0) == 0) up_enc += np.var.numel();
    if (np.name.rfind("vqvae_up.decoders", 0) == 0) up_dec += np.var.numel();
  }
  EXPECT_EQ(up_enc, 12424192);
  EXPECT_EQ(up_dec, 13449773);
}

TEST(Weights, SaveLoadRoundTripAndTypeCheck) {
  const std::string dir = m2c::testing::scratch_dir("models_weights");
  Rng rng(1);
  Model a = create_model(tiny("smgpt"), rng);
  save_model(dir + "/gpt.safetensors", a, tiny("smgpt"));
  Rng rng2(2);
  Model b = create_model(tiny("smgpt"), rng2);
  load_model_weights(dir + "/gpt.safetensors", b);
  const auto pa = a.params(), pb = b.params();
  ASSERT_EQ(pa.size(), pb.size());
  for (size_t i = 0; i < pa.size(); ++i) EXPECT_EQ(pa[i].var.data().to_vector(), pb[i].var.data().to_vector());

  Model m = create_model(tiny("m2c"), rng);
  save_model(dir + "/m2c.safetensors", m, tiny("m2c"));
  const std::string e = error_of([&] { load_model_weights(dir + "/m2c.safetensors", b); });
  EXPECT_NE(e.find("holds a 'm2c' model, expected 'smgpt'"), std::string::npos) << e;

  ModelConfig wide = tiny("smgpt");
  wide.smgpt.n_embd = 32;
  Model w = create_model(wide, rng);
  const std::string e2 = error_of([&] { load_model_weights(dir + "/gpt.safetensors", w); });
  EXPECT_NE(e2.find("mis-shaped"), std::string::npos) << e2;
  EXPECT_NE(e2.find("gpt_base.pos_emb"), std::string::npos) << e2;

  // a file without type metadata still gets its names checked
  nn::save_weights(dir + "/bare.safetensors", m.params());
  const std::string e3 = error_of([&] { load_model_weights(dir + "/bare.safetensors", b); });
  EXPECT_NE(e3.find("missing"), std::string::npos) << e3;
}

TEST(Weights, Stage1IntoStage2AndEmaStateRoundTrip) {
  const std::string dir = m2c::testing::scratch_dir("models_ema");
  Rng rng(3);
  ModelConfig c1 = tiny("pose_vqvae");
  Model s1 = create_model(c1, rng);
  s1.train();
  Tensor motion = Tensor::randn(Shape{2, 16, 72}, rng, 0.f, 0.3f);
  s1.pose_vqvae->forward(PoseBatch{motion}, rng);  // initialises + updates the codebooks
  const auto st = s1.extra_state();
  ASSERT_EQ(st.size(), 6u);
  save_model(dir + "/s1.safetensors", s1, c1);

  ModelConfig c2 = c1;
  c2.pose_vqvae.stage = 2;
  Model s2 = create_model(c2, rng);
  EXPECT_THROW(load_model_weights(dir + "/s1.safetensors", s2), Error);  // strict: decoders_root missing
  load_model_weights(dir + "/s1.safetensors", s2, /*strict=*/false);
  EXPECT_EQ(s2.pose_vqvae->half(true).bottleneck.k.data().to_vector(),
            s1.pose_vqvae->half(true).bottleneck.k.data().to_vector());

  // EMA statistics restore bit-identically: two models continue identically
  Rng r1(11), r2(11);
  Model a = create_model(c1, r1), b = create_model(c1, r2);
  load_model_weights(dir + "/s1.safetensors", a);
  load_model_weights(dir + "/s1.safetensors", b);
  a.load_extra_state(st);
  b.load_extra_state(st);
  a.train();
  b.train();
  Rng d1(5), d2(5);
  a.pose_vqvae->forward(PoseBatch{motion}, d1);
  b.pose_vqvae->forward(PoseBatch{motion}, d2);
  EXPECT_EQ(a.extra_state().at("vqvae_up.bottleneck.level_blocks.0.k_sum").bytes,
            b.extra_state().at("vqvae_up.bottleneck.level_blocks.0.k_sum").bytes);
  EXPECT_NE(a.extra_state().at("vqvae_up.bottleneck.level_blocks.0.k_sum").bytes,
            st.at("vqvae_up.bottleneck.level_blocks.0.k_sum").bytes);
}

// What a pose VQ-VAE training step leaves: its loss terms, every gradient, the EMA codebook
// state, the codes and the motion (empty when not built).
struct PoseStep {
  std::vector<std::pair<std::string, double>> terms;
  std::vector<std::vector<float>> grads;
  std::map<std::string, io::NdArray> ema;
  std::vector<int64_t> up, down;
  std::vector<float> motion;
};

PoseStep record_step(Model& m, const PoseVqvaeOutput& out) {
  PoseStep r{out.losses.terms, {}, m.extra_state(), {}, {}, {}};
  if (out.codes_up.defined()) r.up = out.codes_up.values();
  if (out.codes_down.defined()) r.down = out.codes_down.values();
  if (out.motion.defined()) r.motion = out.motion.to_vector();
  for (const auto& pr : m.params())
    if (pr.var.grad().defined()) r.grads.push_back(pr.var.grad().to_vector());
  return r;
}

// A pose VQ-VAE in train mode whose codebooks one forward on random motion (3, 32, 72) has
// initialised; `drop` continues the model's rng.
struct PoseFixture {
  Model m;
  Tensor motion;
  Rng drop;
};

PoseFixture initialised_pose_vqvae(const ModelConfig& c, uint64_t seed) {
  Rng init(seed), data(seed + 1);
  PoseFixture f{create_model(c, init), Tensor::randn(Shape{3, 32, 72}, data, 0.f, 0.3f), Rng(seed + 2)};
  f.m.train();
  f.m.pose_vqvae->forward(PoseBatch{f.motion}, f.drop);
  return f;
}

void expect_same_step(const PoseStep& a, const PoseStep& b) {
  EXPECT_EQ(a.terms, b.terms);
  ASSERT_FALSE(b.grads.empty());
  ASSERT_EQ(a.grads.size(), b.grads.size());
  for (size_t i = 0; i < b.grads.size(); ++i) EXPECT_EQ(a.grads[i], b.grads[i]) << "param " << i;
  ASSERT_EQ(a.ema.size(), b.ema.size());
  for (const auto& [k, v] : b.ema) EXPECT_EQ(a.ema.at(k).bytes, v.bytes) << k;
}

// losses_only (the trainer's steps) skips what feeds no loss; the losses, every gradient and the
// EMA codebook state must be exactly those of the full forward, in both stages.
TEST(PoseVqvae, LossesOnlyForwardIsTheFullForwardsLossesAndGradients) {
  for (int stage : {1, 2}) {
    ModelConfig c = tiny("pose_vqvae");
    c.pose_vqvae.stage = stage;
    auto run = [&](bool losses_only) {
      PoseFixture f = initialised_pose_vqvae(c, 21);
      PoseBatch b;
      b.motion = f.motion;
      b.losses_only = losses_only;
      PoseVqvaeOutput out = f.m.pose_vqvae->forward(b, f.drop);
      out.losses.total.backward();
      return record_step(f.m, out);
    };
    const PoseStep full = run(false), lean = run(true);
    SCOPED_TRACE("stage " + std::to_string(stage));
    EXPECT_FALSE(full.motion.empty());
    EXPECT_TRUE(lean.motion.empty());
    expect_same_step(lean, full);
  }
}

// forward_backward (the trainer's step: stage 1 runs its halves side by side on two threads) is
// forward() + losses.total.backward() on one thread, bit for bit: the losses, every gradient, the
// EMA state, the codes and the motion, in both stages; forward() on two threads is too.
TEST(PoseVqvae, ForwardBackwardOnTwoThreadsIsTheSerialStep) {
  const int before = num_threads();
  for (int stage : {1, 2}) {
    ModelConfig c = tiny("pose_vqvae");
    c.pose_vqvae.stage = stage;
    auto run = [&](int threads, bool fused) {
      set_num_threads(threads);
      PoseFixture f = initialised_pose_vqvae(c, 41);
      PoseVqvaeOutput out;
      if (fused) {
        out = f.m.pose_vqvae->forward_backward(PoseBatch{f.motion}, f.drop);
      } else {
        out = f.m.pose_vqvae->forward(PoseBatch{f.motion}, f.drop);
        out.losses.total.backward();
      }
      return record_step(f.m, out);
    };
    const PoseStep serial = run(1, false);
    SCOPED_TRACE("stage " + std::to_string(stage));
    for (const bool fused : {true, false}) {
      const PoseStep two = run(2, fused);
      SCOPED_TRACE(fused ? "forward_backward" : "forward + backward");
      expect_same_step(two, serial);
      EXPECT_EQ(two.up, serial.up);
      EXPECT_EQ(two.down, serial.down);
      EXPECT_EQ(two.motion, serial.motion);
    }
  }
  set_num_threads(before);
  Rng init(41);
  Model m = create_model(tiny("pose_vqvae"), init);
  m.eval();
  EXPECT_THROW(m.pose_vqvae->forward_backward(PoseBatch{Tensor::zeros(Shape{1, 32, 72})}, init), Error);
}

// Stage 2 with the window's down codes given (the trainer encodes each window once) is the
// same step as with the frozen encoder run inside: losses, gradients, codes; wrong shapes throw.
TEST(PoseVqvae, Stage2WithPrecomputedDownCodesIsTheSameStep) {
  ModelConfig c = tiny("pose_vqvae");
  c.pose_vqvae.stage = 2;
  auto run = [&](bool given) {
    Rng init(31), data(32), drop(33);
    Model m = create_model(c, init);
    m.train();
    const Tensor motion = Tensor::randn(Shape{3, 32, 72}, data, 0.f, 0.3f);
    PoseBatch b;
    b.motion = motion;
    b.losses_only = true;
    if (given) b.down_codes = m.pose_vqvae->encode_down(motion);
    PoseVqvaeOutput out = m.pose_vqvae->forward(b, drop);
    out.losses.total.backward();
    std::vector<std::vector<float>> g;
    for (const auto& pr : m.params())
      if (pr.var.grad().defined()) g.push_back(pr.var.grad().to_vector());
    return std::make_tuple(out.losses.terms, g, out.codes_down.values());
  };
  const auto [t0, g0, c0] = run(false);
  const auto [t1, g1, c1] = run(true);
  EXPECT_EQ(t1, t0);
  ASSERT_FALSE(g0.empty());
  EXPECT_EQ(g1, g0);
  EXPECT_EQ(c1, c0);

  Rng init(31), rng(1);
  Model m = create_model(c, init);
  PoseBatch bad;
  bad.motion = Tensor::zeros(Shape{2, 32, 72});
  bad.down_codes = IndexTensor(Shape{2, 3});
  const std::string e = error_of([&] { m.pose_vqvae->forward(bad, rng); });
  EXPECT_NE(e.find("do not match the motion"), std::string::npos) << e;
}

TEST(BadInput, ShapesAndLengths) {
  Rng rng(4);
  Model p = create_model(tiny("pose_vqvae"), rng);
  const std::string e = error_of([&] { p.pose_vqvae->forward(PoseBatch{Tensor::zeros(Shape{1, 12, 72})}, rng); });
  EXPECT_NE(e.find("multiple of the hop 8"), std::string::npos) << e;
  EXPECT_THROW(p.pose_vqvae->encode(Tensor::zeros(Shape{1, 16, 69})), Error);

  Model m = create_model(tiny("m2c"), rng);
  const std::string e2 = error_of([&] { m.m2c->extract_codes(Tensor::zeros(Shape{0, 438})); });
  EXPECT_NE(e2.find("T >= 1"), std::string::npos) << e2;
  EXPECT_THROW(m.m2c->forward(Tensor::zeros(Shape{1, 30, 400})), Error);
  EXPECT_EQ(m.m2c->extract_codes(Tensor::zeros(Shape{1, 438})).shape(), Shape({1, 2}));  // one frame is fine
  EXPECT_EQ(m.m2c->extract_codes(Tensor::zeros(Shape{77, 438})).shape(), Shape({77, 2}));

  Model g = create_model(tiny("smgpt"), rng);
  GptBatch b;
  b.x_up = b.x_down = b.y_up = b.y_down = IndexTensor(Shape{2, 6}, 1);
  b.music = Tensor::zeros(Shape{2, 4, 438});
  const std::string e3 = error_of([&] { g.smgpt->forward(b, rng); });
  EXPECT_NE(e3.find("music has 4 frames but the context has 6"), std::string::npos) << e3;
  b.x_up = b.x_down = b.y_up = b.y_down = IndexTensor(Shape{2, 7}, 1);
  b.music = Tensor::zeros(Shape{2, 7, 438});
  const std::string e4 = error_of([&] { g.smgpt->forward(b, rng); });
  EXPECT_NE(e4.find("block_size 6"), std::string::npos) << e4;
}

TEST(CodeUsage, PerplexityAndDeadCodes) {
  const CodeUsage u = code_usage(IndexTensor(Shape{4}, std::vector<int64_t>{0, 0, 1, 3}), 5);
  EXPECT_EQ(u.counts, (std::vector<int64_t>{2, 1, 0, 1, 0}));
  EXPECT_EQ(u.used, 3);
  EXPECT_EQ(u.dead, 2);
  const double h = -(0.5 * std::log(0.5) + 2 * 0.25 * std::log(0.25));
  EXPECT_NEAR(u.entropy, h, 1e-12);
  EXPECT_NEAR(u.perplexity, std::exp(h), 1e-12);
  EXPECT_NEAR(code_usage(IndexTensor(Shape{6}, std::vector<int64_t>{0, 1, 2, 0, 1, 2}), 3).perplexity, 3.0, 1e-12);
  EXPECT_THROW(code_usage(IndexTensor(Shape{1}, std::vector<int64_t>{7}), 5), Error);
}

TEST(KlAnnealing, LinearRampThenConstantAndTotal) {
  GptConfig c;  // 0 -> 1 over the first 10 % of the steps
  EXPECT_FLOAT_EQ(kl_weight(c, 0, 1000), 0.f);
  EXPECT_FLOAT_EQ(kl_weight(c, 50, 1000), 0.5f);
  EXPECT_FLOAT_EQ(kl_weight(c, 100, 1000), 1.f);
  EXPECT_FLOAT_EQ(kl_weight(c, 999, 1000), 1.f);
  c.kl_anneal_frac = 0.f;
  EXPECT_FLOAT_EQ(kl_weight(c, 0, 1000), 1.f);
  c.kl_anneal_frac = 0.5f;
  c.kl_max_weight = 2.f;
  EXPECT_FLOAT_EQ(kl_weight(c, 250, 1000), 1.f);

  // total = CE_up + CE_down + w_kl KL, for annealed weights
  Rng rng(6);
  ModelConfig mc = tiny("smgpt");
  mc.smgpt.res_sampling = true;
  mc.smgpt.music_entry = "codes";
  mc.smgpt.embd_pdrop = mc.smgpt.attn_pdrop = mc.smgpt.resid_pdrop = 0.f;
  Model g = create_model(mc, rng);
  GptBatch b;
  b.x_up = IndexTensor(Shape{1, 6}, std::vector<int64_t>{1, 2, 3, 4, 5, 6});
  b.x_down = b.y_up = b.y_down = b.x_up;
  b.music_codes = IndexTensor(Shape{1, 6, 2}, 3);
  b.eps = Tensor::randn(Shape{1, 6, 16}, rng);
  for (float w : {0.f, 0.25f, 1.f}) {
    const GptOutput o = g.smgpt->forward(b, rng, w);
    EXPECT_GE(o.losses.term("kl"), 0.0);
    EXPECT_NEAR(o.losses.term("total"), o.losses.term("ce_up") + o.losses.term("ce_down") + w * o.losses.term("kl"),
                1e-5);
  }
}

TEST(CodeNoise, ReplacesInputsAtTheRateAndShardsAgree) {
  GptConfig c;
  c.vocab_up = 512;
  c.vocab_down = 7;
  const int64_t B = 40, t = 28;
  auto make = [&](int64_t b0, int64_t n) {
    GptBatch b;
    std::vector<int64_t> up(n * t), down(n * t);
    for (int64_t i = 0; i < n * t; ++i) {
      up[i] = (b0 * t + i) % 512;
      down[i] = (b0 * t + i) % 7;
    }
    b.x_up = IndexTensor(Shape{n, t}, up);
    b.x_down = IndexTensor(Shape{n, t}, down);
    b.y_up = IndexTensor(Shape{n, t}, up);
    b.y_down = IndexTensor(Shape{n, t}, down);
    return b;
  };
  const GptBatch clean = make(0, B);
  GptBatch whole = make(0, B);
  add_code_noise(whole, 0.0, 77, c);  // p = 0 changes nothing
  for (int64_t i = 0; i < B * t; ++i) ASSERT_EQ(whole.x_up.data()[i], clean.x_up.data()[i]);

  add_code_noise(whole, 0.3, 77, c);
  int64_t changed_up = 0, out_of_range = 0;
  for (int64_t i = 0; i < B * t; ++i) {
    changed_up += whole.x_up.data()[i] != clean.x_up.data()[i];
    out_of_range += whole.x_down.data()[i] < 0 || whole.x_down.data()[i] >= 7;
    ASSERT_EQ(whole.y_up.data()[i], clean.y_up.data()[i]);  // targets are never touched
    ASSERT_EQ(whole.y_down.data()[i], clean.y_down.data()[i]);
  }
  EXPECT_EQ(out_of_range, 0);
  // 1120 draws at p = 0.3 (a random code equals the old one with p 1/512): 336 +- 15 expected
  EXPECT_NEAR(static_cast<double>(changed_up) / static_cast<double>(B * t), 0.3 * 511.0 / 512.0, 0.05);

  GptBatch other_key = make(0, B);
  add_code_noise(other_key, 0.3, 78, c);
  int64_t same = 0;
  for (int64_t i = 0; i < B * t; ++i) same += other_key.x_up.data()[i] == whole.x_up.data()[i];
  EXPECT_LT(same, B * t);  // the key is the step's: another step corrupts other codes

  // a shard (samples 10..24 of the 40) gets exactly the whole batch's replacements
  GptBatch shard = make(10, 15);
  shard.shard.sample0 = 10;
  shard.shard.global = B;
  shard.shard.owned = 15;
  add_code_noise(shard, 0.3, 77, c);
  for (int64_t i = 0; i < 15 * t; ++i) {
    ASSERT_EQ(shard.x_up.data()[i], whole.x_up.data()[10 * t + i]);
    ASSERT_EQ(shard.x_down.data()[i], whole.x_down.data()[10 * t + i]);
  }
  EXPECT_NE(error_of([&] { add_code_noise(whole, 1.0, 1, c); }).find("outside [0, 1)"), std::string::npos);
}

TEST(ResidualSampling, LogvarInitSetsTheStartingScaleOfZ) {
  // z_sd: the mean posterior sigma of a training forward; the log-variance biases set it at init
  // (the weights, N(0, 0.02) on inputs of that scale, move log sigma^2 by well under 1 %).
  Rng rng(12);
  ModelConfig mc = tiny("smgpt");
  mc.smgpt.res_sampling = true;
  mc.smgpt.music_entry = "codes";
  GptBatch b;
  b.x_up = IndexTensor(Shape{2, 5}, std::vector<int64_t>{1, 2, 3, 4, 5, 6, 7, 8, 9, 10});
  b.x_down = b.y_up = b.y_down = b.x_up;
  b.music_codes = IndexTensor(Shape{2, 5, 2}, 4);
  for (const float init : {0.f, static_cast<float>(2.0 * std::log(0.02))}) {
    mc.smgpt.z_logvar_init = init;
    Model g = create_model(mc, rng);
    const int C = mc.smgpt.n_embd;
    for (const nn::Linear* l : {&g.smgpt->samp_prior, &g.smgpt->samp_post}) {
      const std::vector<float> bias = l->bias.data().to_vector();
      for (int i = 0; i < 2 * C; ++i) ASSERT_EQ(bias[i], i < C ? 0.f : init) << i;
    }
    const GptOutput o = g.smgpt->forward(b, rng, 1.f);
    EXPECT_NEAR(o.losses.term("z_sd"), std::exp(0.5 * init), 0.01 * std::exp(0.5 * init)) << init;
  }
}

TEST(Sampling, GreedyAndTemperature) {
  Rng rng(8);
  const Tensor l = Tensor::from_vector(Shape{2, 3}, {0.f, 5.f, 1.f, 2.f, 0.f, 1.f});
  const IndexTensor g = sample_next(l, 0.f, rng);
  EXPECT_EQ(g.values(), (std::vector<int64_t>{1, 0}));
  std::vector<int> hist(3, 0);
  const Tensor flat = Tensor::zeros(Shape{1, 3});
  for (int i = 0; i < 3000; ++i) ++hist[sample_next(flat, 1.f, rng).data()[0]];
  for (int h : hist) EXPECT_NEAR(h, 1000, 120);
}

TEST(Generation, StepLogitsResidualSamplingDependsOnSeed) {
  Rng rng(9);
  ModelConfig mc = tiny("smgpt");
  mc.smgpt.res_sampling = true;
  Model g = create_model(mc, rng);
  // make the prior wide so z matters
  nn::init_normal_(g.smgpt->samp_prior.weight, 0.f, 0.5f, rng);
  g.eval();
  GptBatch b;
  b.x_up = b.x_down = IndexTensor(Shape{1, 3}, 2);
  b.music = Tensor::randn(Shape{1, 3, 438}, rng);
  Rng s1(1), s1b(1), s2(2);
  const StepLogits a = g.smgpt->step_logits(b, s1), a2 = g.smgpt->step_logits(b, s1b), c = g.smgpt->step_logits(b, s2);
  EXPECT_EQ(a.up.to_vector(), a2.up.to_vector());
  EXPECT_NE(a.up.to_vector(), c.up.to_vector());
  mc.smgpt.res_sampling = false;  // without it, the seed does not matter
  Model d = create_model(mc, rng);
  d.eval();
  Rng t1(1), t2(2);
  EXPECT_EQ(d.smgpt->step_logits(b, t1).up.to_vector(), d.smgpt->step_logits(b, t2).up.to_vector());
}

}  // namespace
}  // namespace m2c::models
