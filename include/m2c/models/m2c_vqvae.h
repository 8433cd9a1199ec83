// M2C: the music VQ-VAE of the paper (REFERENCE.md §6, defaults table rows 1-4). No official
// code exists; every open choice is a config field whose default is the §6 default.
//
//   m (B, T, 438) raw 7.5 fps features -> new norm (x - mean) / std (stored with the model)
//   encoder: Conv1d(438 -> W, k3) -> Resnet1D(W, depth 3, dilations 1,3,9) -> two heads
//            Conv1d(W -> 55, k3): h¹, h² (B, 55, T); time is kept (stride 1, padding 1)
//   two learned codebooks C¹, C² (55 x 55); nearest entry per frame -> codes k¹_t, k²_t
//   decoder: Conv1d(110 -> W, k3) -> Resnet1D(9,3,1) -> Conv1d(W -> 438, k3)
//   L = L_rec(m̂, norm(m)) + alpha (w_commit L_commit + w_codebook L_codebook)
//   L_commit = mean_t ||h_t - sg e_k||², L_codebook = mean_t ||sg h_t - e_k||² (paper eq. 3-4,
//   summed over both codebooks; vq_loss "mean" divides by the width too, F.mse_loss style).
// Fully convolutional over time: code extraction works for a whole song of any length >= 1.
//
// State-dict names (m2c's): encoder.model.0, encoder.model.1.model.<i>.model.{1,3},
// encoder.head1, encoder.head2, codebook1.weight, codebook2.weight, decoder.model.0,
// decoder.model.1.model.<i>.model.{1,3}, decoder.model.2, norm.mean, norm.std (buffers).
#pragma once

#include "m2c/models/common.h"
#include "m2c/nn/module.h"

namespace m2c::models {

struct M2cConfig {
  int n_feat = 438;
  int width = 512;
  int depth = 3;
  int dilation_growth_rate = 3;
  float m_conv = 1.0f;
  int code_dim = 55;
  int n_codes = 55;
  int window = 30;
  std::string rec_loss = "l1";
  std::string vq_loss = "frame_sum";
  float alpha = 1.0f;
  float commit = 1.0f;
  float codebook = 1.0f;
  bool new_norm = true;
  std::string norm_stats = "train";
  float norm_min_std = 1e-6f;
  template <class V>
  void fields(V& v) {
    v(n_feat, "n_feat", "[1,inf)", "music feature width (438 = Bailando's)");
    v(width, "width", "[1,inf)", "conv width W");
    v(depth, "depth", "[1,inf)", "residual units of the Resnet1D");
    v(dilation_growth_rate, "dilation_growth_rate", "[1,inf)", "dilation of unit i = rate^i");
    v(m_conv, "m_conv", "(0,inf)", "inner width factor of a residual unit");
    v(code_dim, "code_dim", "[1,inf)", "width of each head and code (paper: 55)");
    v(n_codes, "n_codes", "[2,inf)", "entries per codebook K (paper: 55)");
    v(window, "window", "[1,inf)", "training window in 7.5 fps frames (paper: 30)");
    v(rec_loss, "rec_loss", "{l1,mse}", "reconstruction loss");
    v(vq_loss, "vq_loss", "{frame_sum,mean}",
      "frame_sum: mean over frames of the squared L2 norm (paper eq. 3-4); mean: per element");
    v(alpha, "alpha", "[0,inf)", "weight of the VQ terms (paper's alpha)");
    v(commit, "commit", "[0,inf)", "weight of L_commit inside alpha (0.25 = the usual VQ-VAE beta)");
    v(codebook, "codebook", "[0,inf)", "weight of L_codebook inside alpha");
    v(new_norm, "new_norm", "", "z-score each feature dimension (paper eq. 1)");
    v(norm_stats, "norm_stats", "{train,split}",
      "train: statistics of the train split for every split; split: each split its own");
    v(norm_min_std, "norm_min_std", "(0,inf)", "floor of a dimension's std (constant dims)");
  }
};

// Per-dimension mean and std (ddof 0) over every frame of every song, in double.
struct NormStats {
  Tensor mean, std;  // (n_feat)
};
// songs: (T_i, n_feat) each. std is floored at min_std.
NormStats compute_norm_stats(const std::vector<Tensor>& songs, float min_std = 1e-6f);

struct M2cOutput {
  Losses losses;       // total, recons, commit, codebook, perplexity1/2, dead1/2
  Var recon;           // (B, T, n_feat) in normalised space
  IndexTensor codes1, codes2;  // (B, T)
};

class M2cVqvae : public nn::Module {
 public:
  M2cVqvae() = default;
  M2cVqvae(const M2cConfig& c, Rng& rng);

  // music (B, T, n_feat) raw features, T >= 1. With an active shard (music holds a data-parallel
  // shard of the batch), perplexity and dead are the global batch's (code_usage of the shard).
  M2cOutput forward(const Tensor& music, const Shard& shard = {});
  // A whole song (T, n_feat), T >= 1 -> codes (T, 2) = [k¹, k²] per frame. `stats` overrides
  // the stored statistics (norm_stats "split": the song's own split's statistics).
  IndexTensor extract_codes(const Tensor& song, const NormStats* stats = nullptr) const;
  // (B, T, n_feat) raw -> normalised (identity when !new_norm).
  Tensor normalise(const Tensor& music, const NormStats* stats = nullptr) const;

  void set_norm_stats(const NormStats& s);
  NormStats norm_stats() const { return {norm_mean.data(), norm_std.data()}; }

  void visit_params(const ParamVisitor& v, std::string_view prefix = "");
  const M2cConfig& config() const { return cfg_; }

  // Layers (public for tests and tools).
  nn::Conv1d enc_in, head1, head2, dec_in, dec_out;
  Resnet1D enc_res, dec_res;
  Var codebook1, codebook2;  // (K, D)
  Var norm_mean, norm_std;   // (n_feat) buffers

 private:
  struct Quantised {
    IndexTensor codes;
    Var z_q;  // (B, D, T)
    Var commit, codebook;
  };
  Quantised quantise(const Var& h, const Var& cb) const;
  M2cConfig cfg_;
};

}  // namespace m2c::models
