// Shared model pieces: loss-term lookup, Resnet1D, the EMA codebook (Bailando's BottleneckBlock
// semantics, REFERENCE §2.3) and code-usage statistics.
#include "m2c/models/common.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <numeric>

#include "m2c/base/error.h"
#include "m2c/ops/ops.h"

namespace m2c::models {

double Losses::term(const std::string& name) const {
  std::string known;
  for (const auto& [n, v] : terms) {
    if (n == name) return v;
    known += (known.empty() ? "" : ", ") + n;
  }
  M2C_FAIL("loss term '", name, "' not found; known: ", known);
}

// ---------------------------------------------------------------- Resnet1D

ResConv1DBlock::ResConv1DBlock(int n_in, int n_state, int dilation, Rng& rng) {
  conv1 = nn::Conv1d(nn::Conv1dConfig{n_in, n_state, 3, 1, dilation, dilation, true}, rng);
  conv3 = nn::Conv1d(nn::Conv1dConfig{n_state, n_in, 1, 1, 0, 1, true}, rng);
}

Var ResConv1DBlock::forward(const Var& x, ops::ConvLayout layout) const {
  return ops::add(x, conv3.forward(ops::relu(conv1.forward(ops::relu(x), layout)), layout));
}

void ResConv1DBlock::visit_params(const ParamVisitor& v, std::string_view prefix) {
  conv1.visit_params(v, nn::join_name(prefix, "model.1"));
  conv3.visit_params(v, nn::join_name(prefix, "model.3"));
}

Resnet1D::Resnet1D(int width, int depth, int growth, float m_conv, bool reverse, Rng& rng) {
  M2C_CHECK(depth >= 1 && growth >= 1, "Resnet1D: depth ", depth, " and growth ", growth, " must be >= 1");
  const int n_state = static_cast<int>(m_conv * static_cast<float>(width));
  M2C_CHECK(n_state >= 1, "Resnet1D: m_conv ", m_conv, " gives no channels for width ", width);
  int64_t dil = 1;
  for (int d = 0; d < depth; ++d, dil *= growth)
    blocks.emplace_back(width, n_state, static_cast<int>(dil), rng);
  if (reverse) std::reverse(blocks.begin(), blocks.end());
}

Var Resnet1D::forward(const Var& x, ops::ConvLayout layout) const {
  Var h = x;
  for (const auto& b : blocks) h = b.forward(h, layout);
  return h;
}

void Resnet1D::visit_params(const ParamVisitor& v, std::string_view prefix) {
  for (size_t i = 0; i < blocks.size(); ++i) blocks[i].visit_params(v, nn::index_name(prefix, "model", i));
}

// ---------------------------------------------------------------- EMA codebook

EmaCodebook::EmaCodebook(const EmaCodebookConfig& c) : cfg(c) {
  M2C_CHECK(c.k_bins >= 1 && c.emb_width >= 1, "EmaCodebook: k_bins ", c.k_bins, " and emb_width ",
            c.emb_width, " must be >= 1");
  k = Var(Tensor::zeros(Shape{c.k_bins, c.emb_width}), false);
  k_sum = Tensor::zeros(Shape{c.k_bins, c.emb_width});
  k_elem = Tensor::ones(Shape{c.k_bins});
}

void EmaCodebook::visit_params(const ParamVisitor& v, std::string_view prefix) {
  v(nn::join_name(prefix, "k"), k);
}

// (N, D, T) -> (N T, D) rows (time-major per sample, as Bailando's preprocess).
static Tensor rows_of(const Tensor& z) {
  M2C_CHECK(z.ndim() == 3, "EmaCodebook: z_e must be (N, D, T), got ", z.shape().str());
  return nct_to_ntc(z).reshape(Shape{z.dim(0) * z.dim(2), z.dim(1)});
}

Tensor EmaCodebook::random_rows(const Tensor& x, Rng& rng) const {
  const int64_t M = x.dim(0), D = x.dim(1), K = cfg.k_bins;
  M2C_CHECK(M >= 1 && D == cfg.emb_width, "EmaCodebook: rows ", x.shape().str(), " do not match width ",
            cfg.emb_width);
  Tensor y = x;
  if (M < K) {  // Bailando's _tile: repeat, then add N(0, (0.01 / sqrt D)^2)
    const int64_t reps = (K + M - 1) / M;
    y = Tensor::empty(Shape{reps * M, D});
    const double sd = 0.01 / std::sqrt(static_cast<double>(D));
    float* o = y.data();
    const float* s = x.data();
    for (int64_t r = 0; r < reps; ++r)
      for (int64_t i = 0; i < M * D; ++i) o[r * M * D + i] = s[i] + static_cast<float>(rng.normal() * sd);
  }
  const int64_t R = y.dim(0);
  std::vector<int64_t> perm(R);
  std::iota(perm.begin(), perm.end(), 0);
  for (int64_t i = 0; i < K; ++i) {  // the first K entries of a uniform random permutation
    const int64_t j = i + static_cast<int64_t>(rng.randint(static_cast<uint64_t>(R - i)));
    std::swap(perm[i], perm[j]);
  }
  Tensor out = Tensor::empty(Shape{K, D});
  for (int64_t i = 0; i < K; ++i) std::memcpy(out.data() + i * D, y.data() + perm[i] * D, D * sizeof(float));
  return out;
}

void EmaCodebook::init_from(const Tensor& x, Rng& rng) {
  k.data().copy_from(random_rows(x, rng));
  restore();
}

void EmaCodebook::random_rows_partial(const Tensor& x, int64_t row0, int64_t owned, int64_t rows_global,
                                      Rng& rng, double* out) const {
  const int64_t M = rows_global, D = cfg.emb_width, K = cfg.k_bins;
  M2C_CHECK(x.ndim() == 2 && x.dim(1) == D && M >= 1 && row0 >= 0 && owned >= 0 && owned <= x.dim(0) &&
                row0 + owned <= M,
            "EmaCodebook: shard rows ", x.shape().str(), " at ", row0, " (", owned, " owned) do not fit ", M,
            " global rows of width ", D);
  // The same draws, in the same order, as random_rows on the (M, D) global rows.
  std::vector<float> noise;
  int64_t R = M;
  if (M < K) {
    const int64_t reps = (K + M - 1) / M;
    R = reps * M;
    noise.resize(static_cast<size_t>(R * D));
    const double sd = 0.01 / std::sqrt(static_cast<double>(D));
    for (auto& v : noise) v = static_cast<float>(rng.normal() * sd);
  }
  std::vector<int64_t> perm(R);
  std::iota(perm.begin(), perm.end(), 0);
  for (int64_t i = 0; i < K; ++i) {
    const int64_t j = i + static_cast<int64_t>(rng.randint(static_cast<uint64_t>(R - i)));
    std::swap(perm[i], perm[j]);
  }
  const float* s = x.data();
  for (int64_t i = 0; i < K; ++i) {
    const int64_t g = perm[i] % M;  // the global row behind tiled row perm[i]
    double* o = out + i * D;
    if (g < row0 || g >= row0 + owned) {
      std::fill(o, o + D, 0.0);
      continue;
    }
    const float* row = s + (g - row0) * D;
    for (int64_t d = 0; d < D; ++d)
      o[d] = noise.empty() ? row[d] : static_cast<float>(row[d] + noise[perm[i] * D + d]);
  }
}

void EmaCodebook::restore() {
  k_sum = k.data().clone();
  k_elem = Tensor::ones(Shape{cfg.k_bins});
  init_ = true;
}

// Separate roundings for each product and the sum, as PyTorch's element-wise kernels do (no FMA
// contraction): k_elem >= 1 decides which codes are dead, so its last bit matters.
__attribute__((optimize("fp-contract=off"))) static void ema_mix(float* acc, const float* add, int64_t n,
                                                                  float mu, float one_minus_mu) {
  for (int64_t i = 0; i < n; ++i) {
    volatile float a = mu * acc[i];
    volatile float b = one_minus_mu * add[i];
    acc[i] = a + b;
  }
}

void EmaCodebook::ema_update(const Tensor& x, const IndexTensor& codes, const Tensor& k_rand) {
  const int64_t M = x.dim(0), D = cfg.emb_width, K = cfg.k_bins;
  M2C_CHECK(x.ndim() == 2 && x.dim(1) == D && codes.numel() == M, "EmaCodebook::ema_update: x ",
            x.shape().str(), " and codes ", codes.shape().str(), " do not match width ", D);
  M2C_CHECK(k_rand.numel() == K * D, "EmaCodebook::ema_update: k_rand ", k_rand.shape().str(),
            " is not (", K, ", ", D, ")");
  // sums and counts of the rows assigned to each code (k_bins, w) / (k_bins)
  std::vector<float> sum_new(K * D, 0.f), cnt(K, 0.f);
  const float* xs = x.data();
  for (int64_t i = 0; i < M; ++i) {
    const int64_t c = codes.data()[i];
    M2C_CHECK(c >= 0 && c < K, "EmaCodebook::ema_update: code ", c, " out of [0, ", K, ")");
    cnt[c] += 1.f;
    for (int64_t d = 0; d < D; ++d) sum_new[c * D + d] += xs[i * D + d];
  }
  ema_apply(sum_new.data(), cnt.data(), k_rand.data());
}

void EmaCodebook::ema_apply(const float* sum_new, const float* cnt, const float* kr) {
  const int64_t D = cfg.emb_width, K = cfg.k_bins;
  const float mu = static_cast<float>(cfg.mu), omu = static_cast<float>(1.0 - cfg.mu);
  ema_mix(k_sum.data(), sum_new, K * D, mu, omu);
  ema_mix(k_elem.data(), cnt, K, mu, omu);
  const Tensor old_k = k.data().clone();
  float* kk = k.data().data();
  const float* ks = k_sum.data();
  const float* ke = k_elem.data();
  double usage = 0, used_curr = 0, total = 0, entropy = 0, dk = 0;
  for (int64_t j = 0; j < K; ++j) {
    const bool alive = ke[j] >= cfg.threshold;
    usage += alive;
    for (int64_t d = 0; d < D; ++d) kk[j * D + d] = alive ? ks[j * D + d] / ke[j] : kr[j * D + d];
    used_curr += cnt[j] >= cfg.threshold;
    total += cnt[j];
  }
  for (int64_t j = 0; j < K; ++j) {
    const double p = cnt[j] / total;
    entropy -= p * std::log(p + 1e-8);
  }
  for (int64_t i = 0; i < K * D; ++i) dk += double(kk[i] - old_k.data()[i]) * (kk[i] - old_k.data()[i]);
  last.entropy = entropy;
  last.used_curr = used_curr;
  last.usage = usage;
  last.dk = std::sqrt(dk / double(K * D));
}

namespace {

// Over the first n rows (D wide) of x and their codewords q: st += {sum x, sum x^2, sum (x - q)^2}.
void add_moments(const float* x, const float* q, int64_t n, int64_t D, double* st) {
  for (int64_t i = 0; i < n * D; ++i) {
    const double v = x[i], e = x[i] - q[i];
    st[0] += v;
    st[1] += v * v;
    st[2] += e * e;
  }
}

// prenorm (std of every element) and fit (squared distance per row) from add_moments' sums
// over `rows` rows of D.
void set_batch_metrics(const double* st, int64_t rows, int64_t D, EmaCodebook::Metrics& m) {
  const double n = static_cast<double>(rows * D), mean = st[0] / n;
  m.prenorm = std::sqrt(std::max(0.0, st[1] - n * mean * mean) / n);
  m.fit = st[2] / static_cast<double>(rows);
}

}  // namespace

IndexTensor EmaCodebook::encode(const Tensor& z_e) const {
  const Tensor x = rows_of(z_e);
  M2C_CHECK(x.dim(1) == cfg.emb_width, "EmaCodebook: z_e ", z_e.shape().str(), " width is not ", cfg.emb_width);
  return ops::nearest_codes(x, k.data()).reshape(Shape{z_e.dim(0), z_e.dim(2)});
}

Tensor EmaCodebook::decode(const IndexTensor& codes) const {
  M2C_CHECK(codes.shape().size() == 2, "EmaCodebook::decode: codes must be (N, T), got ", codes.shape().str());
  const int64_t N = codes.shape()[0], T = codes.shape()[1], D = cfg.emb_width, K = cfg.k_bins;
  Tensor out = Tensor::empty(Shape{N, D, T});
  const float* kk = k.data().data();
  for (int64_t n = 0; n < N; ++n)
    for (int64_t t = 0; t < T; ++t) {
      const int64_t c = codes.data()[n * T + t];
      M2C_CHECK(c >= 0 && c < K, "EmaCodebook::decode: code ", c, " out of [0, ", K, ")");
      for (int64_t d = 0; d < D; ++d) out.data()[(n * D + d) * T + t] = kk[c * D + d];
    }
  return out;
}

EmaCodebook::Result EmaCodebook::forward(const Var& z_e, bool training, Rng* rng, const Shard* shard) {
  M2C_CHECK(z_e.ndim() == 3 && z_e.dim(1) == cfg.emb_width, "EmaCodebook: z_e ", z_e.shape().str(),
            " is not (N, ", cfg.emb_width, ", T)");
  const int64_t N = z_e.dim(0), D = z_e.dim(1), T = z_e.dim(2);
  const Var xt = ops::permute(z_e, {0, 2, 1});  // (N, T, D)
  const Tensor rows = xt.data().reshape(Shape{N * T, D});
  const bool sharded = shard && shard->active(), dp = training && sharded;
  const int64_t K = cfg.k_bins;
  if (sharded)
    M2C_CHECK(shard->allreduce_sum && shard->owned >= 0 && shard->owned <= N && shard->sample0 >= 0 &&
                  shard->sample0 + shard->owned <= shard->global,
              "EmaCodebook: shard of ", shard->owned, " samples at ", shard->sample0, " of ", shard->global,
              " does not fit a batch of ", N);
  const int64_t row0 = sharded ? shard->sample0 * T : 0, owned = sharded ? shard->owned * T : 0;
  if (training && !init_) {
    M2C_CHECK(rng, "EmaCodebook: training needs an Rng (codebook initialisation)");
    if (dp) {  // k = random_rows of the global first batch
      std::vector<double> kb(static_cast<size_t>(K * D));
      random_rows_partial(rows, row0, owned, shard->global * T, *rng, kb.data());
      shard->allreduce_sum(kb);
      float* kk = k.data().data();
      for (int64_t i = 0; i < K * D; ++i) kk[i] = static_cast<float>(kb[i]);
      restore();
    } else {
      init_from(rows, *rng);
    }
  }
  ops::VqResult vq = ops::vector_quantize(xt, k.data());
  Result r;
  r.codes = vq.codes.reshape(Shape{N, T});
  r.commit = ops::mse_loss(xt, vq.z_q.detach());
  if (!sharded) {  // metrics: prenorm and fit (mean min distance) of the batch
    const float* x = rows.data();
    double mean = 0, ss = 0, fit = 0;
    for (int64_t i = 0; i < N * T * D; ++i) mean += x[i];
    mean /= double(N * T * D);
    for (int64_t i = 0; i < N * T * D; ++i) ss += (x[i] - mean) * (x[i] - mean);
    const float* q = vq.z_q.data().data();
    for (int64_t i = 0; i < N * T * D; ++i) fit += double(x[i] - q[i]) * (x[i] - q[i]);
    last.prenorm = std::sqrt(ss) / std::sqrt(double(N * T * D));
    last.fit = fit / double(N * T);
  }
  if (training && dp) {
    r.z_q = ops::permute(vq.z_q, {0, 2, 1});
    M2C_CHECK(rng, "EmaCodebook: training needs an Rng (dead-code reset)");
    autograd::NoGradGuard ng;
    // One allreduce of [per-code sums (K, D) | counts (K) | dead-code rows (K, D) | add_moments'
    // sums] over the owned rows of every process.
    std::vector<double> buf(static_cast<size_t>(2 * K * D + K + 3), 0.0);
    double* sums = buf.data();
    double* cnt = sums + K * D;
    double* krand = cnt + K;
    double* st = krand + K * D;
    const float* x = rows.data();
    const float* q = vq.z_q.data().data();
    const int64_t* codes = vq.codes.data();
    for (int64_t i = 0; i < owned; ++i) {
      const int64_t c = codes[i];
      M2C_CHECK(c >= 0 && c < K, "EmaCodebook: code ", c, " out of [0, ", K, ")");
      cnt[c] += 1.0;
      for (int64_t d = 0; d < D; ++d) sums[c * D + d] += x[i * D + d];
    }
    add_moments(x, q, owned, D, st);
    random_rows_partial(rows, row0, owned, shard->global * T, *rng, krand);
    shard->allreduce_sum(buf);
    std::vector<float> sum_f(static_cast<size_t>(K * D)), cnt_f(static_cast<size_t>(K)),
        krand_f(static_cast<size_t>(K * D));
    for (int64_t i = 0; i < K * D; ++i) {
      sum_f[i] = static_cast<float>(sums[i]);
      krand_f[i] = static_cast<float>(krand[i]);
    }
    for (int64_t j = 0; j < K; ++j) cnt_f[j] = static_cast<float>(cnt[j]);
    set_batch_metrics(st, shard->global * T, D, last);
    ema_apply(sum_f.data(), cnt_f.data(), krand_f.data());
  } else if (training) {
    r.z_q = ops::permute(vq.z_q, {0, 2, 1});  // straight-through to the encoder
    M2C_CHECK(rng, "EmaCodebook: training needs an Rng (dead-code reset)");
    autograd::NoGradGuard ng;
    const Tensor k_rand = random_rows(rows, *rng);
    ema_update(rows, vq.codes.reshape(Shape{N * T}), k_rand);
  } else {
    r.z_q = Var(ntc_to_nct(vq.z_q.data()));
    if (sharded) {
      std::vector<double> st(3, 0.0);
      add_moments(rows.data(), vq.z_q.data().data(), owned, D, st.data());
      shard->allreduce_sum(st);
      set_batch_metrics(st.data(), shard->global * T, D, last);
    }
  }
  return r;
}

void EmaCodebook::export_state(std::map<std::string, io::NdArray>& out, const std::string& prefix) const {
  out[prefix + "k_sum"] = tensor::to_ndarray(k_sum);
  out[prefix + "k_elem"] = tensor::to_ndarray(k_elem);
  out[prefix + "init"] = tensor::to_ndarray(IndexTensor(Shape{}, init_ ? 1 : 0));
}

bool EmaCodebook::import_state(const std::map<std::string, io::NdArray>& in, const std::string& prefix) {
  const auto ks = in.find(prefix + "k_sum"), ke = in.find(prefix + "k_elem"), ki = in.find(prefix + "init");
  if (ks == in.end() && ke == in.end() && ki == in.end()) return false;
  M2C_CHECK(ks != in.end() && ke != in.end() && ki != in.end(), "EMA state '", prefix,
            "': needs k_sum, k_elem and init together");
  const Tensor s = tensor::from_ndarray(ks->second), e = tensor::from_ndarray(ke->second);
  M2C_CHECK(s.shape() == k_sum.shape() && e.shape() == k_elem.shape(), "EMA state '", prefix, "': k_sum ",
            s.shape().str(), " / k_elem ", e.shape().str(), " do not match the codebook ", k_sum.shape().str());
  k_sum = s.clone();
  k_elem = e.clone();
  init_ = ki->second.to_i64().at(0) != 0;
  return true;
}

// ---------------------------------------------------------------- statistics and layout

namespace {

// Counts of codes[0, n) into u.counts (n_codes entries).
void count_codes(const IndexTensor& codes, int64_t n, int n_codes, CodeUsage& u) {
  M2C_CHECK(n_codes >= 1, "code_usage: n_codes must be >= 1, got ", n_codes);
  u.counts.assign(n_codes, 0);
  for (int64_t i = 0; i < n; ++i) {
    const int64_t c = codes.data()[i];
    M2C_CHECK(c >= 0 && c < n_codes, "code_usage: code ", c, " out of [0, ", n_codes, ")");
    ++u.counts[c];
  }
}

// entropy, perplexity, used and dead from u.counts over n codes.
void usage_from_counts(int64_t total, CodeUsage& u) {
  const double n = static_cast<double>(total);
  for (int64_t c : u.counts) {
    if (c > 0) {
      ++u.used;
      const double p = c / n;
      u.entropy -= p * std::log(p);
    } else {
      ++u.dead;
    }
  }
  u.perplexity = std::exp(u.entropy);
}

}  // namespace

CodeUsage code_usage(const IndexTensor& codes, int n_codes) {
  CodeUsage u;
  count_codes(codes, codes.numel(), n_codes, u);
  usage_from_counts(codes.numel(), u);
  return u;
}

CodeUsage code_usage(const IndexTensor& codes, int n_codes, const Shard& shard) {
  if (!shard.active()) return code_usage(codes, n_codes);
  const int64_t B = codes.shape().empty() ? 0 : codes.shape()[0];
  M2C_CHECK(B > 0 && shard.allreduce_sum && shard.owned >= 0 && shard.owned <= B,
            "code_usage: shard of ", shard.owned, " samples does not fit codes ", codes.shape().str());
  const int64_t per = codes.numel() / B;
  CodeUsage u;
  count_codes(codes, shard.owned * per, n_codes, u);
  std::vector<double> cnt(u.counts.begin(), u.counts.end());
  shard.allreduce_sum(cnt);
  for (int c = 0; c < n_codes; ++c) u.counts[c] = static_cast<int64_t>(cnt[c]);
  usage_from_counts(shard.global * per, u);
  return u;
}

static Tensor swap_last2(const Tensor& x) {
  M2C_CHECK(x.ndim() == 3, "layout: expected a 3-d tensor, got ", x.shape().str());
  const int64_t N = x.dim(0), A = x.dim(1), B = x.dim(2);
  Tensor y = Tensor::empty(Shape{N, B, A});
  const float* s = x.data();
  float* d = y.data();
  for (int64_t n = 0; n < N; ++n)
    for (int64_t a = 0; a < A; ++a)
      for (int64_t b = 0; b < B; ++b) d[(n * B + b) * A + a] = s[(n * A + a) * B + b];
  return y;
}

Tensor ntc_to_nct(const Tensor& x) { return swap_last2(x); }
Tensor nct_to_ntc(const Tensor& x) { return swap_last2(x); }
Tensor ntc_to_cnt(const Tensor& x) {  // (N T, C) transposed
  M2C_CHECK(x.ndim() == 3, "layout: expected a 3-d tensor, got ", x.shape().str());
  const int64_t N = x.dim(0), T = x.dim(1), C = x.dim(2);
  return swap_last2(x.reshape(Shape{1, N * T, C})).reshape(Shape{C, N, T});
}

}  // namespace m2c::models
