// Motion GPT / SM-GPT: Bailando's CrossCondGPT2 (REFERENCE.md §3) with the M2C paper's music
// entries and residual sampling (REFERENCE §6 rows 5-8).
//
// Tokens of t steps (t <= block_size) in three streams [music | up | down] -> (B, 3t, C):
//   music entry "dense": cond_emb = Linear(n_music -> C) on the 7.5 fps features (Bailando);
//               "codes": code_emb1, code_emb2 = Embedding(n_codes, C) of the M2C codes, summed
//               (codes_combine "concat": code_proj Linear(2C -> C) on their concatenation)
//   residual sampling (optional): h = samp_enc(ẽ + tok_emb_up(x_up) + tok_emb_down(x_down)),
//               samp_enc = Linear(C,C) -> GELU -> Linear(C,C); prior samp_prior = Linear(C -> 2C)
//               -> (mu_p, logvar_p); posterior samp_post = Linear(2C -> 2C) on [h, tok_emb_up(y_up)
//               + tok_emb_down(y_down)] -> (mu_q, logvar_q); z = mu + exp(logvar / 2) eps (q in
//               training, p otherwise); the music stream becomes c = h + z; KL(q || p) summed over C,
//               averaged over B t.
//   + per-stream slices of pos_emb (1, 3 block, C) (zero init), embedding dropout,
//   gpt_base: n_layer_base pre-LN blocks; gpt_head: n_layer_head blocks, ln_f, head_up /
//   head_down (no bias) on the up positions [t, 2t) / down positions [2t, 3t). Mask: the causal
//   t x t mask tiled 3 x 3. Init: Linear/Embedding N(0, 0.02), biases 0, LayerNorm (1, 0).
// Loss: CE_up + CE_down (+ w_kl KL), each CE the mean over B t tokens.
//
// State-dict names: gpt_base.{tok_emb_up, tok_emb_down, pos_emb, cond_emb | code_emb1, code_emb2
// [, code_proj], samp_enc.{0,2}, samp_prior, samp_post, blocks.<i>.{ln1, ln2, attn.{key, query,
// value, proj, mask}, mlp.{0,2}}}, gpt_head.{blocks.<i>..., ln_f, head_up, head_down}. attn.mask
// is Bailando's (1, 1, block, block) tril buffer: saved and loaded, not used for compute.
#pragma once

#include "m2c/models/common.h"
#include "m2c/nn/module.h"
#include "m2c/nn/transformer.h"

