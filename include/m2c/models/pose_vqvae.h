// The pose VQ-VAE ("choreographic memory"): Bailando's SepVQVAE, layer for layer (REFERENCE.md
// §2), and its stage-2 form SepVQVAER with the root-velocity decoder (§2.5).
//
// Input motion (B, T, 72) in the §1.4 representation (root-relative joints; dims 0-2 zero in
// stage 1, root velocity in stage 2). It is split into the up half (15 joints, 45 channels) and
// the down half (9 joints, 27 channels, containing the root slot), each with its own VQ-VAE:
//   encoder: down_t x [Conv1d(k 2s, stride s, pad s/2) -> Resnet1D(1,3,9)], Conv1d(k3) -> emb
//   EMA codebook (l_bins x emb) with dead-code reset, commitment 0.02, straight-through
//   decoder: Conv1d(k3) emb -> width, down_t x [Resnet1D(9,3,1) -> ConvTranspose1d(k 2s, s)],
//            the last one to emb, then out Conv1d(k3) emb -> C
// Loss per half: L1 + vel L1(Δ) + acc L1(Δ²) + commit; total 0.5 (L_up + L_down).
// Stage 2 (cfg.stage == 2): the down half gets decoders_root (a Decoder with 3 output channels);
// only it is trainable (every other parameter has requires_grad false); up and the down encoder,
// codebook and main decoder run in eval mode without gradients; the encoder input has the root
// channels zeroed; loss = L1(v̂, v) + acc L1(Δv̂, Δv); output channels 0-2 = v̂.
//
// State-dict names (Bailando's, without "module."):
//   vqvae_{up,down}.encoders.0.level_blocks.0.model.<i>.{0 = strided conv, 1 = Resnet1D}
//   vqvae_{up,down}.encoders.0.level_blocks.0.model.<down_t>          final k3 conv
//   vqvae_{up,down}.decoders.0.level_blocks.0.model.0                 input k3 conv
//   vqvae_{up,down}.decoders.0.level_blocks.0.model.<i+1>.{0 = Resnet1D, 1 = ConvTranspose1d}
//   vqvae_{up,down}.decoders.0.out, vqvae_{up,down}.bottleneck.level_blocks.0.k
//   vqvae_down.decoders_root.0.*  (stage 2)
#pragma once

#include <optional>

#include "m2c/models/common.h"
#include "m2c/nn/module.h"

