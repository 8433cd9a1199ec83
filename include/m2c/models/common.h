// Pieces shared by the models of m2c (REFERENCE.md §2-§3, §6): the loss-terms record every
// model's forward returns, the 1-D ResNet stack of Bailando's encoders/decoders (Jukebox's
// Resnet1D: ReLU -> dilated k3 conv -> ReLU -> k1 conv, residual), the EMA k-means codebook with
// dead-code reset (Bailando's BottleneckBlock), and code-usage statistics.
//
// State-dict names (PyTorch's): ResConv1DBlock convs are "model.1" (k3, dilated) and "model.3"
// (k1); Resnet1D units are "model.<i>"; the EMA codebook is the buffer "k" (K, D). Its k_sum,
// k_elem and init flag are not parameters (Bailando does not save them) but are exported by
// ema_state() so a training checkpoint can store them under "state." names (bit-identical resume).
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "m2c/io/ndarray.h"
#include "m2c/nn/layers.h"

namespace m2c::models {

using autograd::Var;
using nn::ParamVisitor;
using tensor::IndexTensor;
using tensor::Shape;
using tensor::Tensor;

// What every model's forward returns: the scalar to backpropagate and every term for logging
// (name, value), "total" first. Terms are plain numbers (already detached).
struct Losses {
  Var total;
  std::vector<std::pair<std::string, double>> terms;
  // The value of a term; throws naming the known ones if absent.
  double term(const std::string& name) const;
  void add(const std::string& name, double v) { terms.emplace_back(name, v); }
};

// ---- Resnet1D (REFERENCE §2.2) ----
// x + conv3(relu(conv1(relu(x)))), conv1 = Conv1d(n_in -> n_state, k3, padding = dilation =
// d), conv3 = Conv1d(n_state -> n_in, k1). Names "model.1", "model.3".
struct ResConv1DBlock {
  nn::Conv1d conv1, conv3;
  ResConv1DBlock() = default;
  ResConv1DBlock(int n_in, int n_state, int dilation, Rng& rng);
  // x (N, C, T) -> (N, C, T), or (C, N, T) -> (C, N, T) with kCNT
  Var forward(const Var& x, ops::ConvLayout layout = ops::ConvLayout::kNCT) const;
  void visit_params(const ParamVisitor& v, std::string_view prefix);
};

// depth units with dilations growth^0, growth^1, ...; reverse (decoders) runs them largest
// first. n_state = int(m_conv * width). Units are "model.<i>".
struct Resnet1D {
  std::vector<ResConv1DBlock> blocks;
  Resnet1D() = default;
  Resnet1D(int width, int depth, int growth, float m_conv, bool reverse, Rng& rng);
  // x (N, C, T) -> (N, C, T), or (C, N, T) -> (C, N, T) with kCNT
  Var forward(const Var& x, ops::ConvLayout layout = ops::ConvLayout::kNCT) const;
  void visit_params(const ParamVisitor& v, std::string_view prefix);
};

// ---- data parallelism (train's MPI integration, issue #8) ----
// A batch that is one process's shard of a global batch: its B samples are the global samples
// [sample0, sample0 + B), of which the first `owned` are real (a process whose shard is empty runs
// one stand-in sample with owned = 0: it takes part in every collective, contributes nothing).
// allreduce_sum sums a buffer over the processes in place; every process calls it in the same
// order. global = 0: not sharded (the single-process path, unchanged bit for bit).
struct Shard {
  int64_t sample0 = 0;
  int64_t global = 0;
  int64_t owned = 0;
  std::function<void(std::span<double>)> allreduce_sum{};
  bool active() const { return global > 0; }
};

// ---- EMA codebook (REFERENCE §2.3, Bailando's BottleneckBlock) ----
struct EmaCodebookConfig {
  int k_bins = 512;
  int emb_width = 512;
  double mu = 0.99;  // double, as the reference's Python float: 1 - mu is formed in double
  float threshold = 1.0f;
};

class EmaCodebook {
 public:
  struct Result {
    IndexTensor codes;  // (N, T)
    Var z_q;            // (N, D, T), straight-through in training, detached in eval
    Var commit;         // ||sg(z_q) - z_e||^2 / numel
  };
  // Per-step statistics of the last training update (Bailando's quantiser metrics).
  struct Metrics {
    double entropy = 0, used_curr = 0, usage = 0, dk = 0, prenorm = 0, fit = 0;
  };

