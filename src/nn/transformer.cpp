// Bailando's pre-LN transformer block: multi-head self-attention with a caller-given additive
// mask, GELU MLP, dropouts; PyTorch state-dict names (see transformer.h).
#include "m2c/nn/transformer.h"

#include "m2c/ops/ops.h"

namespace m2c::nn {

SelfAttention::SelfAttention(const TransformerBlockConfig& c, Rng& rng) : cfg(c) {
  M2C_CHECK(c.n_head > 0 && c.n_embd % c.n_head == 0, "SelfAttention: n_embd ", c.n_embd,
            " is not a multiple of n_head ", c.n_head);
  // Construction order = PyTorch's module order (key, query, value, proj).
  key = Linear(c.n_embd, c.n_embd, rng);
  query = Linear(c.n_embd, c.n_embd, rng);
  value = Linear(c.n_embd, c.n_embd, rng);
  proj = Linear(c.n_embd, c.n_embd, rng);
  resid_drop = Dropout(c.resid_pdrop);
}

Var SelfAttention::forward(const Var& x, const Tensor& mask, const ForwardCtx& ctx) const {
  M2C_CHECK(x.ndim() == 3 && x.dim(2) == cfg.n_embd, "SelfAttention: input ", x.shape().str(),
            " is not (B, T, ", cfg.n_embd, ")");
  const Var q = query.forward(x), k = key.forward(x), v = value.forward(x);
  ops::AttentionParams ap;
  ap.n_head = cfg.n_head;
  if (ctx.training && cfg.attn_pdrop > 0.f) {
    M2C_CHECK(ctx.rng, "SelfAttention: training with attn_pdrop needs ForwardCtx::rng");
    ap.dropout_p = cfg.attn_pdrop;
    ap.dropout_key = ctx.rng->next_u64();
    ap.dropout_counter0 = static_cast<uint64_t>(ctx.sample0 * cfg.n_head * x.dim(1) * x.dim(1));
  }
  const Var y = ops::attention(q, k, v, mask, ap);
  return resid_drop.forward(proj.forward(y), ctx);
}

void SelfAttention::visit_params(const ParamVisitor& v, std::string_view prefix) {
  key.visit_params(v, join_name(prefix, "key"));
  query.visit_params(v, join_name(prefix, "query"));
  value.visit_params(v, join_name(prefix, "value"));
  proj.visit_params(v, join_name(prefix, "proj"));
}

TransformerBlock::TransformerBlock(const TransformerBlockConfig& c, Rng& rng)
    : cfg(c), ln1(c.n_embd, c.ln_eps), ln2(c.n_embd, c.ln_eps), attn(c, rng) {
  mlp0 = Linear(c.n_embd, 4 * c.n_embd, rng);
  mlp2 = Linear(4 * c.n_embd, c.n_embd, rng);
  mlp_drop = Dropout(c.resid_pdrop);
}

Var TransformerBlock::forward(const Var& x, const Tensor& mask, const ForwardCtx& ctx) const {
  const Var h = ops::add(x, attn.forward(ln1.forward(x), mask, ctx));
  const Var z = mlp0.forward(ln2.forward(h));
  const Var m = mlp_drop.forward(ops::gelu_linear(z, mlp2.weight, mlp2.bias), ctx);  // mlp2(gelu(z))
  return ops::add(h, m);
}

void TransformerBlock::visit_params(const ParamVisitor& v, std::string_view prefix) {
  ln1.visit_params(v, join_name(prefix, "ln1"));
  ln2.visit_params(v, join_name(prefix, "ln2"));
  attn.visit_params(v, join_name(prefix, "attn"));
  mlp0.visit_params(v, join_name(prefix, "mlp.0"));
  mlp2.visit_params(v, join_name(prefix, "mlp.2"));
}

}  // namespace m2c::nn