namespace m2c::models {

// SMPL joint indices of the two halves (REFERENCE §2.1); channels are joint-major xyz.
extern const int kSmplUp[15];
extern const int kSmplDown[9];

struct PoseVqvaeConfig {
  int stage = 1;  // 1: SepVQVAE; 2: SepVQVAER (root-velocity decoder trained alone)
  int width = 512;
  int emb_width = 512;
  int l_bins = 512;
  double l_mu = 0.99;
  float commit = 0.02f;
  int down_t = 3;
  int stride_t = 2;
  int depth = 3;
  float m_conv = 1.0f;
  int dilation_growth_rate = 3;
  bool reverse_decoder_dilation = true;
  float vel = 1.0f;
  float acc = 1.0f;
  int joint_channel = 3;
  int sample_length = 240;
  template <class V>
  void fields(V& v) {
    v(stage, "stage", "[1,2]", "1: SepVQVAE (stage 1); 2: SepVQVAER, train only the root-velocity decoder");
    v(width, "width", "[1,inf)", "conv width of encoder/decoder");
    v(emb_width, "emb_width", "[1,inf)", "latent / code width");
    v(l_bins, "l_bins", "[2,inf)", "codebook size per half");
    v(l_mu, "l_mu", "[0,1)", "EMA decay of the codebook");
    v(commit, "commit", "[0,inf)", "commitment loss weight");
    v(down_t, "down_t", "[1,inf)", "number of stride-s downsamplings (hop = stride_t^down_t)");
    v(stride_t, "stride_t", "[2,inf)", "time stride of each downsampling (kernel 2 s, pad s/2)");
    v(depth, "depth", "[1,inf)", "residual units per Resnet1D");
    v(m_conv, "m_conv", "(0,inf)", "inner width factor of a residual unit");
    v(dilation_growth_rate, "dilation_growth_rate", "[1,inf)", "dilation of unit i = rate^i");
    v(reverse_decoder_dilation, "reverse_decoder_dilation", "", "decoder dilations largest first");
    v(vel, "vel", "[0,inf)", "velocity loss weight");
    v(acc, "acc", "[0,inf)", "acceleration loss weight");
    v(joint_channel, "joint_channel", "{3}", "channels per joint (xyz)");
    v(sample_length, "sample_length", "[1,inf)", "training window in frames (60 fps)");
  }
  int hop() const;
};

struct PoseEncoder {
  std::vector<nn::Conv1d> down;
  std::vector<Resnet1D> res;
  nn::Conv1d out;
  PoseEncoder() = default;
  PoseEncoder(int c_in, const PoseVqvaeConfig& c, Rng& rng);
  // x (N, C, T) -> (N, emb, T / hop)
  Var forward(const Var& x) const;
  void visit_params(const ParamVisitor& v, std::string_view prefix);
};

struct PoseDecoder {
  nn::Conv1d in;
  std::vector<Resnet1D> res;
  std::vector<nn::ConvTranspose1d> up;
  nn::Conv1d out;
  PoseDecoder() = default;
  PoseDecoder(int c_out, const PoseVqvaeConfig& c, Rng& rng);
  // z (N, emb, L) -> (N, C, L hop)
  Var forward(const Var& z) const;
  void visit_params(const ParamVisitor& v, std::string_view prefix);
};

// One half: Bailando's VQVAE (levels 1), optionally with decoders_root (VQVAER).
struct HalfVqvae {
  PoseEncoder encoder;
  PoseDecoder decoder;
  std::optional<PoseDecoder> decoder_root;
  EmaCodebook bottleneck;
  HalfVqvae() = default;
  HalfVqvae(int channels, const PoseVqvaeConfig& c, bool root, Rng& rng);
  void visit_params(const ParamVisitor& v, std::string_view prefix);
};

struct PoseBatch {
  Tensor motion;  // (B, T, 72), T a multiple of hop
  Shard shard{};  // data parallel: the EMA updates use the global batch (see EmaCodebook)
  // Only the losses are wanted (training and validation steps). Stage 2 then skips the frozen
  // parts that feed no loss (the up half and the main down decoder): the losses, the gradients
  // and the EMA state are the same; `motion` and `codes_up` are left undefined.
  bool losses_only = false;
  // Stage 2, optional: the down codes of `motion` as encode_down() gives them (B, T / hop). The
  // frozen down encoder is then skipped (its codes are a function of the window alone), with the
  // same losses and gradients; the trainer computes them once per window.
  IndexTensor down_codes{};
};

struct PoseVqvaeOutput {
  Losses losses;   // total; up.*, down.* terms (recons, commit, velocity, acceleration, usage...)
  Tensor motion;   // (B, T, 72) reconstruction (stage 2: channels 0-2 = root velocity)
  IndexTensor codes_up, codes_down;  // (B, T / hop)
};

struct PoseCodes {
  IndexTensor up, down;  // (B, L)
};

class PoseVqvae : public nn::Module {
 public:
  PoseVqvae() = default;
  PoseVqvae(const PoseVqvaeConfig& c, Rng& rng);

  // Training (train()) updates the EMA codebooks (stage 1) and draws from rng (first-batch init,
  // dead-code rows). Losses.total is the quantity Bailando backpropagates.
  PoseVqvaeOutput forward(const PoseBatch& batch, Rng& rng);
  // forward() in training with the backward of losses.total done (gradients accumulated into the
  // parameters; losses.total is then a value without a graph). Stage 1 runs the two halves side
  // by side (run_pair) in both passes; the losses, gradients and EMA state are the bits of
  // forward() + losses.total.backward().
  PoseVqvaeOutput forward_backward(const PoseBatch& batch, Rng& rng);
  // motion (B, T, 72) -> codes (B, T / hop) per half (eval, no update). Stage 2 zeroes the root
  // channels of the down half first, as VQVAER.encode does. T must be a multiple of hop.
  PoseCodes encode(const Tensor& motion) const;
  IndexTensor encode_down(const Tensor& motion) const;  // encode().down alone
  // codes (B, L) per half -> motion (B, L hop, 72); stage 2: channels 0-2 = root velocity.
  // Fully convolutional: any L >= 1.
  Tensor decode(const PoseCodes& codes) const;

  void visit_params(const ParamVisitor& v, std::string_view prefix = "");
  // EMA statistics of both codebooks, keys "<half>.bottleneck.level_blocks.0.{k_sum,k_elem,init}"
  // (store them in a checkpoint as "state.<key>").
  std::map<std::string, io::NdArray> ema_state() const;
  // Restores them; codebooks without saved state are restore()d (k_sum = k, k_elem = 1).
  void load_ema_state(const std::map<std::string, io::NdArray>& st);

  const PoseVqvaeConfig& config() const { return cfg_; }
  HalfVqvae& half(bool up) { return up ? up_ : down_; }

 private:
  PoseVqvaeOutput run(const PoseBatch& batch, Rng& rng, bool backward);

  PoseVqvaeConfig cfg_;
  HalfVqvae up_, down_;
};

// Splits (B, T, 72) into the halves (B, T, 45) / (B, T, 27), and merges them back.
Tensor take_joints(const Tensor& motion, const int* joints, int n);
void put_joints(Tensor& motion, const Tensor& half, const int* joints, int n);

}  // namespace m2c::models
