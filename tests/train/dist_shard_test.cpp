// Data parallelism without MPI: a batch split into rank shards (dist::shard_range) and run shard by
// shard gives the random numbers and the gradient of the whole batch — dropout counters offset by
// the shard's first global sample (ops, nn attention), residual-sampling noise drawn for the
// global batch (SM-GPT), and the EMA codebook update of the global batch with 2 "ranks" as two
// threads joined by an in-process allreduce. The mpirun end-to-end runs are in dist_mpitest.cpp.
#include <gtest/gtest.h>

#include <barrier>
#include <cmath>
#include <thread>

#include "m2c/dist/comm.h"
#include "m2c/models/common.h"
#include "m2c/models/gpt.h"
#include "m2c/models/pose_vqvae.h"
#include "m2c/ops/ops.h"

namespace m2c::train {
namespace {

using autograd::Var;
using tensor::IndexTensor;
using tensor::Shape;
using tensor::Tensor;

Tensor rows_of(const Tensor& x, int64_t b0, int64_t b1) {  // samples [b0, b1) of (B, ...)
  const int64_t per = x.numel() / x.dim(0);
  Shape s = x.shape();
  s[0] = b1 - b0;
  return Tensor::from_data(s, x.data() + b0 * per);
}

TEST(DistShard, DropoutOfAShardEqualsTheRowsOfTheWholeBatch) {
  Rng rng(3);
  const Tensor x = Tensor::randn(Shape{5, 7, 9}, rng);
  const uint64_t key = 0x1234abcdull;
  const Tensor whole = ops::dropout(Var(x), 0.3f, key, true).data();
  for (int64_t b0 : {1, 3}) {
    const Tensor part = ops::dropout(Var(rows_of(x, b0, 5)), 0.3f, key, true, b0 * 7 * 9).data();
    const Tensor want = rows_of(whole, b0, 5);
    for (int64_t i = 0; i < part.numel(); ++i) ASSERT_EQ(part.data()[i], want.data()[i]) << b0 << " " << i;
  }
  // Without the offset the shard draws another mask (the test can fail).
  const Tensor wrong = ops::dropout(Var(rows_of(x, 3, 5)), 0.3f, key, true).data();
  const Tensor want = rows_of(whole, 3, 5);
  int differ = 0;
  for (int64_t i = 0; i < wrong.numel(); ++i) differ += wrong.data()[i] != want.data()[i];
  EXPECT_GT(differ, 0);
}

TEST(DistShard, AttentionDropoutOfAShardEqualsTheRowsOfTheWholeBatch) {
  Rng rng(4);
  const int64_t B = 4, T = 6, C = 8, H = 2;
  const Tensor q = Tensor::randn(Shape{B, T, C}, rng), k = Tensor::randn(Shape{B, T, C}, rng),
               v = Tensor::randn(Shape{B, T, C}, rng);
  ops::AttentionParams p;
  p.n_head = H;
  p.dropout_p = 0.25f;
  p.dropout_key = 99;
  const Tensor whole = ops::attention(Var(q), Var(k), Var(v), ops::block_causal_mask(3, 2), p).data();
  p.dropout_counter0 = static_cast<uint64_t>(2 * H * T * T);
  const Tensor part = ops::attention(Var(rows_of(q, 2, 4)), Var(rows_of(k, 2, 4)), Var(rows_of(v, 2, 4)),
                                     ops::block_causal_mask(3, 2), p)
                          .data();
  const Tensor want = rows_of(whole, 2, 4);
  for (int64_t i = 0; i < part.numel(); ++i) ASSERT_EQ(part.data()[i], want.data()[i]) << i;
}

std::vector<float> grads_of(const std::function<void(const nn::ParamVisitor&)>& visit) {
  std::vector<float> g;
  visit([&](const std::string&, Var& p) {
    if (!p.requires_grad() || !p.grad().defined()) return;
    g.insert(g.end(), p.grad().data(), p.grad().data() + p.grad().numel());
  });
  return g;
}

double max_abs_diff(const std::vector<float>& a, const std::vector<float>& b, double* scale) {
  EXPECT_EQ(a.size(), b.size());
  double worst = 0;
  *scale = 0;
  for (size_t i = 0; i < a.size() && i < b.size(); ++i) {
    worst = std::max(worst, std::fabs(double(a[i]) - b[i]));
    *scale = std::max(*scale, std::fabs(double(b[i])));
  }
  return worst;
}

// SM-GPT (codes entry, residual sampling, every dropout on): the shards' weighted losses and
// summed gradients equal the whole batch's; the Rng ends in the same state.
TEST(DistShard, SmGptShardsSumToTheWholeBatch) {
  models::GptConfig c;
  c.block_size = 6;
  c.n_embd = 16;
  c.n_head = 2;
  c.n_layer_base = 1;
  c.n_layer_head = 1;
  c.vocab_up = c.vocab_down = 11;
  c.music_entry = "codes";
  c.n_codes = 7;
  c.res_sampling = true;
  Rng init(1);
  models::CrossCondGpt m(c, init);
  m.train();
  const int64_t B = 5, t = 6;
  Rng data(2);
  std::vector<int64_t> xu(B * t), xd(B * t), yu(B * t), yd(B * t), mc(B * t * 2);
  for (auto* v : {&xu, &xd, &yu, &yd})
    for (auto& e : *v) e = static_cast<int64_t>(data.randint(11));
  for (auto& e : mc) e = static_cast<int64_t>(data.randint(7));
  auto batch = [&](int64_t b0, int64_t b1) {
    const int64_t n = b1 - b0;
    auto sl = [&](const std::vector<int64_t>& v, int64_t per) {
      return std::vector<int64_t>(v.begin() + b0 * per, v.begin() + b1 * per);
    };
    models::GptBatch g;
    g.x_up = IndexTensor(Shape{n, t}, sl(xu, t));
    g.x_down = IndexTensor(Shape{n, t}, sl(xd, t));
    g.y_up = IndexTensor(Shape{n, t}, sl(yu, t));
    g.y_down = IndexTensor(Shape{n, t}, sl(yd, t));
    g.music_codes = IndexTensor(Shape{n, t, 2}, sl(mc, 2 * t));
    return g;
  };
  auto grads = [&] {
    std::vector<float> g;
    m.visit_params([&](const std::string&, Var& p) {
      if (!p.requires_grad()) return;
      ASSERT_TRUE(p.grad().defined());
      g.insert(g.end(), p.grad().data(), p.grad().data() + p.grad().numel());
    });
    return g;
  };
  auto zero = [&] { m.visit_params([](const std::string&, Var& p) { p.zero_grad(); }); };

  Rng r_whole(77);
  const models::GptOutput whole = m.forward(batch(0, B), r_whole, 0.7f);
  whole.losses.total.backward();
  const std::vector<float> g_whole = grads();
  const uint64_t after_whole = r_whole.next_u64();

  for (int ranks : {2, 3}) {
    zero();
    double loss = 0;
    for (int r = 0; r < ranks; ++r) {
      const dist::Range s = dist::shard_range(B, r, ranks);
      models::GptBatch g = batch(s.begin, s.end);
      g.shard.sample0 = s.begin;
      g.shard.global = B;
      g.shard.owned = s.size();
      Rng rr(77);
      const models::GptOutput o = m.forward(g, rr, 0.7f);
      const float w = static_cast<float>(s.size()) / static_cast<float>(B);
      ops::mul_scalar(o.losses.total, w).backward();
      loss += w * o.losses.total.item();
      EXPECT_EQ(rr.next_u64(), after_whole) << "rank " << r << " of " << ranks;
    }
    const double l0 = whole.losses.total.item();
    EXPECT_NEAR(loss, l0, 2e-6 * std::fabs(l0)) << ranks << " ranks";
    const std::vector<float> g = grads();
    ASSERT_EQ(g.size(), g_whole.size());
    double worst = 0, gmax = 0;
    for (size_t i = 0; i < g.size(); ++i) {
      worst = std::max(worst, std::fabs(double(g[i]) - g_whole[i]));
      gmax = std::max(gmax, std::fabs(double(g_whole[i])));
    }
    std::printf("[dist] smgpt %d shards vs whole batch: loss rel %.3g, grad %.3g of max |grad|\n", ranks,
                std::fabs(loss - l0) / std::fabs(l0), worst / gmax);
    EXPECT_LE(worst, 1e-6 * gmax) << ranks << " ranks: max |grad diff| " << worst << " of max |grad| " << gmax;
  }
  // Unsharded shards (no offsets, local noise) do not reproduce the batch (the test can fail).
  zero();
  Rng r1(77);
  const models::GptOutput bad = m.forward(batch(3, B), r1, 0.7f);
  Rng r2(77);
  models::GptBatch good_b = batch(3, B);
  good_b.shard = {3, B, 2, {}};
  const models::GptOutput good = m.forward(good_b, r2, 0.7f);
  EXPECT_NE(bad.losses.total.item(), good.losses.total.item());
}

// Two threads = two ranks; allreduce = sum of both buffers, rank 0's first (the same on both).
class ThreadAllreduce {
 public:
  std::function<void(std::span<double>)> for_rank(int r) {
    return [this, r](std::span<double> b) {
      slot_[r].assign(b.begin(), b.end());
      sync_.arrive_and_wait();
      for (size_t i = 0; i < b.size(); ++i) b[i] = slot_[0][i] + slot_[1][i];
      sync_.arrive_and_wait();
    };
  }

