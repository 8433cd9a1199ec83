// Autoregressive dance generation from a trained smgpt run (see generate.h).
#include "m2c/generate/generate.h"

#include <algorithm>
#include <cmath>
#include <optional>

#include "m2c/audio/features.h"
#include "m2c/autograd/var.h"
#include "m2c/base/log.h"
#include "m2c/io/npy.h"
#include "m2c/io/safetensors.h"
#include "m2c/motion/representation.h"
#include "m2c/ops/ops.h"

namespace m2c::generate {

using tensor::IndexTensor;
using tensor::Tensor;

PoseCoder::PoseCoder(const std::string& pose_run) {
  model = train::load_trained_model(pose_run, "pose_vqvae", &cfg);
}

PoseCoder::PoseCoder(models::Model pose, train::RunConfig c) : model(std::move(pose)), cfg(std::move(c)) {
  M2C_CHECK(model.pose_vqvae, "PoseCoder: not a pose VQ-VAE");
}

models::PoseCodes PoseCoder::encode(const std::vector<float>& joints, int64_t T) const {
  M2C_CHECK(T >= 2 && static_cast<int64_t>(joints.size()) == T * 72, "encode: expected (T, 24, 3) "
            "joints with T >= 2, got ", joints.size(), " values for T = ", T);
  for (float v : joints) M2C_CHECK(std::isfinite(v), "encode: the joints contain NaN/inf");
  autograd::NoGradGuard no_grad;
  std::vector<double> j(joints.begin(), joints.end());
  std::vector<double> rep = motion::encode_motion(j, T, motion::RootMode::kVelocity);
  for (int64_t t = 0; t < T; ++t) rep[t * 72] = rep[t * 72 + 1] = rep[t * 72 + 2] = 0;
  const int64_t Tp = motion::padded_length(T, hop());
  rep = motion::pad_with_last(rep, T, 72, Tp);
  std::vector<float> f(rep.begin(), rep.end());
  return model.pose_vqvae->encode(Tensor::from_data({1, Tp, 72}, f.data()));
}

std::vector<float> PoseCoder::decode(const models::PoseCodes& pc, int64_t* frames) const {
  const auto& c = cfg.model.pose_vqvae;
  const int64_t L = pc.up.numel();
  M2C_CHECK(L >= 1 && pc.down.numel() == L, "decode: ", pc.up.numel(), " up and ", pc.down.numel(),
            " down codes (want the same number, at least 1)");
  for (int64_t i = 0; i < L; ++i)
    M2C_CHECK(pc.up.data()[i] >= 0 && pc.up.data()[i] < c.l_bins && pc.down.data()[i] >= 0 &&
                  pc.down.data()[i] < c.l_bins,
              "decode: code ", pc.up.data()[i], ",", pc.down.data()[i], " at step ", i,
              " out of range (codebook of ", c.l_bins, ")");
  autograd::NoGradGuard no_grad;
  Tensor rep = model.pose_vqvae->decode(pc);  // (1, hop L, 72)
  const int64_t T = rep.shape()[1];
  std::vector<double> r(rep.data(), rep.data() + T * 72);
  const motion::RootMode mode = c.stage == 2 ? motion::RootMode::kVelocity : motion::RootMode::kZero;
  const std::vector<double> joints = motion::decode_motion(r, T, mode);
  *frames = T;
  return std::vector<float>(joints.begin(), joints.end());
}

namespace {
// The pose VQ-VAE run of an smgpt run (its type checked first, as load_trained_model does).
std::string pose_run_of(const std::string& run_dir) {
  const train::RunConfig c = train::load_run_dir_config(run_dir);
  M2C_CHECK(c.type() == "smgpt", "run '", run_dir, "' is a ", c.type(), " run; expected a smgpt run");
  return c.gpt_data.pose_vqvae_run;
}
}  // namespace

Generator::Generator(const std::string& run_dir) : pose_(pose_run_of(run_dir)) {
  gpt_ = train::load_trained_model(run_dir, "smgpt", &cfg_);
  const auto& d = cfg_.gpt_data;
  codes_ = cfg_.model.smgpt.music_entry == "codes";
  n_feat_ = cfg_.model.smgpt.n_music;
  if (codes_) {
    train::RunConfig mc;
    m2c_ = train::load_trained_model(d.m2c_run, "m2c", &mc);
    n_feat_ = mc.model.m2c.n_feat;
    if (mc.model.m2c.new_norm && mc.model.m2c.norm_stats == "split") {
      const std::string ck = train::resolve_checkpoint(d.m2c_run);
      const io::Safetensors st = io::read_safetensors(ck);
      auto m = st.tensors.find("state.norm_split.mean"), s = st.tensors.find("state.norm_split.std");
      M2C_CHECK(m != st.tensors.end() && s != st.tensors.end(), "'", ck,
                "': model.norm_stats is \"split\" but the checkpoint has no state.norm_split statistics");
      const std::vector<float> mean = m->second.to_f32(), sd = s->second.to_f32();
      M2C_CHECK(static_cast<int64_t>(mean.size()) == n_feat_ && static_cast<int64_t>(sd.size()) == n_feat_, "'", ck,
                "': norm_split statistics have ", mean.size(), " / ", sd.size(), " dims, expected ", n_feat_);
      code_norm_ = {Tensor::from_data({n_feat_}, mean.data()), Tensor::from_data({n_feat_}, sd.data())};
    }
  } else if (d.new_norm) {
    const std::string ck = train::resolve_checkpoint(run_dir);
    io::Safetensors st = io::read_safetensors(ck);
    auto m = st.tensors.find("state.music_norm.mean"), s = st.tensors.find("state.music_norm.std");
    M2C_CHECK(m != st.tensors.end() && s != st.tensors.end(), "'", ck,
              "': data.new_norm is on but the checkpoint has no state.music_norm statistics");
    norm_mean_ = m->second.to_f32();
    norm_std_ = s->second.to_f32();
    M2C_CHECK(static_cast<int64_t>(norm_mean_.size()) == n_feat_ &&
                  static_cast<int64_t>(norm_std_.size()) == n_feat_,
              "'", ck, "': music_norm statistics have ", norm_mean_.size(), " dims, expected ", n_feat_);
  }
}

std::pair<int64_t, int64_t> Generator::gt_seed(const std::vector<float>& joints, int64_t T) const {
  const models::PoseCodes pc = pose_.encode(joints, T);
  return {pc.up.data()[0], pc.down.data()[0]};
}

MusicCondition Generator::condition(const std::vector<float>& music, int64_t T7) const {
  const int64_t F = n_feat_;
  const int64_t min_frames = cfg_.gpt_data.windows.music_window;
  M2C_CHECK(T7 >= 1 && static_cast<int64_t>(music.size()) == T7 * F, "generate: music has ",
            music.size(), " values, expected (T, ", F, ")");
  M2C_CHECK(T7 >= min_frames, "generate: the music has ", T7, " frames at 7.5 fps (", T7 / 7.5,
            " s), shorter than one window of ", min_frames, " frames (", min_frames / 7.5, " s)");
  for (float v : music) M2C_CHECK(std::isfinite(v), "generate: the music features contain NaN/inf");
  autograd::NoGradGuard no_grad;
  // Pad with one copy of the last frame; cond = padded[1:].
  std::vector<float> padded(music);
  padded.insert(padded.end(), music.end() - F, music.end());
  MusicCondition c;
  c.frames = T7;
  if (codes_) {
    const models::NormStats* st = code_norm_.mean.defined() ? &code_norm_ : nullptr;
    const Tensor song = Tensor::from_data({T7 + 1, F}, padded.data());
    IndexTensor k = m2c_.m2c->extract_codes(song, st);
    c.codes.assign(k.data() + 2, k.data() + 2 * (T7 + 1));
    const Tensor x = m2c_.m2c->normalise(song, st);
    c.m2c_input.assign(x.data(), x.data() + x.numel());
  } else {
    c.feat.assign(padded.begin() + F, padded.end());
    if (!norm_mean_.empty())
      for (size_t i = 0; i < c.feat.size(); ++i) {
        const size_t d = i % static_cast<size_t>(F);
        c.feat[i] = (c.feat[i] - norm_mean_[d]) / norm_std_[d];
      }
  }
  return c;
}

Dance Generator::generate(const std::vector<float>& music, int64_t T7, const GenerateOptions& o) const {
  const ops::PrecisionScope precision_scope(o.precision);
  std::optional<ops::Bf16WeightCache> wcache;  // the weights are converted once per generation
  if (o.precision == tensor::Precision::bf16) wcache.emplace();
  const auto& g = cfg_.model.smgpt;
  const int64_t F = n_feat_;
  const MusicCondition mc = condition(music, T7);
  const std::vector<int64_t>& cond_codes = mc.codes;
  const std::vector<float>& cond_feat = mc.feat;
  const int64_t L = T7;  // cond length
  autograd::NoGradGuard no_grad;
  Rng rng(o.seed);

  // Seeds.
  int64_t s_up = o.seed_up, s_down = o.seed_down;
  if (o.seed_mode == "random") {
    s_up = static_cast<int64_t>(rng.randint(static_cast<uint64_t>(g.vocab_up)));
    s_down = static_cast<int64_t>(rng.randint(static_cast<uint64_t>(g.vocab_down)));
  } else {
    M2C_CHECK(o.seed_mode == "fixed" || o.seed_mode == "given", "generate: unknown seed mode '",
              o.seed_mode, "' (fixed, random, given)");
  }
  M2C_CHECK(s_up >= 0 && s_up < g.vocab_up && s_down >= 0 && s_down < g.vocab_down,
            "generate: seed codes ", s_up, ",", s_down, " out of range (vocab ", g.vocab_up, "/",
            g.vocab_down, ")");
  Dance d;
  d.up = {s_up};
  d.down = {s_down};
  const int64_t ctx_len = g.block_size - 1;
  for (int64_t k = 0; k < L; ++k) {
    const int64_t n = static_cast<int64_t>(d.up.size());  // k + 1
    const int64_t t = std::min<int64_t>(n, ctx_len);
    const int64_t b0 = n - t;  // first token / cond index of the context
    models::GptBatch b;
    b.x_up = IndexTensor({1, t}, std::vector<int64_t>(d.up.begin() + b0, d.up.end()));
    b.x_down = IndexTensor({1, t}, std::vector<int64_t>(d.down.begin() + b0, d.down.end()));
    if (codes_) {
      b.music_codes = IndexTensor({1, t, 2}, std::vector<int64_t>(cond_codes.begin() + b0 * 2,
                                                                   cond_codes.begin() + (b0 + t) * 2));
    } else {
      b.music = Tensor::from_data({1, t, F}, cond_feat.data() + b0 * F);
    }
    models::StepLogits lg = gpt_.smgpt->step_logits(b, rng);
    if (o.keep_step_logits) {
      d.step_logits.insert(d.step_logits.end(), lg.up.data(), lg.up.data() + lg.up.numel());
      d.step_logits.insert(d.step_logits.end(), lg.down.data(), lg.down.data() + lg.down.numel());
    }
    d.up.push_back(models::sample_next(lg.up, o.temperature, rng).data()[0]);
    d.down.push_back(models::sample_next(lg.down, o.temperature, rng).data()[0]);
  }

  // Decode in one pass and integrate the root.
  const int64_t Lt = static_cast<int64_t>(d.up.size());
  d.joints = pose_.decode({IndexTensor({1, Lt}, d.up), IndexTensor({1, Lt}, d.down)}, &d.frames);
  return d;
}

std::vector<float> music_features_from_audio(const std::string& path, const std::string& preset,
                                             int64_t* frames) {
  audio::Features f = audio::extract_features_file(path, audio::feature_preset(preset));
  *frames = f.n_frames;
  return f.concat();
}

std::vector<float> music_features_from_npy(const std::string& path, int64_t n_feat, int64_t* frames) {
  io::NdArray a = io::read_npy(path);
  M2C_CHECK(a.ndim() == 2 && a.shape[1] == n_feat, "'", path, "': expected (T, ", n_feat,
            ") music features at 7.5 fps, got ", a.shape_str());
  *frames = a.shape[0];
  return a.to_f32();
}

void write_codes(const std::string& path, const std::vector<int64_t>& up, const std::vector<int64_t>& down) {
  M2C_CHECK(up.size() == down.size() && !up.empty(), "write_codes '", path, "': ", up.size(), " up and ",
            down.size(), " down codes; need the same positive number");
  std::vector<int64_t> v(up);
  v.insert(v.end(), down.begin(), down.end());
  io::write_npy(path, io::make_i64({2, static_cast<int64_t>(up.size())}, v.data()));
}

std::pair<std::vector<int64_t>, std::vector<int64_t>> read_codes(const std::string& path) {
  const io::NdArray a = io::read_npy(path);
  M2C_CHECK(a.ndim() == 2 && a.shape[0] == 2 && a.shape[1] >= 1 &&
                (a.dtype == io::DType::kI64 || a.dtype == io::DType::kI32),
            "'", path, "': expected integer codes of shape (2, L), got ", io::dtype_name(a.dtype), " ",
            a.shape_str());
  const std::vector<int64_t> v = a.to_i64();
  const auto L = static_cast<std::ptrdiff_t>(a.shape[1]);
  return {std::vector<int64_t>(v.begin(), v.begin() + L), std::vector<int64_t>(v.begin() + L, v.end())};
}

}  // namespace m2c::generate