  EmaCodebook() = default;
  explicit EmaCodebook(const EmaCodebookConfig& c);

  // z_e (N, D, T). Training (requires rng): on the first call the codebook is initialised from
  // the batch (init_from); the codes are found with the current k, then the EMA update runs
  // (Bailando's order, so the outputs of a step use the codebook before its update).
  // With an active shard, z_e holds the shard's samples. Training: the first-batch rows, the
  // dead-code rows and the EMA sums/counts are those of the global batch (one allreduce per
  // step, plus one at initialisation), so every process ends with the codebook and statistics
  // the single-process run has (to float round-off in k_sum; counts are exact). In both modes
  // `last.prenorm` and `last.fit` are the global batch's (eval: one allreduce of 3 sums).
  Result forward(const Var& z_e, bool training, Rng* rng, const Shard* shard = nullptr);
  // Nearest codes of z_e (N, D, T) -> (N, T), no update.
  IndexTensor encode(const Tensor& z_e) const;
  // codes (N, T) -> k[codes] as (N, D, T).
  Tensor decode(const IndexTensor& codes) const;

  // One EMA step: x (M, D) rows, their codes (M), k_rand (K, D) the replacement rows for dead
  // codes. k_sum <- mu k_sum + (1 - mu) sum_x; k_elem <- mu k_elem + (1 - mu) count;
  // k = k_sum / k_elem where k_elem >= threshold, else k_rand.
  void ema_update(const Tensor& x, const IndexTensor& codes, const Tensor& k_rand);
  // Bailando's _tile + randperm: x tiled (with N(0, (0.01/sqrt D)^2) noise) if M < K, then the
  // first K rows of a random permutation. -> (K, D)
  Tensor random_rows(const Tensor& x, Rng& rng) const;
  // First-batch initialisation: k = random_rows(x), k_sum = k, k_elem = 1.
  void init_from(const Tensor& x, Rng& rng);
  // Marks a loaded codebook as initialised: k_sum = k, k_elem = 1 (Bailando's restore_k).
  void restore();
  bool initialised() const { return init_; }
  // random_rows of the global batch when x holds its rows [row0, row0 + owned) of rows_global:
  // draws what random_rows(global x) draws; writes the selected rows this process owns into
  // out (K, D) and zeros elsewhere, so the sum over processes is random_rows(global x).
  void random_rows_partial(const Tensor& x, int64_t row0, int64_t owned, int64_t rows_global, Rng& rng,
                           double* out) const;

  // "<prefix>k_sum" (K, D), "<prefix>k_elem" (K), "<prefix>init" (I64 scalar).
  void export_state(std::map<std::string, io::NdArray>& out, const std::string& prefix) const;
  // Reads the same names; throws naming a missing/mis-shaped one. Returns false if none present.
  bool import_state(const std::map<std::string, io::NdArray>& in, const std::string& prefix);

  void visit_params(const ParamVisitor& v, std::string_view prefix);

  EmaCodebookConfig cfg;
  Var k;  // (K, D) buffer (requires_grad false)
  Tensor k_sum, k_elem;
  Metrics last;

 private:
  // The EMA step from the batch's per-code sums (K, D) and counts (K) (see ema_update).
  void ema_apply(const float* sum_new, const float* cnt, const float* k_rand);
  bool init_ = false;
};

// ---- code-usage statistics ----
struct CodeUsage {
  std::vector<int64_t> counts;  // per code
  double entropy = 0;           // nats, of the usage distribution
  double perplexity = 0;        // exp(entropy): the effective number of codes in use
  int64_t used = 0, dead = 0;   // codes with count > 0 / == 0
};
// codes: any shape, values in [0, n_codes).
CodeUsage code_usage(const IndexTensor& codes, int n_codes);
// The usage of the global batch when codes (B, ...) are a data-parallel shard's: the counts of
// its first shard.owned samples, summed over the processes (one allreduce). An inactive shard:
// code_usage(codes, n_codes).
CodeUsage code_usage(const IndexTensor& codes, int n_codes, const Shard& shard);

// Layout helpers on plain Tensors: (N, T, C) <-> (N, C, T), and (N, T, C) -> (C, N, T).
Tensor ntc_to_nct(const Tensor& x);
Tensor nct_to_ntc(const Tensor& x);
Tensor ntc_to_cnt(const Tensor& x);

}  // namespace m2c::models
