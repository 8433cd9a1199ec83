// The M2C music VQ-VAE (REFERENCE §6): new-norm statistics, the time-preserving conv encoder
// with two 55-wide heads, two learned codebooks, the mirrored decoder, losses and code extraction.
#include "m2c/models/m2c_vqvae.h"

#include <cmath>

#include "m2c/base/error.h"
#include "m2c/ops/ops.h"

namespace m2c::models {

NormStats compute_norm_stats(const std::vector<Tensor>& songs, float min_std) {
  M2C_CHECK(!songs.empty(), "compute_norm_stats: no songs");
  const int64_t F = songs[0].dim(-1);
  std::vector<double> s(F, 0.0), ss(F, 0.0);
  int64_t n = 0;
  for (size_t i = 0; i < songs.size(); ++i) {
    const Tensor& x = songs[i];
    M2C_CHECK(x.ndim() == 2 && x.dim(1) == F, "compute_norm_stats: song ", i, " is ", x.shape().str(),
              ", expected (T, ", F, ")");
    const float* p = x.data();
    for (int64_t t = 0; t < x.dim(0); ++t)
      for (int64_t f = 0; f < F; ++f) s[f] += p[t * F + f];
    n += x.dim(0);
  }
  M2C_CHECK(n > 0, "compute_norm_stats: the songs have no frames");
  for (int64_t f = 0; f < F; ++f) s[f] /= double(n);
  for (const Tensor& x : songs) {  // two passes: numerically safe variance
    const float* p = x.data();
    for (int64_t t = 0; t < x.dim(0); ++t)
      for (int64_t f = 0; f < F; ++f) {
        const double d = p[t * F + f] - s[f];
        ss[f] += d * d;
      }
  }
  NormStats st{Tensor::empty(Shape{F}), Tensor::empty(Shape{F})};
  for (int64_t f = 0; f < F; ++f) {
    st.mean.data()[f] = static_cast<float>(s[f]);
    st.std.data()[f] = static_cast<float>(std::max(std::sqrt(ss[f] / double(n)), double(min_std)));
  }
  return st;
}

M2cVqvae::M2cVqvae(const M2cConfig& c, Rng& rng) : cfg_(c) {
  const int W = c.width, D = c.code_dim, F = c.n_feat;
  // Construction order = the state-dict order (encoder, codebooks, decoder).
  enc_in = nn::Conv1d(nn::Conv1dConfig{F, W, 3, 1, 1, 1, true}, rng);
  enc_res = Resnet1D(W, c.depth, c.dilation_growth_rate, c.m_conv, false, rng);
  head1 = nn::Conv1d(nn::Conv1dConfig{W, D, 3, 1, 1, 1, true}, rng);
  head2 = nn::Conv1d(nn::Conv1dConfig{W, D, 3, 1, 1, 1, true}, rng);
  const float b = 1.0f / static_cast<float>(c.n_codes);  // the usual VQ-VAE codebook init U(-1/K, 1/K)
  codebook1 = Var::param(Tensor::uniform(Shape{c.n_codes, D}, rng, -b, b));
  codebook2 = Var::param(Tensor::uniform(Shape{c.n_codes, D}, rng, -b, b));
  dec_in = nn::Conv1d(nn::Conv1dConfig{2 * D, W, 3, 1, 1, 1, true}, rng);
  dec_res = Resnet1D(W, c.depth, c.dilation_growth_rate, c.m_conv, true, rng);
  dec_out = nn::Conv1d(nn::Conv1dConfig{W, F, 3, 1, 1, 1, true}, rng);
  norm_mean = Var(Tensor::zeros(Shape{F}), false);
  norm_std = Var(Tensor::ones(Shape{F}), false);
}

void M2cVqvae::visit_params(const ParamVisitor& v, std::string_view prefix) {
  using nn::join_name;
  enc_in.visit_params(v, join_name(prefix, "encoder.model.0"));
  enc_res.visit_params(v, join_name(prefix, "encoder.model.1"));
  head1.visit_params(v, join_name(prefix, "encoder.head1"));
  head2.visit_params(v, join_name(prefix, "encoder.head2"));
  v(join_name(prefix, "codebook1.weight"), codebook1);
  v(join_name(prefix, "codebook2.weight"), codebook2);
  dec_in.visit_params(v, join_name(prefix, "decoder.model.0"));
  dec_res.visit_params(v, join_name(prefix, "decoder.model.1"));
  dec_out.visit_params(v, join_name(prefix, "decoder.model.2"));
  v(join_name(prefix, "norm.mean"), norm_mean);
  v(join_name(prefix, "norm.std"), norm_std);
}

void M2cVqvae::set_norm_stats(const NormStats& s) {
  M2C_CHECK(s.mean.numel() == cfg_.n_feat && s.std.numel() == cfg_.n_feat, "m2c: norm stats of ",
            s.mean.numel(), " / ", s.std.numel(), " dims, model has ", cfg_.n_feat);
  norm_mean.data().copy_from(s.mean);
  norm_std.data().copy_from(s.std);
}

Tensor M2cVqvae::normalise(const Tensor& music, const NormStats* stats) const {
  M2C_CHECK(music.defined() && music.ndim() >= 2 && music.dim(-1) == cfg_.n_feat, "m2c: music must be (..., T, ",
            cfg_.n_feat, "), got ", music.defined() ? music.shape().str() : std::string("undefined"));
  M2C_CHECK(music.dim(-2) >= 1, "m2c: music has no frames (", music.shape().str(), ")");
  Tensor out = music.clone();
  if (!cfg_.new_norm) return out;
  const float* mu = stats ? stats->mean.data() : norm_mean.data().data();
  const float* sd = stats ? stats->std.data() : norm_std.data().data();
  const int64_t F = cfg_.n_feat, R = music.numel() / F;
  float* p = out.data();
  for (int64_t r = 0; r < R; ++r)
    for (int64_t f = 0; f < F; ++f) p[r * F + f] = (p[r * F + f] - mu[f]) / sd[f];
  return out;
}

// h (D, B, T) in the encoder's kCNT layout; z_q comes back the same way.
M2cVqvae::Quantised M2cVqvae::quantise(const Var& h, const Var& cb) const {
  const int64_t B = h.dim(1), T = h.dim(2);
  const Var ht = ops::permute(h, {1, 2, 0});  // (B, T, D)
  ops::VqResult vq = ops::vector_quantize(ht, cb.data());
  const Var e = ops::embedding(cb, vq.codes);  // (B, T, D), gradient to the codebook
  Quantised q;
  q.codes = vq.codes;
  if (cfg_.vq_loss == "frame_sum") {
    const float inv = 1.0f / static_cast<float>(B * T);
    q.commit = ops::mul_scalar(ops::sum(ops::square(ops::sub(ht, e.detach()))), inv);
    q.codebook = ops::mul_scalar(ops::sum(ops::square(ops::sub(ht.detach(), e))), inv);
  } else {
    q.commit = ops::mse_loss(ht, e.detach());
    q.codebook = ops::mse_loss(ht.detach(), e);
  }
  q.z_q = ops::permute(vq.z_q, {2, 0, 1});
  return q;
}

M2cOutput M2cVqvae::forward(const Tensor& music, const Shard& shard) {
  M2C_CHECK(music.defined() && music.ndim() == 3, "m2c.forward: music must be (B, T, ", cfg_.n_feat,
            "), got ", music.defined() ? music.shape().str() : std::string("undefined"));
  // The convs run in (C, B, T) layout: a 30-frame window is too short for one GEMM per sample,
  // and this layout lets every GEMM span the batch in place (ops::ConvLayout).
  constexpr ops::ConvLayout kL = ops::ConvLayout::kCNT;
  const Var x(ntc_to_cnt(normalise(music)));  // (F, B, T)
  const Var h = enc_res.forward(enc_in.forward(x, kL), kL);
  const Quantised q1 = quantise(head1.forward(h, kL), codebook1);
  const Quantised q2 = quantise(head2.forward(h, kL), codebook2);
  const Var y = dec_out.forward(dec_res.forward(dec_in.forward(ops::concat({q1.z_q, q2.z_q}, 0), kL), kL), kL);
  const Var rec = cfg_.rec_loss == "mse" ? ops::mse_loss(y, x) : ops::l1_loss(y, x);
  const Var commit = ops::add(q1.commit, q2.commit), cbl = ops::add(q1.codebook, q2.codebook);
  const Var vq = ops::add(ops::mul_scalar(commit, cfg_.commit), ops::mul_scalar(cbl, cfg_.codebook));
  M2cOutput out;
  out.losses.total = ops::add(rec, ops::mul_scalar(vq, cfg_.alpha));
  out.losses.add("total", out.losses.total.item());
  out.losses.add("recons", rec.item());
  out.losses.add("commit", commit.item());
  out.losses.add("codebook", cbl.item());
  const CodeUsage u1 = code_usage(q1.codes, cfg_.n_codes, shard), u2 = code_usage(q2.codes, cfg_.n_codes, shard);
  out.losses.add("perplexity1", u1.perplexity);
  out.losses.add("perplexity2", u2.perplexity);
  out.losses.add("dead1", double(u1.dead));
  out.losses.add("dead2", double(u2.dead));
  out.recon = ops::permute(y, {1, 2, 0});
  out.codes1 = q1.codes;
  out.codes2 = q2.codes;
  return out;
}

IndexTensor M2cVqvae::extract_codes(const Tensor& song, const NormStats* stats) const {
  M2C_CHECK(song.defined() && song.ndim() == 2 && song.dim(1) == cfg_.n_feat && song.dim(0) >= 1,
            "m2c.extract_codes: song must be (T >= 1, ", cfg_.n_feat, "), got ",
            song.defined() ? song.shape().str() : std::string("undefined"));
  autograd::NoGradGuard ng;
  const int64_t T = song.dim(0);
  const Tensor xn = normalise(song, stats).reshape(Shape{1, T, cfg_.n_feat});
  const Var h = enc_res.forward(enc_in.forward(Var(ntc_to_nct(xn))));
  const IndexTensor c1 = ops::nearest_codes(nct_to_ntc(head1.forward(h).data()).reshape(Shape{T, cfg_.code_dim}),
                                            codebook1.data());
  const IndexTensor c2 = ops::nearest_codes(nct_to_ntc(head2.forward(h).data()).reshape(Shape{T, cfg_.code_dim}),
                                            codebook2.data());
  IndexTensor out(Shape{T, 2});
  for (int64_t t = 0; t < T; ++t) {
    out.data()[2 * t] = c1.data()[t];
    out.data()[2 * t + 1] = c2.data()[t];
  }
  return out;
}

}  // namespace m2c::models
