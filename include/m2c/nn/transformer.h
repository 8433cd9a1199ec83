// Bailando's pre-LN transformer block (REFERENCE.md §3.1), with PyTorch's state-dict names:
//   ln1, attn.{query, key, value, proj} (Linear(C, C) with bias), ln2, mlp.0 (Linear(C, 4C)),
//   GELU (exact erf), mlp.2 (Linear(4C, C)), dropout after mlp.2 (mlp.3, no params).
//   x = x + attn(ln1(x), mask);  x = x + drop(mlp.2(gelu(mlp.0(ln2(x)))))
// attn: softmax(q k^T / sqrt(C / H) + mask) with attention dropout, then proj and residual
// dropout. The mask is given by the caller: an additive float (T, T) tensor (0 keeps, -inf
// drops), e.g. ops::block_causal_mask(t, 3) for the 3 x 3 tiled block-causal GPT mask.
// Bailando's state dict also holds an `attn.mask` buffer; it is not a parameter here (loaders
// pass NameCheckOptions::ignore suffixes or the models layer adds it as a buffer).
#pragma once

#include "m2c/nn/layers.h"

namespace m2c::nn {

struct TransformerBlockConfig {
  int n_embd = 768;
  int n_head = 12;
  float attn_pdrop = 0.1f;
  float resid_pdrop = 0.1f;
  float ln_eps = 1e-5f;
  template <class V>
  void fields(V& v) {
    v(n_embd, "n_embd", "[1,inf)", "model width C (a multiple of n_head)");
    v(n_head, "n_head", "[1,inf)", "attention heads");
    v(attn_pdrop, "attn_pdrop", "[0,1)", "dropout on the attention weights");
    v(resid_pdrop, "resid_pdrop", "[0,1)", "dropout on each residual branch output");
    v(ln_eps, "ln_eps", "(0,inf)", "LayerNorm epsilon");
  }
};

struct SelfAttention {
  TransformerBlockConfig cfg;
  Linear key, query, value, proj;
  Dropout resid_drop;
  SelfAttention() = default;
  SelfAttention(const TransformerBlockConfig& c, Rng& rng);
  // x (B, T, C), mask (T, T) additive or undefined -> (B, T, C)
  Var forward(const Var& x, const Tensor& mask, const ForwardCtx& ctx) const;
  void visit_params(const ParamVisitor& v, std::string_view prefix);
};

struct TransformerBlock {
  TransformerBlockConfig cfg;
  LayerNorm ln1, ln2;
  SelfAttention attn;
  Linear mlp0, mlp2;  // "mlp.0", "mlp.2"
  Dropout mlp_drop;   // "mlp.3"
  TransformerBlock() = default;
  TransformerBlock(const TransformerBlockConfig& c, Rng& rng);
  // x (B, T, C), mask (T, T) additive or undefined -> (B, T, C)
  Var forward(const Var& x, const Tensor& mask, const ForwardCtx& ctx) const;
  void visit_params(const ParamVisitor& v, std::string_view prefix);
};

}  // namespace m2c::nn