 private:
  std::barrier<> sync_{2};
  std::vector<double> slot_[2];
};

TEST(DistShard, EmaCodebookOfTwoShardsIsTheWholeBatchUpdate) {
  // K = 12 codes; step 0 has 5 x 2 = 10 global rows < K (tiled init with noise), later steps 5 x 4.
  models::EmaCodebookConfig cfg{12, 3, 0.9, 1.0f};
  const int64_t B = 5, D = 3;
  Rng data(8);
  std::vector<Tensor> z;
  for (int s = 0; s < 4; ++s) z.push_back(Tensor::randn(Shape{B, D, s == 0 ? 2 : 4}, data));
  models::EmaCodebook whole(cfg);
  Rng rw(5);
  std::vector<IndexTensor> codes_whole;
  for (const auto& zs : z) codes_whole.push_back(whole.forward(Var(zs), true, &rw).codes);

  models::EmaCodebook part[2] = {models::EmaCodebook(cfg), models::EmaCodebook(cfg)};
  std::vector<IndexTensor> codes_part[2];
  uint64_t rng_after[2] = {0, 0};
  ThreadAllreduce ar;
  auto run = [&](int r) {
    Rng rr(5);
    const dist::Range s = dist::shard_range(B, r, 2);
    models::Shard sh{s.begin, B, s.size(), ar.for_rank(r)};
    for (const auto& zs : z) codes_part[r].push_back(part[r].forward(Var(rows_of(zs, s.begin, s.end)), true, &rr, &sh).codes);
    rng_after[r] = rr.next_u64();
  };
  std::thread t1(run, 1);
  run(0);
  t1.join();
  EXPECT_EQ(rng_after[0], rw.next_u64());
  EXPECT_EQ(rng_after[1], rng_after[0]);
  double worst = 0;
  for (int r = 0; r < 2; ++r) {
    const dist::Range s = dist::shard_range(B, r, 2);
    for (size_t st = 0; st < z.size(); ++st) {
      const int64_t T = z[st].dim(2);
      for (int64_t i = 0; i < s.size() * T; ++i)
        ASSERT_EQ(codes_part[r][st].data()[i], codes_whole[st].data()[s.begin * T + i]) << r << " " << st;
    }
    for (int64_t j = 0; j < cfg.k_bins; ++j) ASSERT_EQ(part[r].k_elem.data()[j], whole.k_elem.data()[j]) << j;
    for (int64_t i = 0; i < cfg.k_bins * D; ++i) {
      worst = std::max(worst, double(std::fabs(part[r].k.data().data()[i] - whole.k.data().data()[i])));
      worst = std::max(worst, double(std::fabs(part[r].k_sum.data()[i] - whole.k_sum.data()[i])));
    }
    EXPECT_EQ(part[r].last.usage, whole.last.usage);
    EXPECT_NEAR(part[r].last.entropy, whole.last.entropy, 1e-12);
    EXPECT_NEAR(part[r].last.prenorm, whole.last.prenorm, 1e-6 * whole.last.prenorm);
  }
  std::printf("[dist] EMA codebook 2 shards vs whole batch, 4 steps: max |k|,|k_sum| diff %.3g\n", worst);
  EXPECT_LE(worst, 1e-6) << "max |k - k_whole|, |k_sum - k_sum_whole|";
  // The shards' codebooks are the same bits on both ranks.
  for (int64_t i = 0; i < cfg.k_bins * D; ++i) ASSERT_EQ(part[0].k.data().data()[i], part[1].k.data().data()[i]);
  // Dead codes were reset from the global rows at least once (whole.last.usage < K at step 0).
  EXPECT_GT(whole.last.dk, 0.0);
}

// The pose VQ-VAE, one training forward/backward per step from the same weights: 2 shards (two
// threads, each a replica, joined by the allreduce of the EMA statistics) give the whole batch's
// loss, gradients, codes and EMA codebooks. Step 0 initialises the codebooks from the tiled
// global rows (40 rows < 64 codes), later steps reset dead codes from them.
TEST(DistShard, PoseVqvaeShardsGiveTheWholeBatchStep) {
  models::PoseVqvaeConfig c;
  c.width = 16;
  c.emb_width = 16;
  c.l_bins = 64;
  c.depth = 1;
  const int64_t B = 5, T = 64;
  auto make = [&] {
    Rng init(3);
    models::PoseVqvae m(c, init);
    m.train();
    return m;
  };
  models::PoseVqvae whole = make();
  models::PoseVqvae rep[2] = {make(), make()};
  Rng rw(9), rr[2] = {Rng(9), Rng(9)};
  Rng data(4);
  ThreadAllreduce ar;
  double worst_g = 0, worst_loss = 0, worst_k = 0;
  for (int step = 0; step < 3; ++step) {
    const Tensor x = Tensor::randn(Shape{B, T, 72}, data, 0.f, 0.3f);
    whole.visit_params([](const std::string&, Var& p) { p.zero_grad(); });
    const models::PoseVqvaeOutput ow = whole.forward({x}, rw);
    ow.losses.total.backward();
    const std::vector<float> gw = grads_of([&](const nn::ParamVisitor& v) { whole.visit_params(v); });
    double loss[2] = {0, 0};
    std::vector<float> g[2];
    models::PoseVqvaeOutput out[2];
    auto run = [&](int r) {
      const dist::Range s = dist::shard_range(B, r, 2);
      rep[r].visit_params([](const std::string&, Var& p) { p.zero_grad(); });
      models::PoseBatch pb{rows_of(x, s.begin, s.end), models::Shard{s.begin, B, s.size(), ar.for_rank(r)}};
      out[r] = rep[r].forward(pb, rr[r]);
      const float w = static_cast<float>(s.size()) / static_cast<float>(B);
      ops::mul_scalar(out[r].losses.total, w).backward();
      loss[r] = w * out[r].losses.total.item();
      g[r] = grads_of([&](const nn::ParamVisitor& v) { rep[r].visit_params(v); });
    };
    std::thread t1(run, 1);
    run(0);
    t1.join();
    const double l0 = ow.losses.total.item();
    worst_loss = std::max(worst_loss, std::fabs(loss[0] + loss[1] - l0) / std::fabs(l0));
    for (size_t i = 0; i < g[0].size(); ++i) g[0][i] += g[1][i];
    double scale = 0;
    worst_g = std::max(worst_g, max_abs_diff(g[0], gw, &scale) / scale);
    for (int r = 0; r < 2; ++r) {
      const dist::Range s = dist::shard_range(B, r, 2);
      const int64_t L = out[r].codes_up.shape()[1];
      for (int64_t i = 0; i < s.size() * L; ++i) {
        ASSERT_EQ(out[r].codes_up.data()[i], ow.codes_up.data()[s.begin * L + i]) << step << " " << i;
        ASSERT_EQ(out[r].codes_down.data()[i], ow.codes_down.data()[s.begin * L + i]) << step << " " << i;
      }
      for (bool up : {true, false}) {
        const auto& kw = whole.half(up).bottleneck;
        const auto& kr = rep[r].half(up).bottleneck;
        for (int64_t j = 0; j < c.l_bins; ++j) ASSERT_EQ(kr.k_elem.data()[j], kw.k_elem.data()[j]) << step;
        for (int64_t i = 0; i < kw.k.numel(); ++i)
          worst_k = std::max(worst_k, double(std::fabs(kr.k.data().data()[i] - kw.k.data().data()[i])));
        EXPECT_EQ(kr.last.usage, kw.last.usage);
      }
    }
  }
  std::printf("[dist] pose_vqvae 2 shards vs whole batch, 3 steps: loss rel %.3g, grad %.3g of max |grad|, "
              "codebook %.3g\n", worst_loss, worst_g, worst_k);
  EXPECT_LE(worst_loss, 1e-6);
  EXPECT_LE(worst_g, 1e-6);
  EXPECT_LE(worst_k, 1e-6);
}

}  // namespace
}  // namespace m2c::train