namespace m2c::models {

struct GptConfig {
  int block_size = 29;
  int n_embd = 768;
  int n_head = 12;
  int n_layer_base = 6;
  int n_layer_head = 6;
  int vocab_up = 512;
  int vocab_down = 512;
  int n_music = 438;
  float embd_pdrop = 0.1f;
  float attn_pdrop = 0.1f;
  float resid_pdrop = 0.1f;
  std::string music_entry = "dense";
  int n_codes = 55;
  std::string codes_combine = "sum";
  bool res_sampling = false;
  float kl_max_weight = 1.0f;
  float kl_anneal_frac = 0.1f;
  float z_logvar_init = 0.f;
  template <class V>
  void fields(V& v) {
    v(block_size, "block_size", "[1,inf)", "steps per stream (Bailando: 29)");
    v(n_embd, "n_embd", "[1,inf)", "model width C");
    v(n_head, "n_head", "[1,inf)", "attention heads (C must be a multiple)");
    v(n_layer_base, "n_layer_base", "[0,inf)", "blocks in gpt_base");
    v(n_layer_head, "n_layer_head", "[0,inf)", "blocks in gpt_head");
    v(vocab_up, "vocab_up", "[1,inf)", "up pose codes");
    v(vocab_down, "vocab_down", "[1,inf)", "down pose codes");
    v(n_music, "n_music", "[1,inf)", "music feature width (dense entry)");
    v(embd_pdrop, "embd_pdrop", "[0,1)", "dropout after the embeddings");
    v(attn_pdrop, "attn_pdrop", "[0,1)", "dropout on the attention weights");
    v(resid_pdrop, "resid_pdrop", "[0,1)", "dropout on each residual branch");
    v(music_entry, "music_entry", "{dense,codes}", "dense: Linear(n_music -> C); codes: two Embedding(n_codes, C)");
    v(n_codes, "n_codes", "[1,inf)", "M2C codebook size (codes entry)");
    v(codes_combine, "codes_combine", "{sum,concat}", "how the two code embeddings combine");
    v(res_sampling, "res_sampling", "", "residual sampling: c = h + z, loss + w_kl KL(q || p)");
    v(kl_max_weight, "kl_max_weight", "[0,inf)", "final KL weight");
    v(kl_anneal_frac, "kl_anneal_frac", "[0,1]", "linear 0 -> max over this fraction of training steps");
    v(z_logvar_init, "z_logvar_init", "(-inf,inf)",
      "initial log sigma^2 of the prior and posterior of z (their log-variance biases; 0: sigma 1)");
  }
};

// The KL weight at `step` of `total_steps`: linear from 0 to kl_max_weight over the first
// kl_anneal_frac of the steps, then constant (kl_anneal_frac 0: constant from step 0).
float kl_weight(const GptConfig& c, int64_t step, int64_t total_steps);

// One batch. Training: x_* are the input codes, y_* the targets (both (B, t)). Generation:
// y_* undefined. music: dense (B, t, n_music) features, or codes (B, t, 2) M2C codes.
struct GptBatch {
  IndexTensor x_up, x_down;
  IndexTensor y_up, y_down;
  Tensor music;
  IndexTensor music_codes;
  Tensor eps;  // optional (B, t, C) reparameterisation noise; drawn from the rng if undefined
  // Data parallel: the batch is samples [sample0, sample0 + B) of a global batch; dropout
  // counters are offset and eps is drawn for the global batch (then sliced), so a shard sees the
  // random numbers the whole batch would.
  Shard shard{};
};

// Word dropout on the input codes (data.code_noise): each input up/down code of b, never a
// target, is replaced with probability p by a code drawn uniformly from [0, vocab). The draws are
// keyed by (key, global sample, stream, position), so a data-parallel shard (b.shard) replaces
// exactly the codes the whole batch would.
void add_code_noise(GptBatch& b, double p, uint64_t key, const GptConfig& c);

struct GptOutput {
  Losses losses;  // total, ce_up, ce_down (+ kl, w_kl)
  Var logits_up, logits_down;  // (B, t, V)
  Var kl;                      // undefined without residual sampling
};

struct StepLogits {
  Tensor up, down;  // (B, V): the logits at the last position
};

class CrossCondGpt : public nn::Module {
 public:
  CrossCondGpt() = default;
  CrossCondGpt(const GptConfig& c, Rng& rng);

  // Training/validation forward with targets; w_kl weights the KL term (see kl_weight()).
  GptOutput forward(const GptBatch& b, Rng& rng, float w_kl = 1.0f);
  // The sampling step: context (x_up, x_down, music of t <= block_size steps, no targets), eval
  // semantics (no dropout; z from the prior with eps from rng unless given) -> last logits.
  StepLogits step_logits(const GptBatch& ctx, Rng& rng) const;

  void visit_params(const ParamVisitor& v, std::string_view prefix = "");
  const GptConfig& config() const { return cfg_; }

  // Layers (public for tests and tools).
  nn::Embedding tok_emb_up, tok_emb_down, code_emb1, code_emb2;
  Var pos_emb;  // (1, 3 block, C)
  nn::Linear cond_emb, code_proj, samp_enc0, samp_enc2, samp_prior, samp_post;
  std::vector<nn::TransformerBlock> base_blocks, head_blocks;
  std::vector<Var> base_masks, head_masks;  // attn.mask buffers
  nn::LayerNorm ln_f;
  nn::Linear head_up, head_down;

 private:
  struct Features {
    Var x;   // (B, 3t, C) after gpt_base
    Var kl;  // scalar or undefined
    double z_sd = 0.0;  // mean standard deviation of the posterior's z (residual sampling)
  };
  Features base_forward(const GptBatch& b, const nn::ForwardCtx& ctx, bool posterior) const;
  void check_batch(const GptBatch& b, bool targets) const;
  GptConfig cfg_;
};

// Next token from last-position logits (B, V): greedy argmax (Bailando) when temperature <= 0,
// else a draw from softmax(logits / temperature). -> (B)
IndexTensor sample_next(const Tensor& logits, float temperature, Rng& rng);

}  // namespace m2c::models
