// CrossCondGPT2 (REFERENCE §3) with the SM-GPT music entries and residual sampling (§6): the
// three-stream embedding, per-stream position slices, base/head transformer stacks with the
// tiled block-causal mask, the up/down heads, CE + KL losses, and the sampling step.
#include "m2c/models/gpt.h"

#include <algorithm>
#include <cmath>

#include "m2c/base/error.h"
#include "m2c/base/rng.h"
#include "m2c/ops/ops.h"

namespace m2c::models {

float kl_weight(const GptConfig& c, int64_t step, int64_t total_steps) {
  M2C_CHECK(step >= 0 && total_steps >= 1, "kl_weight: step ", step, " / total ", total_steps, " invalid");
  const double ramp = static_cast<double>(c.kl_anneal_frac) * static_cast<double>(total_steps);
  if (ramp <= 0.0) return c.kl_max_weight;
  return static_cast<float>(c.kl_max_weight * std::min(1.0, static_cast<double>(step) / ramp));
}

void add_code_noise(GptBatch& b, double p, uint64_t key, const GptConfig& c) {
  M2C_CHECK(p >= 0.0 && p < 1.0, "add_code_noise: probability ", p, " outside [0, 1)");
  check_same_shape(b.x_up.shape(), b.x_down.shape(), "add_code_noise");
  M2C_CHECK(b.x_up.shape().size() == 2, "add_code_noise: x_up must be (B, t)");
  const int64_t B = b.x_up.shape()[0], t = b.x_up.shape()[1];
  const int64_t s0 = b.shard.active() ? b.shard.sample0 : 0;
  const uint64_t vocab[2] = {static_cast<uint64_t>(c.vocab_up), static_cast<uint64_t>(c.vocab_down)};
  int64_t* x[2] = {b.x_up.data(), b.x_down.data()};
  for (int k = 0; k < 2; ++k)
    for (int64_t i = 0; i < B; ++i)
      for (int64_t j = 0; j < t; ++j) {
        const auto n = static_cast<uint64_t>(((s0 + i) * 2 + k) * t + j);
        if (counter_uniform(key, 2 * n) >= p) continue;
        x[k][i * t + j] = static_cast<int64_t>(mix64(key ^ mix64(2 * n + 1)) % vocab[k]);
      }
}

static Var tril_mask(int bs) {
  Tensor m = Tensor::zeros(Shape{1, 1, bs, bs});
  for (int i = 0; i < bs; ++i)
    for (int j = 0; j <= i; ++j) m.data()[i * bs + j] = 1.f;
  return Var(m, false);
}

CrossCondGpt::CrossCondGpt(const GptConfig& c, Rng& rng) : cfg_(c) {
  M2C_CHECK(c.n_head >= 1 && c.n_embd % c.n_head == 0, "smgpt: n_embd ", c.n_embd,
            " is not a multiple of n_head ", c.n_head);
  const int C = c.n_embd;
  tok_emb_up = nn::Embedding(nn::EmbeddingConfig{c.vocab_up, C}, rng);
  tok_emb_down = nn::Embedding(nn::EmbeddingConfig{c.vocab_down, C}, rng);
  pos_emb = Var::param(Tensor::zeros(Shape{1, 3 * c.block_size, C}));
  if (c.music_entry == "dense") {
    cond_emb = nn::Linear(c.n_music, C, rng);
  } else {
    M2C_CHECK(c.music_entry == "codes", "smgpt: music_entry must be dense or codes, got '", c.music_entry, "'");
    code_emb1 = nn::Embedding(nn::EmbeddingConfig{c.n_codes, C}, rng);
    code_emb2 = nn::Embedding(nn::EmbeddingConfig{c.n_codes, C}, rng);
    if (c.codes_combine == "concat") code_proj = nn::Linear(2 * C, C, rng);
  }
  if (c.res_sampling) {
    samp_enc0 = nn::Linear(C, C, rng);
    samp_enc2 = nn::Linear(C, C, rng);
    samp_prior = nn::Linear(C, 2 * C, rng);
    samp_post = nn::Linear(2 * C, 2 * C, rng);
  }
  nn::TransformerBlockConfig bc;
  bc.n_embd = C;
  bc.n_head = c.n_head;
  bc.attn_pdrop = c.attn_pdrop;
  bc.resid_pdrop = c.resid_pdrop;
  for (int i = 0; i < c.n_layer_base; ++i) {
    base_blocks.emplace_back(bc, rng);
    base_masks.push_back(tril_mask(c.block_size));
  }
  for (int i = 0; i < c.n_layer_head; ++i) {
    head_blocks.emplace_back(bc, rng);
    head_masks.push_back(tril_mask(c.block_size));
  }
  ln_f = nn::LayerNorm(C);
  head_up = nn::Linear(C, c.vocab_up, rng, false);
  head_down = nn::Linear(C, c.vocab_down, rng, false);
  // Bailando's _init_weights: Linear/Embedding weights N(0, 0.02), biases 0; LayerNorm (1, 0).
  visit_params([&](const std::string& name, Var& p) {
    if (!p.requires_grad() || name == "gpt_base.pos_emb") return;
    const bool is_ln = name.find(".ln1.") != std::string::npos || name.find(".ln2.") != std::string::npos ||
                       name.find("ln_f.") != std::string::npos;
    if (is_ln) return;
    if (name.size() >= 5 && name.compare(name.size() - 5, 5, ".bias") == 0) {
      nn::init_constant_(p, 0.f);
    } else {
      nn::init_normal_(p, 0.f, 0.02f, rng);
    }
  });
  // With log-variance biases 0, z starts as N(0, 1) noise, about 1000x the samp_enc output h it is
  // added to (about 1e-3 per element at this init), so the music stream begins as noise;
  // z_logvar_init sets its starting scale.
  if (c.res_sampling && c.z_logvar_init != 0.f) {
    for (nn::Linear* l : {&samp_prior, &samp_post}) {
      float* b = l->bias.data().data();
      for (int i = C; i < 2 * C; ++i) b[i] = c.z_logvar_init;
    }
  }
}

void CrossCondGpt::visit_params(const ParamVisitor& v, std::string_view prefix) {
  using nn::join_name;
  const std::string base = join_name(prefix, "gpt_base"), head = join_name(prefix, "gpt_head");
  tok_emb_up.visit_params(v, join_name(base, "tok_emb_up"));
  tok_emb_down.visit_params(v, join_name(base, "tok_emb_down"));
  v(join_name(base, "pos_emb"), pos_emb);
  if (cfg_.music_entry == "dense") {
    cond_emb.visit_params(v, join_name(base, "cond_emb"));
  } else {
    code_emb1.visit_params(v, join_name(base, "code_emb1"));
    code_emb2.visit_params(v, join_name(base, "code_emb2"));
    if (cfg_.codes_combine == "concat") code_proj.visit_params(v, join_name(base, "code_proj"));
  }
  if (cfg_.res_sampling) {
    samp_enc0.visit_params(v, join_name(base, "samp_enc.0"));
    samp_enc2.visit_params(v, join_name(base, "samp_enc.2"));
    samp_prior.visit_params(v, join_name(base, "samp_prior"));
    samp_post.visit_params(v, join_name(base, "samp_post"));
  }
  for (size_t i = 0; i < base_blocks.size(); ++i) {
    const std::string p = nn::index_name(base, "blocks", i);
    base_blocks[i].visit_params(v, p);
    v(join_name(p, "attn.mask"), base_masks[i]);
  }
  for (size_t i = 0; i < head_blocks.size(); ++i) {
    const std::string p = nn::index_name(head, "blocks", i);
    head_blocks[i].visit_params(v, p);
    v(join_name(p, "attn.mask"), head_masks[i]);
  }
  ln_f.visit_params(v, join_name(head, "ln_f"));
  head_up.visit_params(v, join_name(head, "head_up"));
  head_down.visit_params(v, join_name(head, "head_down"));
}

static std::string shape_of(const IndexTensor& t) { return t.defined() ? t.shape().str() : "undefined"; }

void CrossCondGpt::check_batch(const GptBatch& b, bool targets) const {
  M2C_CHECK(b.x_up.defined() && b.x_down.defined() && b.x_up.shape().size() == 2 &&
                b.x_up.shape() == b.x_down.shape(),
            "smgpt: x_up ", shape_of(b.x_up), " and x_down ", shape_of(b.x_down), " must be equal (B, t)");
  const int64_t B = b.x_up.shape()[0], t = b.x_up.shape()[1];
  M2C_CHECK(t >= 1 && t <= cfg_.block_size, "smgpt: ", t, " token steps; need 1..block_size ", cfg_.block_size);
  if (cfg_.music_entry == "dense") {
    M2C_CHECK(b.music.defined() && b.music.ndim() == 3 && b.music.dim(0) == B && b.music.dim(2) == cfg_.n_music,
              "smgpt: music must be (", B, ", ", t, ", ", cfg_.n_music, ") features, got ",
              b.music.defined() ? b.music.shape().str() : std::string("undefined"));
    M2C_CHECK(b.music.dim(1) == t, "smgpt: music has ", b.music.dim(1), " frames but the context has ", t,
              " token steps (music shorter than the window?)");
  } else {
    M2C_CHECK(b.music_codes.defined() && b.music_codes.shape().size() == 3 && b.music_codes.shape()[0] == B &&
                  b.music_codes.shape()[2] == 2,
              "smgpt: music_codes must be (", B, ", ", t, ", 2) M2C codes, got ", shape_of(b.music_codes));
    M2C_CHECK(b.music_codes.shape()[1] == t, "smgpt: music has ", b.music_codes.shape()[1],
              " code frames but the context has ", t, " token steps (music shorter than the window?)");
  }
  if (targets) {
    M2C_CHECK(b.y_up.defined() && b.y_down.defined() && b.y_up.shape() == b.x_up.shape() &&
                  b.y_down.shape() == b.x_up.shape(),
              "smgpt: targets y_up ", shape_of(b.y_up), " / y_down ", shape_of(b.y_down), " must be ",
              b.x_up.shape().str());
  }
  if (b.eps.defined())
    M2C_CHECK(b.eps.shape() == Shape({B, t, cfg_.n_embd}), "smgpt: eps ", b.eps.shape().str(), " is not (", B,
              ", ", t, ", ", cfg_.n_embd, ")");
}

CrossCondGpt::Features CrossCondGpt::base_forward(const GptBatch& b, const nn::ForwardCtx& ctx,
                                                  bool posterior) const {
  const int64_t B = b.x_up.shape()[0], t = b.x_up.shape()[1], C = cfg_.n_embd, bs = cfg_.block_size;
  const Var eu = tok_emb_up.forward(b.x_up), ed = tok_emb_down.forward(b.x_down);  // (B, t, C)
  Var e;
  if (cfg_.music_entry == "dense") {
    e = cond_emb.forward(Var(b.music));
  } else {
    IndexTensor k1(Shape{B, t}), k2(Shape{B, t});
    for (int64_t i = 0; i < B * t; ++i) {
      k1.data()[i] = b.music_codes.data()[2 * i];
      k2.data()[i] = b.music_codes.data()[2 * i + 1];
    }
    const Var e1 = code_emb1.forward(k1), e2 = code_emb2.forward(k2);
    e = cfg_.codes_combine == "concat" ? code_proj.forward(ops::concat({e1, e2}, 2)) : ops::add(e1, e2);
  }
  Features f;
  if (cfg_.res_sampling) {
    const Var h = samp_enc2.forward(ops::gelu(samp_enc0.forward(ops::add(ops::add(e, eu), ed))));
    const Var pr = samp_prior.forward(h);
    const Var mu_p = ops::slice(pr, 2, 0, C), lv_p = ops::slice(pr, 2, C, 2 * C);
    Tensor eps = b.eps;
    if (!eps.defined()) {
      M2C_CHECK(ctx.rng, "smgpt: residual sampling needs an Rng");
      if (b.shard.active()) {  // the global batch's draws, this shard's rows
        M2C_CHECK(b.shard.sample0 >= 0 && b.shard.sample0 + B <= b.shard.global, "smgpt: shard of ", B,
                  " samples at ", b.shard.sample0, " exceeds the global batch ", b.shard.global);
        const Tensor all = Tensor::randn(Shape{b.shard.global, t, C}, *ctx.rng);
        eps = Tensor::from_data(Shape{B, t, C}, all.data() + b.shard.sample0 * t * C);
      } else {
        eps = Tensor::randn(Shape{B, t, C}, *ctx.rng);
      }
    }
    const Var ev(eps);
    Var z;
    if (posterior) {
      const Var yemb = ops::add(tok_emb_up.forward(b.y_up), tok_emb_down.forward(b.y_down));
      const Var po = samp_post.forward(ops::concat({h, yemb}, 2));
      const Var mu_q = ops::slice(po, 2, 0, C), lv_q = ops::slice(po, 2, C, 2 * C);
      z = ops::add(mu_q, ops::mul(ops::exp(ops::mul_scalar(lv_q, 0.5f)), ev));
      // KL(q || p) of diagonal Gaussians, summed over C, averaged over the B t positions
      const Var ratio = ops::div(ops::add(ops::exp(lv_q), ops::square(ops::sub(mu_q, mu_p))), ops::exp(lv_p));
      const Var kl = ops::mul_scalar(ops::add_scalar(ops::add(ops::sub(lv_p, lv_q), ratio), -1.f), 0.5f);
      f.kl = ops::mul_scalar(ops::sum(kl), 1.0f / static_cast<float>(B * t));
      const Tensor& lq = lv_q.data();
      double sd = 0.0;
      for (int64_t i = 0; i < lq.numel(); ++i) sd += std::exp(0.5 * static_cast<double>(lq.data()[i]));
      f.z_sd = sd / static_cast<double>(lq.numel());
    } else {
      z = ops::add(mu_p, ops::mul(ops::exp(ops::mul_scalar(lv_p, 0.5f)), ev));
    }
    e = ops::add(h, z);
  }
  const Var x = ops::concat({e, eu, ed}, 1);  // (B, 3t, C)
  const Var pos = ops::concat({ops::slice(pos_emb, 1, 0, t), ops::slice(pos_emb, 1, bs, bs + t),
                               ops::slice(pos_emb, 1, 2 * bs, 2 * bs + t)},
                              1);
  Var h = ops::add(x, pos);
  if (ctx.training && cfg_.embd_pdrop > 0.f) {
    M2C_CHECK(ctx.rng, "smgpt: training with dropout needs an Rng");
    h = ops::dropout(h, cfg_.embd_pdrop, *ctx.rng, true, static_cast<uint64_t>(ctx.sample0 * 3 * t * C));
  }
  const Tensor mask = ops::block_causal_mask(t, 3);
  for (const auto& blk : base_blocks) h = blk.forward(h, mask, ctx);
  for (const auto& blk : head_blocks) h = blk.forward(h, mask, ctx);
  f.x = ln_f.forward(h);
  return f;
}

GptOutput CrossCondGpt::forward(const GptBatch& b, Rng& rng, float w_kl) {
  check_batch(b, true);
  const int64_t t = b.x_up.shape()[1];
  nn::ForwardCtx ctx = this->ctx(rng);
  if (b.shard.active()) ctx.sample0 = b.shard.sample0;
  const Features f = base_forward(b, ctx, true);
  GptOutput out;
  out.logits_up = head_up.forward(ops::slice(f.x, 1, t, 2 * t));
  out.logits_down = head_down.forward(ops::slice(f.x, 1, 2 * t, 3 * t));
  const Var ce_up = ops::cross_entropy(out.logits_up, b.y_up);
  const Var ce_down = ops::cross_entropy(out.logits_down, b.y_down);
  Var total = ops::add(ce_up, ce_down);
  if (f.kl.defined()) {
    out.kl = f.kl;
    total = ops::add(total, ops::mul_scalar(f.kl, w_kl));
  }
  out.losses.total = total;
  out.losses.add("total", total.item());
  out.losses.add("ce_up", ce_up.item());
  out.losses.add("ce_down", ce_down.item());
  if (f.kl.defined()) {
    out.losses.add("kl", f.kl.item());
    out.losses.add("w_kl", w_kl);
    out.losses.add("z_sd", f.z_sd);
  }
  return out;
}

StepLogits CrossCondGpt::step_logits(const GptBatch& b, Rng& rng) const {
  check_batch(b, false);
  autograd::NoGradGuard ng;
  const int64_t B = b.x_up.shape()[0], t = b.x_up.shape()[1], C = cfg_.n_embd;
  const Features f = base_forward(b, nn::ForwardCtx{false, &rng}, false);
  const Var last_up = ops::reshape(ops::slice(f.x, 1, 2 * t - 1, 2 * t), Shape{B, C});
  const Var last_down = ops::reshape(ops::slice(f.x, 1, 3 * t - 1, 3 * t), Shape{B, C});
  return {head_up.forward(last_up).data(), head_down.forward(last_down).data()};
}

IndexTensor sample_next(const Tensor& logits, float temperature, Rng& rng) {
  M2C_CHECK(logits.defined() && logits.ndim() == 2, "sample_next: logits must be (B, V), got ",
            logits.defined() ? logits.shape().str() : std::string("undefined"));
  if (temperature <= 0.f) return ops::argmax_last(logits);
  const int64_t B = logits.dim(0), V = logits.dim(1);
  IndexTensor out(Shape{B});
  std::vector<double> p(V);
  for (int64_t b = 0; b < B; ++b) {
    const float* l = logits.data() + b * V;
    const float mx = *std::max_element(l, l + V);
    double s = 0;
    for (int64_t v = 0; v < V; ++v) s += (p[v] = std::exp((l[v] - mx) / temperature));
    double u = rng.uniform_double() * s;
    int64_t pick = V - 1;
    for (int64_t v = 0; v < V; ++v) {
      u -= p[v];
      if (u < 0) {
        pick = v;
        break;
      }
    }
    out.data()[b] = pick;
  }
  return out;
}

}  // namespace m2c::models
