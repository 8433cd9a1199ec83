// `m2c generate`: music -> (M2C codes) -> autoregressive pose codes over the whole song ->
// the pose VQ-VAE decoder -> joints (REFERENCE.md §3.4-§3.5).
//
//   music: the raw 7.5 fps feature (T7, 438) of the whole song, padded with 1 copy of its last
//     frame (Bailando's test loading); cond = padded[1:] (length T7); for the codes entry the
//     frozen M2C encodes the padded song and the codes are shifted the same way; the dense entry
//     applies the run's new-norm statistics if it was trained with them.
//   normalisation = the statistics the models were trained with, read from the checkpoints:
//     dense + data.new_norm: the GPT run's state.music_norm (train split); codes: the M2C run's
//     norm.mean/std (train split), or with model.norm_stats "split" the held-out split's own
//     statistics state.norm_split.{mean,std} (of the M2C run's data.val_split; generation is
//     test time, so every song given here is normalised with them).
//   seeds: the first up/down code; GT first codes (gt_seed) when generating for a test sequence,
//     else fixed 423 / 12 (Bailando's in-the-wild demo) or random.
//   loop: k = 0 .. T7-1, context = the last block_size - 1 = 28 tokens of each stream with the
//     cond frames at the same time indices; logits at the last position; greedy argmax by default
//     (temperature > 0: multinomial); with residual sampling z is drawn from the prior each step.
//   decode: T7 + 1 tokens per stream, decoded in one pass; stage 2 channels 0-2 are the root
//     velocity, integrated from 0 (§1.4). -> (8 (T7 + 1), 24, 3) float32 joints at 60 fps.
// Everything random goes through Rng(seed): same seed -> same dance.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "m2c/models/registry.h"
#include "m2c/tensor/gemm.h"
#include "m2c/train/run.h"

namespace m2c::generate {

struct GenerateOptions {
  uint64_t seed = 0;
  float temperature = 0.f;            // 0: greedy argmax (Bailando)
  std::string seed_mode = "fixed";    // fixed | random | given
  int64_t seed_up = 423, seed_down = 12;  // fixed (Bailando's demo) or given codes
  bool keep_step_logits = false;      // fill Dance::step_logits
  // Products of every network of the generation (the M2C encoder, the GPT, the pose decoder):
  // fp32, or bf16 inputs with fp32 accumulation (ops::precision()); weights converted once.
  tensor::Precision precision = tensor::Precision::fp32;
};

// What the GPT's music stream sees for a song: cond = padded[1:], (T7, n_feat) normalised
// features (dense entry) or (T7, 2) M2C codes [k1, k2] (codes entry); the other one is empty.
// m2c_input (codes entry only): the normalised padded song (T7 + 1, n_feat) the M2C encoded.
struct MusicCondition {
  std::vector<float> feat;
  std::vector<int64_t> codes;
  std::vector<float> m2c_input;
  int64_t frames = 0;  // T7
};

struct Dance {
  std::vector<float> joints;  // (frames, 24, 3)
  int64_t frames = 0;
  std::vector<int64_t> up, down;  // the generated codes, T7 + 1 each (seed first)
  // keep_step_logits: the last-position logits of every sampling step k (the step that chose
  // up[k + 1], down[k + 1]), (T7, vocab_up + vocab_down) float32: [up logits | down logits].
  std::vector<float> step_logits;
};

// Pose codes as files: an integer (2, L) array, row 0 up, row 1 down (`m2c encode` writes it,
// `m2c decode` reads it; the demo keeps each generated dance's codes this way). read_codes checks
// the shape and dtype and names the file in its error.
void write_codes(const std::string& path, const std::vector<int64_t>& up, const std::vector<int64_t>& down);
std::pair<std::vector<int64_t>, std::vector<int64_t>> read_codes(const std::string& path);

// A pose VQ-VAE run's coding of dances (`m2c encode` / `m2c decode`; generation uses the same):
// encode: (T, 24, 3) joints at 60 fps -> up and down codes, L = floor(T / hop) + 1 each, encoded
//   as the GT in Bailando's evaluation (root as per-frame velocity, zeroed at the encoder input;
//   the dance padded with 1..hop copies of its last frame, motion::padded_length).
// decode: codes -> (hop L, 24, 3) joints; stage 2 decodes the root velocity and integrates it
//   from 0 (stage 1: the root stays at 0), exactly as generate() decodes.
struct PoseCoder {
  explicit PoseCoder(const std::string& pose_run);
  PoseCoder(models::Model pose, train::RunConfig cfg);
  models::PoseCodes encode(const std::vector<float>& joints, int64_t T) const;
  std::vector<float> decode(const models::PoseCodes& codes, int64_t* frames) const;
  int64_t hop() const { return cfg.model.pose_vqvae.hop(); }
  models::Model model;
  train::RunConfig cfg;
};

class Generator {
 public:
  // Loads the smgpt run (config.json + checkpoint), its frozen pose VQ-VAE and M2C runs.
  explicit Generator(const std::string& run_dir);

  // music: (T7, n_feat) raw features at 7.5 fps, T7 >= the run's music window (30 frames).
  Dance generate(const std::vector<float>& music, int64_t T7, const GenerateOptions& o) const;
  // The music stream's input for generate() (the same checks on music).
  MusicCondition condition(const std::vector<float>& music, int64_t T7) const;
  // The first up/down codes of a GT dance (T, 24, 3) joints: encoded like the GT in Bailando's
  // evaluation (velocity root zeroed, padded with its last frame to a multiple of the hop).
  std::pair<int64_t, int64_t> gt_seed(const std::vector<float>& joints, int64_t T) const;

  const train::RunConfig& config() const { return cfg_; }
  const std::string& preset() const { return cfg_.gpt_data.preset; }
  int64_t n_feat() const { return n_feat_; }

 private:
  train::RunConfig cfg_;
  PoseCoder pose_;
  models::Model gpt_, m2c_;
  bool codes_ = false;
  int64_t n_feat_ = 438;
  std::vector<float> norm_mean_, norm_std_;  // dense + new_norm
  models::NormStats code_norm_;              // codes + M2C norm_stats "split" (else undefined)
};

// Music features of an audio file with the run's preset (bailando7.5): (T7, 438).
std::vector<float> music_features_from_audio(const std::string& path, const std::string& preset,
                                             int64_t* frames);
// A (T, n_feat) .npy feature file (float32/64), checked.
std::vector<float> music_features_from_npy(const std::string& path, int64_t n_feat, int64_t* frames);

}  // namespace m2c::generate
