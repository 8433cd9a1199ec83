// The basic layers (STYLE C9): plain structs with a Config (fields listed once, C10), named
// parameter members, forward() and visit_params(). Parameter names, layouts and default
// initialisations are PyTorch's (nn.Linear, nn.Embedding, nn.LayerNorm, nn.Conv1d,
// nn.ConvTranspose1d, nn.Dropout), so state dicts move between the two by name.
#pragma once

#include "m2c/nn/module.h"
#include "m2c/ops/ops.h"

namespace m2c::nn {

// ---- Linear: y = x W^T + b; weight (out, in), bias (out). ----
// Init: W, b ~ U(-1/sqrt(in), 1/sqrt(in)).
struct LinearConfig {
  int in_features = 1;
  int out_features = 1;
  bool bias = true;
  template <class V>
  void fields(V& v) {
    v(in_features, "in_features", "[1,inf)", "input width");
    v(out_features, "out_features", "[1,inf)", "output width");
    v(bias, "bias", "", "add a learned bias");
  }
};
struct Linear {
  LinearConfig cfg;
  Var weight, bias;  // bias undefined when !cfg.bias
  Linear() = default;
  Linear(const LinearConfig& c, Rng& rng);
  Linear(int in, int out, Rng& rng, bool bias = true) : Linear(LinearConfig{in, out, bias}, rng) {}
  // x (..., in) -> (..., out)
  Var forward(const Var& x) const;
  void visit_params(const ParamVisitor& v, std::string_view prefix);
};

// ---- Embedding: rows of weight (num, dim) by index. Init N(0, 1). ----
struct EmbeddingConfig {
  int num_embeddings = 1;
  int embedding_dim = 1;
  template <class V>
  void fields(V& v) {
    v(num_embeddings, "num_embeddings", "[1,inf)", "vocabulary size");
    v(embedding_dim, "embedding_dim", "[1,inf)", "width of a row");
  }
};
struct Embedding {
  EmbeddingConfig cfg;
  Var weight;
  Embedding() = default;
  Embedding(const EmbeddingConfig& c, Rng& rng);
  // idx (...) in [0, num) -> (..., dim)
  Var forward(const IndexTensor& idx) const;
  void visit_params(const ParamVisitor& v, std::string_view prefix);
};

// ---- LayerNorm over the last axis; weight, bias (dim). Init (1, 0). ----
struct LayerNormConfig {
  int dim = 1;
  float eps = 1e-5f;
  bool affine = true;
  template <class V>
  void fields(V& v) {
    v(dim, "dim", "[1,inf)", "normalised width (last axis)");
    v(eps, "eps", "(0,inf)", "added to the variance");
    v(affine, "affine", "", "learned scale and shift");
  }
};
struct LayerNorm {
  LayerNormConfig cfg;
  Var weight, bias;  // undefined when !affine
  LayerNorm() = default;
  explicit LayerNorm(const LayerNormConfig& c);
  explicit LayerNorm(int dim, float eps = 1e-5f) : LayerNorm(LayerNormConfig{dim, eps, true}) {}
  // x (..., dim) -> same
  Var forward(const Var& x) const;
  void visit_params(const ParamVisitor& v, std::string_view prefix);
};

// ---- Conv1d, NCT; weight (out, in, k), bias (out). Zero padding. ----
// Init: U(-1/sqrt(in k), 1/sqrt(in k)) for both.
struct Conv1dConfig {
  int in_channels = 1;
  int out_channels = 1;
  int kernel_size = 1;
  int stride = 1;
  int padding = 0;
  int dilation = 1;
  bool bias = true;
  template <class V>
  void fields(V& v) {
    v(in_channels, "in_channels", "[1,inf)", "input channels");
    v(out_channels, "out_channels", "[1,inf)", "output channels");
    v(kernel_size, "kernel_size", "[1,inf)", "taps");
    v(stride, "stride", "[1,inf)", "time stride");
    v(padding, "padding", "[0,inf)", "zeros added at each end of time");
    v(dilation, "dilation", "[1,inf)", "tap spacing");
    v(bias, "bias", "", "add a learned bias");
  }
};
struct Conv1d {
  Conv1dConfig cfg;
  Var weight, bias;
  Conv1d() = default;
  Conv1d(const Conv1dConfig& c, Rng& rng);
  // x (N, in, T) -> (N, out, (T + 2 pad - dil (k - 1) - 1) / stride + 1); with kCNT
  // x (in, N, T) -> (out, N, .) (ops::ConvLayout).
  Var forward(const Var& x, ops::ConvLayout layout = ops::ConvLayout::kNCT) const;
  void visit_params(const ParamVisitor& v, std::string_view prefix);
};

// ---- ConvTranspose1d, NCT; weight (in, out, k), bias (out). ----
// Init: PyTorch computes fan_in from weight.size(1) = out: U(-1/sqrt(out k), 1/sqrt(out k)).
struct ConvTranspose1dConfig {
  int in_channels = 1;
  int out_channels = 1;
  int kernel_size = 1;
  int stride = 1;
  int padding = 0;
  int output_padding = 0;
  int dilation = 1;
  bool bias = true;
  template <class V>
  void fields(V& v) {
    v(in_channels, "in_channels", "[1,inf)", "input channels");
    v(out_channels, "out_channels", "[1,inf)", "output channels");
    v(kernel_size, "kernel_size", "[1,inf)", "taps");
    v(stride, "stride", "[1,inf)", "time upsampling factor");
    v(padding, "padding", "[0,inf)", "dil (k - 1) - padding zeros of implicit input padding");
    v(output_padding, "output_padding", "[0,inf)", "extra output frames at the end");
    v(dilation, "dilation", "[1,inf)", "tap spacing");
    v(bias, "bias", "", "add a learned bias");
  }
};
struct ConvTranspose1d {
  ConvTranspose1dConfig cfg;
  Var weight, bias;
  ConvTranspose1d() = default;
  ConvTranspose1d(const ConvTranspose1dConfig& c, Rng& rng);
  // x (N, in, T) -> (N, out, (T - 1) stride - 2 pad + dil (k - 1) + output_padding + 1)
  // kCNT as Conv1d.
  Var forward(const Var& x, ops::ConvLayout layout = ops::ConvLayout::kNCT) const;
  void visit_params(const ParamVisitor& v, std::string_view prefix);
};

// ---- Dropout: inverted, identity in eval or at p == 0. No parameters. ----
struct Dropout {
  float p = 0.f;
  Dropout() = default;
  explicit Dropout(float p_);
  Var forward(const Var& x, const ForwardCtx& ctx) const;
  void visit_params(const ParamVisitor&, std::string_view) {}
};

}  // namespace m2c::nn
