// Linear, Embedding, LayerNorm, Conv1d, ConvTranspose1d and Dropout: construction with PyTorch's
// default initialisation, forward through m2c::ops, and the named-parameter visitor.
#include "m2c/nn/layers.h"

#include "m2c/ops/ops.h"

namespace m2c::nn {

// ---- Linear ----
Linear::Linear(const LinearConfig& c, Rng& rng) : cfg(c) {
  M2C_CHECK(c.in_features > 0 && c.out_features > 0, "Linear: bad sizes in ", c.in_features,
            " out ", c.out_features);
  const float b = default_bound(c.in_features);
  weight = uniform_param({c.out_features, c.in_features}, b, rng);
  if (c.bias) bias = uniform_param({c.out_features}, b, rng);
}

Var Linear::forward(const Var& x) const {
  M2C_CHECK(x.ndim() >= 1 && x.dim(-1) == cfg.in_features, "Linear: input ", x.shape().str(),
            " does not end in in_features ", cfg.in_features);
  return ops::linear(x, weight, bias);
}

void Linear::visit_params(const ParamVisitor& v, std::string_view prefix) {
  v(join_name(prefix, "weight"), weight);
  if (bias.defined()) v(join_name(prefix, "bias"), bias);
}

// ---- Embedding ----
Embedding::Embedding(const EmbeddingConfig& c, Rng& rng) : cfg(c) {
  M2C_CHECK(c.num_embeddings > 0 && c.embedding_dim > 0, "Embedding: bad sizes ",
            c.num_embeddings, " x ", c.embedding_dim);
  weight = Var::param(Tensor::randn({c.num_embeddings, c.embedding_dim}, rng, 0.f, 1.f));
}

Var Embedding::forward(const IndexTensor& idx) const { return ops::embedding(weight, idx); }

void Embedding::visit_params(const ParamVisitor& v, std::string_view prefix) {
  v(join_name(prefix, "weight"), weight);
}

// ---- LayerNorm ----
LayerNorm::LayerNorm(const LayerNormConfig& c) : cfg(c) {
  M2C_CHECK(c.dim > 0, "LayerNorm: bad dim ", c.dim);
  if (c.affine) {
    weight = Var::param(Tensor::ones({c.dim}));
    bias = Var::param(Tensor::zeros({c.dim}));
  }
}

Var LayerNorm::forward(const Var& x) const {
  M2C_CHECK(x.ndim() >= 1 && x.dim(-1) == cfg.dim, "LayerNorm: input ", x.shape().str(),
            " does not end in dim ", cfg.dim);
  return ops::layer_norm(x, weight, bias, cfg.eps);
}

void LayerNorm::visit_params(const ParamVisitor& v, std::string_view prefix) {
  if (weight.defined()) v(join_name(prefix, "weight"), weight);
  if (bias.defined()) v(join_name(prefix, "bias"), bias);
}

// ---- Conv1d ----
Conv1d::Conv1d(const Conv1dConfig& c, Rng& rng) : cfg(c) {
  M2C_CHECK(c.in_channels > 0 && c.out_channels > 0 && c.kernel_size > 0, "Conv1d: bad sizes");
  const float b = default_bound(int64_t(c.in_channels) * c.kernel_size);
  weight = uniform_param({c.out_channels, c.in_channels, c.kernel_size}, b, rng);
  if (c.bias) bias = uniform_param({c.out_channels}, b, rng);
}

Var Conv1d::forward(const Var& x, ops::ConvLayout layout) const {
  const bool cnt = layout == ops::ConvLayout::kCNT;
  M2C_CHECK(x.ndim() == 3 && x.dim(cnt ? 0 : 1) == cfg.in_channels, "Conv1d: input ", x.shape().str(),
            cnt ? " is not (" : " is not (N, ", cfg.in_channels, cnt ? ", N, T)" : ", T)");
  return ops::conv1d(x, weight, bias, {cfg.stride, cfg.padding, cfg.dilation, layout});
}

void Conv1d::visit_params(const ParamVisitor& v, std::string_view prefix) {
  v(join_name(prefix, "weight"), weight);
  if (bias.defined()) v(join_name(prefix, "bias"), bias);
}

// ---- ConvTranspose1d ----
ConvTranspose1d::ConvTranspose1d(const ConvTranspose1dConfig& c, Rng& rng) : cfg(c) {
  M2C_CHECK(c.in_channels > 0 && c.out_channels > 0 && c.kernel_size > 0,
            "ConvTranspose1d: bad sizes");
  // PyTorch's _calculate_fan_in_and_fan_out takes fan_in from weight dim 1 (= out_channels).
  const float b = default_bound(int64_t(c.out_channels) * c.kernel_size);
  weight = uniform_param({c.in_channels, c.out_channels, c.kernel_size}, b, rng);
  if (c.bias) bias = uniform_param({c.out_channels}, b, rng);
}

Var ConvTranspose1d::forward(const Var& x, ops::ConvLayout layout) const {
  const bool cnt = layout == ops::ConvLayout::kCNT;
  M2C_CHECK(x.ndim() == 3 && x.dim(cnt ? 0 : 1) == cfg.in_channels, "ConvTranspose1d: input ",
            x.shape().str(), cnt ? " is not (" : " is not (N, ", cfg.in_channels, cnt ? ", N, T)" : ", T)");
  return ops::conv_transpose1d(x, weight, bias,
                               {cfg.stride, cfg.padding, cfg.output_padding, cfg.dilation, layout});
}

void ConvTranspose1d::visit_params(const ParamVisitor& v, std::string_view prefix) {
  v(join_name(prefix, "weight"), weight);
  if (bias.defined()) v(join_name(prefix, "bias"), bias);
}

// ---- Dropout ----
Dropout::Dropout(float p_) : p(p_) {
  M2C_CHECK(p_ >= 0.f && p_ < 1.f, "Dropout: p must be in [0, 1), got ", p_);
}

Var Dropout::forward(const Var& x, const ForwardCtx& ctx) const {
  if (!ctx.training || p == 0.f) return x;
  M2C_CHECK(ctx.rng, "Dropout: training with p ", p, " needs ForwardCtx::rng");
  // x is sample-major (dim 0 = batch): element 0 is element sample0 * numel / dim(0) of the batch.
  const int64_t per_sample = x.ndim() > 0 && x.dim(0) > 0 ? x.numel() / x.dim(0) : 0;
  return ops::dropout(x, p, *ctx.rng, true, static_cast<uint64_t>(ctx.sample0 * per_sample));
}

}  // namespace m2c::nn
