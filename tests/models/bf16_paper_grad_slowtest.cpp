// One training step of the paper-size models (Bailando's CrossCondGPT2, 87 M parameters; the
// SepVQVAE at width 512, 51.7 M) in bf16 against fp32, from the same weights, batch and dropout
// draws: all gradients together within a relative L2 of 2^-5 of the fp32 ones; each GPT
// parameter's within 2^-4, each VQ-VAE parameter's within 2^-2 (issue 18).
//
// Why these bounds: each product's inputs are rounded to bf16 (u = 2^-8), so one GEMM is off by
// about u sqrt(2/3) ~ 3e-3 relative in L2 for random-sign data (the worst case, 2u, when the
// terms do not cancel). A gradient goes through up to 2 x 12 blocks of such products, whose
// errors add roughly in quadrature, and through the softmax / LayerNorm Jacobians, which can
// amplify them a few times; 2^-5 = 3.1e-2 is 10x the one-GEMM figure. A parameter far down the
// chain may sit at a few times that, hence 2^-4 per GPT tensor. The VQ-VAE's decoders see the
// codebook vectors the encoder's output is nearest to: where bf16 moves an encoding across a
// boundary between two codes (a few per cent of the choices, counted below) the decoder input
// changes by a whole code, not by a rounding error, so its gradients may differ by more: 2^-2.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "m2c/models/registry.h"
#include "m2c/ops/ops.h"
#include "m2c/tensor/gemm.h"

namespace m2c::models {
namespace {

using tensor::IndexTensor;
using tensor::Precision;
using tensor::Shape;
using tensor::Tensor;

struct Grads {
  std::vector<std::string> names;
  std::vector<std::vector<float>> g;
  double loss = 0;
  std::vector<int64_t> codes;  // the VQ-VAE's code choices, up then down
};

Grads step(const ModelConfig& cfg, Precision p, int B, int T) {
  Rng init(11);
  Model m = create_model(cfg, init);
  m.train();
  Rng data(3), drop(5);
  const ops::PrecisionScope scope(p);
  ops::Bf16WeightCache wc;
  Losses l;
  std::vector<int64_t> codes;
  if (cfg.type == "smgpt") {
    const auto& g = cfg.smgpt;
    auto codes = [&](int v) {
      std::vector<int64_t> c(static_cast<size_t>(B * T));
      for (auto& e : c) e = static_cast<int64_t>(data.randint(static_cast<uint64_t>(v)));
      return IndexTensor(Shape{B, T}, c);
    };
    GptBatch gb;
    gb.x_up = codes(g.vocab_up);
    gb.x_down = codes(g.vocab_down);
    gb.y_up = codes(g.vocab_up);
    gb.y_down = codes(g.vocab_down);
    gb.music = Tensor::randn(Shape{B, T, g.n_music}, data);
    l = m.smgpt->forward(gb, drop).losses;
  } else {
    auto out = m.pose_vqvae->forward(PoseBatch{Tensor::randn(Shape{B, T, 72}, data)}, drop);
    l = out.losses;
    for (const IndexTensor* c : {&out.codes_up, &out.codes_down})
      codes.insert(codes.end(), c->data(), c->data() + c->numel());
  }
  l.total.backward();
  Grads r;
  r.loss = l.total.item();
  r.codes = codes;
  for (const auto& pr : m.params()) {
    if (!pr.var.grad().defined()) continue;
    r.names.push_back(pr.name);
    r.g.push_back(pr.var.grad().to_vector());
  }
  return r;
}

void compare(const char* what, const ModelConfig& cfg, int B, int T, double per_tensor) {
  if (!tensor::bf16_gemm_available()) GTEST_SKIP() << "no AVX512_BF16 on this CPU";
  const Grads a = step(cfg, Precision::fp32, B, T), b = step(cfg, Precision::bf16, B, T);
  ASSERT_EQ(a.names, b.names);
  std::vector<double> di(a.g.size(), 0), ri(a.g.size(), 0);
  double d2 = 0, r2 = 0;
  size_t n_all = 0;
  for (size_t i = 0; i < a.g.size(); ++i) {
    for (size_t j = 0; j < a.g[i].size(); ++j) {
      di[i] += std::pow(double(b.g[i][j]) - a.g[i][j], 2);
      ri[i] += double(a.g[i][j]) * a.g[i][j];
    }
    d2 += di[i];
    r2 += ri[i];
    n_all += a.g[i].size();
  }
  // A tensor whose gradient is 1000x below the model's per-element RMS is zero up to rounding
  // (e.g. attention's key bias: softmax ignores a shift shared by a row); its relative error
  // means nothing and it is counted in the total only.
  const double rms_all = std::sqrt(r2 / static_cast<double>(n_all));
  std::vector<std::pair<double, std::string>> rel;
  int skipped = 0;
  for (size_t i = 0; i < a.g.size(); ++i) {
    if (std::sqrt(ri[i] / static_cast<double>(a.g[i].size())) < 1e-3 * rms_all) {
      ++skipped;
      continue;
    }
    rel.emplace_back(std::sqrt(di[i] / ri[i]), a.names[i]);
    EXPECT_LE(rel.back().first, per_tensor) << what << " " << a.names[i];
  }
  std::sort(rel.rbegin(), rel.rend());
  const double all = std::sqrt(d2 / r2);
  std::printf("[bf16] %s: loss fp32 %.6f bf16 %.6f; gradient relative L2 %.2e over all %zu tensors "
              "(%d at rounding level left out of the per-tensor check); worst:",
              what, a.loss, b.loss, all, a.g.size(), skipped);
  for (size_t i = 0; i < std::min<size_t>(4, rel.size()); ++i)
    std::printf(" %s %.2e%s", rel[i].second.c_str(), rel[i].first, i + 1 < 4 ? "," : "");
  std::printf("\n");
  if (!a.codes.empty()) {
    ASSERT_EQ(a.codes.size(), b.codes.size());
    size_t flips = 0;
    for (size_t i = 0; i < a.codes.size(); ++i) flips += a.codes[i] != b.codes[i];
    std::printf("[bf16] %s: %zu of %zu code choices differ\n", what, flips, a.codes.size());
    EXPECT_LE(flips, a.codes.size() / 10) << what;
  }
  EXPECT_LE(all, std::ldexp(1.0, -5)) << what;
  EXPECT_GT(all, 1e-4) << what << ": bf16 gradients equal fp32's";
  EXPECT_NEAR(b.loss, a.loss, 1e-2 * std::fabs(a.loss)) << what;
}

TEST(Bf16PaperStep, GptFullGradientsNearFp32) {
  ModelConfig c;
  c.type = "smgpt";
  c.smgpt.n_layer_base = c.smgpt.n_layer_head = 6;
  c.smgpt.n_head = 12;
  c.smgpt.n_embd = 768;
  compare("CrossCondGPT2 (paper size)", c, 32, c.smgpt.block_size, std::ldexp(1.0, -4));
}

TEST(Bf16PaperStep, PoseVqvaeFullGradientsNearFp32) {
  ModelConfig c;
  c.type = "pose_vqvae";
  c.pose_vqvae.width = c.pose_vqvae.emb_width = 512;
  compare("SepVQVAE (paper size)", c, 32, 240, std::ldexp(1.0, -2));
}

}  // namespace
}  // namespace m2c::models
