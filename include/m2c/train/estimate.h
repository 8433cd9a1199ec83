// `m2c train --estimate`: a few timed training steps of a run config, projected to the whole
// run (steps, wall time at this thread count, peak memory, checkpoint disk). Nothing is written.
// With the config's data present the steps are the task's own (its batches, frozen models and
// all); without it (e.g. the paper configs on a machine without AIST++) they run on random
// batches of the configured shapes and the epoch size is `items` (default: the AIST++ train
// split's, as the README's paper-scale table states it).
#pragma once

#include <cstdint>
#include <string>

#include "m2c/base/rng.h"
#include "m2c/io/config.h"
#include "m2c/models/registry.h"
#include "m2c/train/run.h"

namespace m2c::train {

struct EstimateOptions {
  int warmup = 2;     // untimed steps first
  int steps = 5;      // timed steps (the median is used)
  int64_t items = 0;  // train items per epoch when the data is absent (0: the AIST++ default)
};

struct RunEstimate {
  std::string type, precision;
  bool real_data = false;  // the steps used the config's own data
  std::string data_note;   // why not, and the assumed epoch size
  int threads = 1;
  int64_t items = 0, steps_per_epoch = 0, total_steps = 0;
  double ms_per_step = 0;           // median of the timed steps
  double wall_seconds = 0;          // total_steps x ms_per_step (validation and writes not counted)
  double peak_rss_bytes = 0;        // of this process after the steps
  double checkpoint_bytes = 0;      // one checkpoint file (weights + Adam moments)
  int64_t checkpoint_files = 0;     // checkpoint.safetensors + the kept checkpoint_e<N>
  int64_t params = 0, frozen_params = 0;
  io::Json json() const;
  std::string text() const;  // the lines `m2c train --estimate` prints
};

// A training step's inputs of random values in a model's shapes: B samples of T steps (the
// GPT: tokens, codes uniform over each vocabulary, dense music N(0, 1) or M2C code pairs; the
// pose VQ-VAE and M2C: frames of N(0, 1) joints / features). For --estimate without data and
// m2c_bench train-step.
struct RandomBatch {
  std::string type;
  models::GptBatch gpt;  // smgpt
  tensor::Tensor x;      // pose_vqvae (B, T, 72), m2c (B, T, n_feat)
  // pose_vqvae stage 2, optional: x's down codes (encode_down), as the trainer encodes each window once
  tensor::IndexTensor down_codes;
};
RandomBatch random_batch(const models::ModelConfig& m, int64_t B, int64_t T, Rng& rng);
// The model's training losses on the batch (forward only; the caller runs backward): the full
// forward (m2c_bench's like-for-like comparison with PyTorch). `m2c train --estimate` times the
// trainer's own step instead (the pose VQ-VAE's forward_backward on a losses-only batch).
models::Losses random_batch_losses(models::Model& m, const RandomBatch& b, Rng& rng);

// AIST++'s train-split items per epoch for the type (and pose VQ-VAE stage): the basis of the
// README's paper-scale table.
int64_t aistpp_train_items(const RunConfig& c);

RunEstimate estimate_run(const RunConfig& c, const EstimateOptions& o);

}  // namespace m2c::train
