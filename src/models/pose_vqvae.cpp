// Bailando's SepVQVAE / SepVQVAER (REFERENCE §2): the up/down half VQ-VAEs with EMA codebooks,
// their L1 + velocity + acceleration + commitment losses, and the stage-2 root-velocity decoder.
#include "m2c/models/pose_vqvae.h"

#include <cstring>
#include <optional>

#include "m2c/base/error.h"
#include "m2c/base/parallel.h"
#include "m2c/ops/ops.h"

namespace m2c::models {

const int kSmplUp[15] = {3, 6, 9, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23};
const int kSmplDown[9] = {0, 1, 2, 4, 5, 7, 8, 10, 11};

int PoseVqvaeConfig::hop() const {
  int h = 1;
  for (int i = 0; i < down_t; ++i) h *= stride_t;
  return h;
}

// ---------------------------------------------------------------- encoder / decoder

PoseEncoder::PoseEncoder(int c_in, const PoseVqvaeConfig& c, Rng& rng) {
  const int s = c.stride_t;
  for (int i = 0; i < c.down_t; ++i) {
    down.emplace_back(nn::Conv1dConfig{i == 0 ? c_in : c.width, c.width, 2 * s, s, s / 2, 1, true}, rng);
    res.emplace_back(c.width, c.depth, c.dilation_growth_rate, c.m_conv, false, rng);
  }
  out = nn::Conv1d(nn::Conv1dConfig{c.width, c.emb_width, 3, 1, 1, 1, true}, rng);
}

// Encoder and decoder run their convs in (C, N, T) layout (ops::ConvLayout::kCNT): the same bits
// as NCT, with every conv GEMM spanning the batch in place and the stride-1 convs' im2col packed
// by the GEMM. The layout changes only at their two ends.
constexpr ops::ConvLayout kConvLayout = ops::ConvLayout::kCNT;

Var PoseEncoder::forward(const Var& x) const {
  Var h = ops::permute(x, {1, 0, 2});
  for (size_t i = 0; i < down.size(); ++i) h = res[i].forward(down[i].forward(h, kConvLayout), kConvLayout);
  return ops::permute(out.forward(h, kConvLayout), {1, 0, 2});
}

void PoseEncoder::visit_params(const ParamVisitor& v, std::string_view prefix) {
  const std::string m = nn::join_name(prefix, "level_blocks.0.model");
  for (size_t i = 0; i < down.size(); ++i) {
    const std::string b = nn::join_name(m, std::to_string(i));
    down[i].visit_params(v, nn::join_name(b, "0"));
    res[i].visit_params(v, nn::join_name(b, "1"));
  }
  out.visit_params(v, nn::join_name(m, std::to_string(down.size())));
}

PoseDecoder::PoseDecoder(int c_out, const PoseVqvaeConfig& c, Rng& rng) {
  const int s = c.stride_t;
  in = nn::Conv1d(nn::Conv1dConfig{c.emb_width, c.width, 3, 1, 1, 1, true}, rng);
  for (int i = 0; i < c.down_t; ++i) {
    res.emplace_back(c.width, c.depth, c.dilation_growth_rate, c.m_conv, c.reverse_decoder_dilation, rng);
    const int o = i == c.down_t - 1 ? c.emb_width : c.width;
    up.emplace_back(nn::ConvTranspose1dConfig{c.width, o, 2 * s, s, s / 2, 0, 1, true}, rng);
  }
  out = nn::Conv1d(nn::Conv1dConfig{c.emb_width, c_out, 3, 1, 1, 1, true}, rng);
}

Var PoseDecoder::forward(const Var& z) const {
  Var h = in.forward(ops::permute(z, {1, 0, 2}), kConvLayout);
  for (size_t i = 0; i < up.size(); ++i) h = up[i].forward(res[i].forward(h, kConvLayout), kConvLayout);
  return ops::permute(out.forward(h, kConvLayout), {1, 0, 2});
}

void PoseDecoder::visit_params(const ParamVisitor& v, std::string_view prefix) {
  const std::string m = nn::join_name(prefix, "level_blocks.0.model");
  in.visit_params(v, nn::join_name(m, "0"));
  for (size_t i = 0; i < up.size(); ++i) {
    const std::string b = nn::join_name(m, std::to_string(i + 1));
    res[i].visit_params(v, nn::join_name(b, "0"));
    up[i].visit_params(v, nn::join_name(b, "1"));
  }
  out.visit_params(v, nn::join_name(prefix, "out"));
}

HalfVqvae::HalfVqvae(int channels, const PoseVqvaeConfig& c, bool root, Rng& rng)
    : encoder(channels, c, rng),
      decoder(channels, c, rng),
      bottleneck(EmaCodebookConfig{c.l_bins, c.emb_width, c.l_mu, 1.0f}) {
  if (root) decoder_root.emplace(c.joint_channel, c, rng);
}

void HalfVqvae::visit_params(const ParamVisitor& v, std::string_view prefix) {
  encoder.visit_params(v, nn::join_name(prefix, "encoders.0"));
  decoder.visit_params(v, nn::join_name(prefix, "decoders.0"));
  if (decoder_root) decoder_root->visit_params(v, nn::join_name(prefix, "decoders_root.0"));
  bottleneck.visit_params(v, nn::join_name(prefix, "bottleneck.level_blocks.0"));
}

// ---------------------------------------------------------------- joints

Tensor take_joints(const Tensor& motion, const int* joints, int n) {
  M2C_CHECK(motion.ndim() == 3 && motion.dim(2) == 72, "pose_vqvae: motion must be (B, T, 72), got ",
            motion.shape().str());
  const int64_t R = motion.dim(0) * motion.dim(1);
  Tensor out = Tensor::empty(Shape{motion.dim(0), motion.dim(1), 3 * n});
  for (int64_t r = 0; r < R; ++r)
    for (int j = 0; j < n; ++j)
      std::memcpy(out.data() + r * 3 * n + 3 * j, motion.data() + r * 72 + 3 * joints[j], 3 * sizeof(float));
  return out;
}

void put_joints(Tensor& motion, const Tensor& half, const int* joints, int n) {
  const int64_t R = motion.dim(0) * motion.dim(1);
  M2C_CHECK(half.numel() == R * 3 * n, "pose_vqvae: half ", half.shape().str(), " does not fit motion ",
            motion.shape().str());
  for (int64_t r = 0; r < R; ++r)
    for (int j = 0; j < n; ++j)
      std::memcpy(motion.data() + r * 72 + 3 * joints[j], half.data() + r * 3 * n + 3 * j, 3 * sizeof(float));
}

// ---------------------------------------------------------------- losses

// L1 of first differences along time: mean |Δy - Δx|, y (N, C, T).
static Var diff1(const Var& y) {
  const int64_t T = y.dim(2);
  return ops::sub(ops::slice(y, 2, 1, T), ops::slice(y, 2, 0, T - 1));
}
// Δ²y[t] = y[t+1] + y[t-1] - 2 y[t]
static Var diff2(const Var& y) {
  const int64_t T = y.dim(2);
  return ops::sub(ops::add(ops::slice(y, 2, 2, T), ops::slice(y, 2, 0, T - 2)),
                  ops::mul_scalar(ops::slice(y, 2, 1, T - 1), 2.f));
}

// ---------------------------------------------------------------- model

PoseVqvae::PoseVqvae(const PoseVqvaeConfig& c, Rng& rng)
    : cfg_(c), up_(45, c, false, rng), down_(27, c, c.stage == 2, rng) {
  M2C_CHECK(c.stage == 1 || c.stage == 2, "pose_vqvae: stage must be 1 or 2, got ", c.stage);
  M2C_CHECK(c.joint_channel == 3, "pose_vqvae: joint_channel must be 3, got ", c.joint_channel);
  if (c.stage == 2) {  // only decoders_root learns (SepVQVAER)
    up_.visit_params([](const std::string&, Var& p) { p.set_requires_grad(false); }, "");
    down_.encoder.visit_params([](const std::string&, Var& p) { p.set_requires_grad(false); }, "");
    down_.decoder.visit_params([](const std::string&, Var& p) { p.set_requires_grad(false); }, "");
  }
}

void PoseVqvae::visit_params(const ParamVisitor& v, std::string_view prefix) {
  up_.visit_params(v, nn::join_name(prefix, "vqvae_up"));
  down_.visit_params(v, nn::join_name(prefix, "vqvae_down"));
}

static void check_motion(const Tensor& m, int hop, const char* what) {
  M2C_CHECK(m.defined() && m.ndim() == 3 && m.dim(2) == 72, what, ": motion must be (B, T, 72), got ",
            m.defined() ? m.shape().str() : std::string("undefined"));
  M2C_CHECK(m.dim(1) >= hop && m.dim(1) % hop == 0, what, ": motion has ", m.dim(1),
            " frames; need a positive multiple of the hop ", hop);
}

namespace {

struct Half {
  HalfVqvae* m;
  const int* joints;
  int n;
  const char* name;
};

// One half's stage-1 step in its three phases: encode; quantize (draws from rng and updates the
// EMA codebook, so both halves' quantizations run in order on one thread); decode and the losses.
struct HalfStep {
  Half h{};
  Var xv, z, y, rec, vel, acc, loss;
  EmaCodebook::Result q;
  void encode(const Tensor& x) {
    xv = Var(ntc_to_nct(take_joints(x, h.joints, h.n)));  // (B, C, T)
    z = h.m->encoder.forward(xv);
  }
  void quantize(bool train, Rng& rng, const Shard& shard) { q = h.m->bottleneck.forward(z, train, &rng, &shard); }
  void decode_and_losses(const PoseVqvaeConfig& c) {
    y = h.m->decoder.forward(q.z_q);
    rec = ops::l1_loss(y, xv);
    vel = ops::l1_loss(diff1(y), diff1(xv));
    acc = ops::l1_loss(diff2(y), diff2(xv));
    loss = ops::add(ops::add(ops::add(rec, ops::mul_scalar(q.commit, c.commit)), ops::mul_scalar(vel, c.vel)),
                    ops::mul_scalar(acc, c.acc));
  }
};

// Runs f(0) and f(1) side by side (run_pair) when the ops are fp32, else one after the other.
// The threads get this thread's grad mode; results are the same bits either way.
template <class F>
void both_halves(F&& f) {
  if (ops::precision() != tensor::Precision::fp32) {  // bf16 keeps per-thread weight caches
    f(0);
    f(1);
    return;
  }
  const bool grad = autograd::grad_enabled();
  auto on = [&](int i) {
    std::optional<autograd::NoGradGuard> ng;
    if (!grad) ng.emplace();
    f(i);
  };
  run_pair([&] { on(0); }, [&] { on(1); });
}

}  // namespace

PoseVqvaeOutput PoseVqvae::forward(const PoseBatch& batch, Rng& rng) { return run(batch, rng, false); }

PoseVqvaeOutput PoseVqvae::forward_backward(const PoseBatch& batch, Rng& rng) {
  M2C_CHECK(training() && autograd::grad_enabled(), "pose_vqvae.forward_backward: needs train() and grad mode");
  return run(batch, rng, true);
}

PoseVqvaeOutput PoseVqvae::run(const PoseBatch& batch, Rng& rng, bool backward) {
  check_motion(batch.motion, cfg_.hop(), "pose_vqvae.forward");
  const Tensor x = batch.motion;
  const bool train = training();
  PoseVqvaeOutput out;
  const bool want_motion = !batch.losses_only;
  if (want_motion) out.motion = Tensor::zeros(x.shape());

  if (cfg_.stage == 1) {
    HalfStep hs[2];
    hs[0].h = {&up_, kSmplUp, 15, "up"};
    hs[1].h = {&down_, kSmplDown, 9, "down"};
    both_halves([&](int i) { hs[i].encode(x); });
    for (HalfStep& s : hs) s.quantize(train, rng, batch.shard);
    both_halves([&](int i) {
      hs[i].decode_and_losses(cfg_);
      // d total / d loss_h = 0.5 exactly, as the backward of total = 0.5 (up + down) gives it
      if (backward) ops::mul_scalar(hs[i].loss, 0.5f).backward();
      if (want_motion) put_joints(out.motion, nct_to_ntc(hs[i].y.data()), hs[i].h.joints, hs[i].h.n);
    });
    for (const HalfStep& s : hs) {
      const std::string p = s.h.name;
      out.losses.add(p, s.loss.item());
      out.losses.add(p + ".recons", s.rec.item());
      out.losses.add(p + ".commit", s.q.commit.item());
      out.losses.add(p + ".velocity", s.vel.item());
      out.losses.add(p + ".acceleration", s.acc.item());
      const auto& mt = s.h.m->bottleneck.last;
      if (train) {
        out.losses.add(p + ".usage", mt.usage);
        out.losses.add(p + ".used_curr", mt.used_curr);
        out.losses.add(p + ".entropy", mt.entropy);
        out.losses.add(p + ".dk", mt.dk);
      }
      out.losses.add(p + ".pn", mt.prenorm);
      (p == "up" ? out.codes_up : out.codes_down) = s.q.codes;
    }
    std::optional<autograd::NoGradGuard> ng;  // after the backward, the total is a value
    if (backward) ng.emplace();
    out.losses.total = ops::mul_scalar(ops::add(hs[0].loss, hs[1].loss), 0.5f);
  } else {
    if (want_motion) {  // up: eval, no gradient, loss unused
      autograd::NoGradGuard ng;
      const Tensor xu = ntc_to_nct(take_joints(x, kSmplUp, 15));
      EmaCodebook::Result q = up_.bottleneck.forward(up_.encoder.forward(Var(xu)), false, nullptr);
      put_joints(out.motion, nct_to_ntc(up_.decoder.forward(q.z_q).data()), kSmplUp, 15);
      out.codes_up = q.codes;
    }
    const Tensor xd = ntc_to_nct(take_joints(x, kSmplDown, 9));  // (B, 27, T)
    Var zq;
    Tensor y_main;
    if (batch.down_codes.defined()) {
      const auto& dc = batch.down_codes;
      M2C_CHECK(dc.shape().size() == 2 && dc.shape()[0] == x.dim(0) && dc.shape()[1] == x.dim(1) / cfg_.hop(),
                "pose_vqvae.forward: down_codes ", dc.shape().str(), " do not match the motion ", x.shape().str(),
                " (need (B, T / ", cfg_.hop(), "))");
      autograd::NoGradGuard ng;
      zq = Var(down_.bottleneck.decode(dc));
      out.codes_down = dc;
      if (want_motion) y_main = down_.decoder.forward(zq).data();
    } else {
      autograd::NoGradGuard ng;
      Tensor xz = xd.clone();
      const int64_t B = xz.dim(0), T = xz.dim(2);
      for (int64_t b = 0; b < B; ++b)
        std::memset(xz.data() + b * 27 * T, 0, 3 * T * sizeof(float));  // channels 0-2 of each sample
      EmaCodebook::Result q = down_.bottleneck.forward(down_.encoder.forward(Var(xz)), false, nullptr);
      zq = q.z_q;
      out.codes_down = q.codes;
      if (want_motion) y_main = down_.decoder.forward(zq).data();
    }
    const Var v = down_.decoder_root->forward(zq);  // (B, 3, T)
    const Var tgt(ops::slice(Var(xd), 1, 0, 3).data());
    const Var rec = ops::l1_loss(v, tgt);
    const Var acc = ops::l1_loss(diff1(v), diff1(tgt));
    out.losses.total = ops::add(rec, ops::mul_scalar(acc, cfg_.acc));
    if (backward) out.losses.total.backward();
    out.losses.add("down.recons", rec.item());
    out.losses.add("down.acceleration", acc.item());
    if (want_motion) {
      const int64_t B = y_main.dim(0), T = y_main.dim(2);
      for (int64_t b = 0; b < B; ++b)
        std::memcpy(y_main.data() + b * 27 * T, v.data().data() + b * 3 * T, 3 * T * sizeof(float));
      put_joints(out.motion, nct_to_ntc(y_main), kSmplDown, 9);
    }
  }
  out.losses.terms.insert(out.losses.terms.begin(), {"total", out.losses.total.item()});
  return out;
}

PoseCodes PoseVqvae::encode(const Tensor& motion) const {
  check_motion(motion, cfg_.hop(), "pose_vqvae.encode");
  autograd::NoGradGuard ng;
  PoseCodes c;
  const Tensor xu = ntc_to_nct(take_joints(motion, kSmplUp, 15));
  c.up = up_.bottleneck.encode(up_.encoder.forward(Var(xu)).data());
  c.down = encode_down(motion);
  return c;
}

IndexTensor PoseVqvae::encode_down(const Tensor& motion) const {
  check_motion(motion, cfg_.hop(), "pose_vqvae.encode_down");
  autograd::NoGradGuard ng;
  Tensor xd = ntc_to_nct(take_joints(motion, kSmplDown, 9));
  if (cfg_.stage == 2) {
    const int64_t B = xd.dim(0), T = xd.dim(2);
    for (int64_t b = 0; b < B; ++b) std::memset(xd.data() + b * 27 * T, 0, 3 * T * sizeof(float));
  }
  return down_.bottleneck.encode(down_.encoder.forward(Var(xd)).data());
}

Tensor PoseVqvae::decode(const PoseCodes& codes) const {
  M2C_CHECK(codes.up.defined() && codes.down.defined() && codes.up.shape() == codes.down.shape() &&
                codes.up.shape().size() == 2 && codes.up.shape()[1] >= 1,
            "pose_vqvae.decode: up codes ", codes.up.shape().str(), " and down codes ",
            codes.down.shape().str(), " must be equal (B, L) shapes with L >= 1");
  autograd::NoGradGuard ng;
  const int64_t B = codes.up.shape()[0], L = codes.up.shape()[1], T = L * cfg_.hop();
  Tensor out = Tensor::zeros(Shape{B, T, 72});
  put_joints(out, nct_to_ntc(up_.decoder.forward(Var(up_.bottleneck.decode(codes.up))).data()), kSmplUp, 15);
  const Var zd(down_.bottleneck.decode(codes.down));
  Tensor yd = down_.decoder.forward(zd).data();
  if (cfg_.stage == 2) {
    const Tensor v = down_.decoder_root->forward(zd).data();
    for (int64_t b = 0; b < B; ++b) std::memcpy(yd.data() + b * 27 * T, v.data() + b * 3 * T, 3 * T * sizeof(float));
  }
  put_joints(out, nct_to_ntc(yd), kSmplDown, 9);
  return out;
}

std::map<std::string, io::NdArray> PoseVqvae::ema_state() const {
  std::map<std::string, io::NdArray> st;
  up_.bottleneck.export_state(st, "vqvae_up.bottleneck.level_blocks.0.");
  down_.bottleneck.export_state(st, "vqvae_down.bottleneck.level_blocks.0.");
  return st;
}

void PoseVqvae::load_ema_state(const std::map<std::string, io::NdArray>& st) {
  if (!up_.bottleneck.import_state(st, "vqvae_up.bottleneck.level_blocks.0.")) up_.bottleneck.restore();
  if (!down_.bottleneck.import_state(st, "vqvae_down.bottleneck.level_blocks.0.")) down_.bottleneck.restore();
}

}  // namespace m2c::models
