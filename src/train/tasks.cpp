// The three training tasks on the prepared cache: the pose VQ-VAE (stages 1 and 2), M2C, and
// SM-GPT / Motion GPT (pose codes from the frozen pose VQ-VAE, music features or M2C codes).
#include <algorithm>
#include <cstring>
#include <map>

#include "m2c/autograd/var.h"
#include "m2c/base/log.h"
#include "m2c/data/cache.h"
#include "m2c/io/npy.h"
#include "m2c/train/run.h"

namespace m2c::train {

namespace {

using tensor::IndexTensor;
using tensor::Tensor;

// Joints (T, 24, 3) of a cached sequence in Bailando's representation (T, 72), float32.
std::vector<float> load_rep(const data::Cache& cache, const std::string& seq, motion::RootMode mode,
                            int64_t* frames) {
  const std::string p = cache.joints_path(seq);
  io::NdArray a = io::read_npy(p);
  M2C_CHECK(a.ndim() == 3 && a.shape[1] == 24 && a.shape[2] == 3 && a.shape[0] >= 2, "'", p,
            "': expected (T, 24, 3) joints with T >= 2, got ", a.shape_str());
  const int64_t T = a.shape[0];
  const std::vector<double> rep = motion::encode_motion(a.to_f64(), T, mode);
  *frames = T;
  return std::vector<float>(rep.begin(), rep.end());
}

std::vector<std::string> split_or_empty(const data::Cache& cache, const std::string& which) {
  if (which == "none") return {};
  return cache.split(which);
}

LossTerms drop_total(const models::Losses& l) {
  LossTerms t;
  for (const auto& [k, v] : l.terms)
    if (k != "total") t.emplace_back(k, v);
  return t;
}

LossTerms with_loss(const models::Losses& l) {
  LossTerms t{{"loss", l.total.item()}};
  for (auto& x : drop_total(l)) t.push_back(x);
  return t;
}

models::Model fresh_model(const RunConfig& c, bool resume) {
  Rng init(mix64(static_cast<uint64_t>(c.train.seed)));
  models::Model m = models::create_model(c.model, init);
  if (!resume && !c.train.init_from.empty()) {
    const std::string ck = resolve_checkpoint(c.train.init_from);
    models::load_model_weights(ck, m, false);
    m.load_extra_state({});  // Bailando's restore_k: a loaded codebook counts as initialised
    log_info("initialised ", c.type(), " from '", ck, "' (non-strict)");
  }
  m.train();
  return m;
}

// ---------------------------------------------------------------------------------------------
// pose VQ-VAE: 240-frame windows of the motions.
class PoseVqvaeTask : public Task {
 public:
  PoseVqvaeTask(const RunConfig& c, bool resume) : cfg_(c), model_(fresh_model(c, resume)) {
    const auto& m = c.model.pose_vqvae;
    const auto& d = c.pose_data;
    M2C_CHECK(d.windows.window % m.hop() == 0, "data.windows.window ", d.windows.window,
              " must be a multiple of the pose VQ-VAE hop ", m.hop());
    mode_ = m.stage == 2 ? motion::RootMode::kVelocity : motion::RootMode::kZero;
    data::Cache cache(d.source.cache);
    load(cache, cache.split(d.source.train_split), train_);
    load(cache, split_or_empty(cache, d.source.val_split), val_);
    M2C_CHECK(!train_.items.empty(), "cache '", d.source.cache, "': no ", d.windows.window,
              "-frame window in the '", d.source.train_split, "' motions (", train_.seqs.size(),
              " sequences)");
    log_info("pose_vqvae stage ", m.stage, ": ", train_.items.size(), " train windows, ",
             val_.items.size(), " val windows");
    if (m.stage == 2) {  // the frozen encoder's codes of every window, once
      encode_windows(train_);
      encode_windows(val_);
    }
  }
  std::string type() const override { return "pose_vqvae"; }
  nn::ParamList params() override { return model_.params(); }
  int64_t train_size() const override { return static_cast<int64_t>(train_.items.size()); }
  int64_t val_size() const override { return static_cast<int64_t>(val_.items.size()); }

  StepOutput train_step(std::span<const int64_t> idx, const StepInfo& info, Rng& rng) override {
    model_.train();
    models::PoseBatch pb{batch(train_, idx), info.shard, /*losses_only=*/true, codes(train_, idx)};
    if (info.shard.active()) {  // the loop weights the loss by the rank's share, then backpropagates
      models::PoseVqvaeOutput out = model_.pose_vqvae->forward(pb, rng);
      return {out.losses.total, drop_total(out.losses)};
    }
    models::PoseVqvaeOutput out = model_.pose_vqvae->forward_backward(pb, rng);  // halves side by side
    return {out.losses.total, drop_total(out.losses), /*backpropagated=*/true};
  }
  LossTerms val_step(std::span<const int64_t> idx, Rng& rng) override {
    return val_step_shard(idx, models::Shard{}, rng);
  }
  LossTerms val_step_shard(std::span<const int64_t> idx, const models::Shard& shard, Rng& rng) override {
    autograd::NoGradGuard g;
    model_.eval();
    models::PoseVqvaeOutput out =
        model_.pose_vqvae->forward({batch(val_, idx), shard, /*losses_only=*/true, codes(val_, idx)}, rng);
    model_.train();
    return with_loss(out.losses);
  }
  std::map<std::string, io::NdArray> save_state() override { return model_.extra_state(); }
  void load_state(const std::map<std::string, io::NdArray>& st) override { model_.load_extra_state(st); }

 private:
  struct Split {
    std::vector<std::vector<float>> seqs;
    std::vector<std::pair<int64_t, int64_t>> items;  // (sequence, start frame)
    std::vector<int64_t> down_codes;                 // stage 2: (items, window / hop), else empty
  };
  // Stage 2: the down codes of every window (the encoder is frozen and deterministic, so this is
  // what each step would compute), in batches of 64 windows.
  int64_t window_tokens() const { return cfg_.pose_data.windows.window / cfg_.model.pose_vqvae.hop(); }
  void encode_windows(Split& s) {
    const int64_t L = window_tokens();
    const auto n = static_cast<int64_t>(s.items.size());
    s.down_codes.resize(static_cast<size_t>(n * L));
    std::vector<int64_t> idx;
    for (int64_t i0 = 0; i0 < n; i0 += 64) {
      idx.clear();
      for (int64_t i = i0; i < std::min(n, i0 + 64); ++i) idx.push_back(i);
      const IndexTensor c = model_.pose_vqvae->encode_down(batch(s, idx));
      std::memcpy(s.down_codes.data() + i0 * L, c.data(), sizeof(int64_t) * static_cast<size_t>(c.numel()));
    }
  }
  IndexTensor codes(const Split& s, std::span<const int64_t> idx) const {
    if (s.down_codes.empty()) return {};
    const int64_t L = window_tokens();
    std::vector<int64_t> c;
    c.reserve(idx.size() * static_cast<size_t>(L));
    for (int64_t i : idx) {
      const int64_t* p = s.down_codes.data() + i * L;
      c.insert(c.end(), p, p + L);
    }
    return IndexTensor({static_cast<int64_t>(idx.size()), L}, std::move(c));
  }
  void load(const data::Cache& cache, const std::vector<std::string>& names, Split& s) {
    for (const auto& n : names) {
      int64_t T = 0;
      s.seqs.push_back(load_rep(cache, n, mode_, &T));
      for (int64_t st : motion::window_starts(T, cfg_.pose_data.windows))
        s.items.emplace_back(static_cast<int64_t>(s.seqs.size()) - 1, st);
    }
  }
  Tensor batch(const Split& s, std::span<const int64_t> idx) const {
    const int64_t W = cfg_.pose_data.windows.window, B = static_cast<int64_t>(idx.size());
    Tensor x = Tensor::empty({B, W, 72});
    for (int64_t b = 0; b < B; ++b) {
      const auto& [q, st] = s.items[static_cast<size_t>(idx[b])];
      std::memcpy(x.data() + b * W * 72, s.seqs[q].data() + st * 72, sizeof(float) * W * 72);
    }
    return x;
  }
  RunConfig cfg_;
  models::Model model_;
  motion::RootMode mode_;
  Split train_, val_;
};

// ---------------------------------------------------------------------------------------------
// M2C: windows of the 7.5 fps features of each song (once per song).
struct Songs {
  std::vector<std::string> ids;
  std::vector<std::vector<float>> feats;  // (T, n_feat)
  std::vector<int64_t> frames;
  std::map<std::string, int64_t> index;
  int64_t add(const std::string& cache_dir, const std::string& id, const std::string& preset,
              int64_t n_feat) {
    auto it = index.find(id);
    if (it != index.end()) return it->second;
    int64_t T = 0;
    feats.push_back(read_music_features(cache_dir, id, preset, n_feat, &T));
    frames.push_back(T);
    ids.push_back(id);
    index[id] = static_cast<int64_t>(ids.size()) - 1;
    return index[id];
  }
};

Songs songs_of(const data::Cache& cache, const std::vector<std::string>& seqs,
               const std::string& preset, int64_t n_feat) {
  Songs s;
  for (const auto& q : seqs) s.add(cache.dir(), cache.music_of(q), preset, n_feat);
  return s;
}

std::vector<Tensor> song_tensors(const Songs& s, int64_t n_feat) {
  std::vector<Tensor> out;
  for (size_t i = 0; i < s.ids.size(); ++i)
    out.push_back(Tensor::from_data({s.frames[i], n_feat}, s.feats[i].data()));
  return out;
}

class M2cTask : public Task {
 public:
  M2cTask(const RunConfig& c, bool resume) : cfg_(c), model_(fresh_model(c, resume)) {
    const auto& m = c.model.m2c;
    const auto& d = c.m2c_data;
    data::Cache cache(d.source.cache);
    train_ = songs_of(cache, cache.split(d.source.train_split), d.preset, m.n_feat);
    val_ = songs_of(cache, split_or_empty(cache, d.source.val_split), d.preset, m.n_feat);
    make_items(train_, train_items_);
    make_items(val_, val_items_);
    if (train_items_.empty()) {
      const int64_t longest = train_.frames.empty() ? 0 : *std::max_element(train_.frames.begin(), train_.frames.end());
      M2C_FAIL("m2c: every train song is shorter than one window (", m.window,
               " frames at 7.5 fps); the longest has ", longest, " frames");
    }
    if (m.new_norm) model_.m2c->set_norm_stats(models::compute_norm_stats(song_tensors(train_, m.n_feat), m.norm_min_std));
    if (m.new_norm && m.norm_stats == "split") {  // the held-out split's own statistics, for generation
      M2C_CHECK(!val_.ids.empty(), "m2c: model.norm_stats \"split\" needs the held-out songs of data.val_split (now '",
                d.source.val_split, "')");
      split_norm_ = models::compute_norm_stats(song_tensors(val_, m.n_feat), m.norm_min_std);
    }
    log_info("m2c: ", train_.ids.size(), " train songs, ", train_items_.size(), " windows; ",
             val_items_.size(), " val windows");
  }
  std::string type() const override { return "m2c"; }
  nn::ParamList params() override { return model_.params(); }
  int64_t train_size() const override { return static_cast<int64_t>(train_items_.size()); }
  int64_t val_size() const override { return static_cast<int64_t>(val_items_.size()); }
  StepOutput train_step(std::span<const int64_t> idx, const StepInfo& info, Rng&) override {
    model_.train();
    models::M2cOutput out = model_.m2c->forward(batch(train_, train_items_, idx), info.shard);
    return {out.losses.total, drop_total(out.losses)};
  }
  LossTerms val_step(std::span<const int64_t> idx, Rng& rng) override {
    return val_step_shard(idx, models::Shard{}, rng);
  }
  LossTerms val_step_shard(std::span<const int64_t> idx, const models::Shard& shard, Rng&) override {
    autograd::NoGradGuard g;
    model_.eval();
    models::M2cOutput out = model_.m2c->forward(batch(val_, val_items_, idx), shard);
    model_.train();
    return with_loss(out.losses);
  }
  std::map<std::string, io::NdArray> save_state() override {  // -> state.norm_split.{mean,std}
    if (!split_norm_.mean.defined()) return {};
    const int64_t F = cfg_.model.m2c.n_feat;
    return {{"norm_split.mean", io::make_f32({F}, split_norm_.mean.data())},
            {"norm_split.std", io::make_f32({F}, split_norm_.std.data())}};
  }

 private:
  void make_items(const Songs& s, std::vector<std::pair<int64_t, int64_t>>& items) const {
    const int64_t W = cfg_.model.m2c.window;
    for (size_t i = 0; i < s.ids.size(); ++i) {
      if (s.frames[i] < W) log_warn("m2c: song '", s.ids[i], "' (", s.frames[i],
                                    " frames) is shorter than one window (", W, "); skipped");
      for (int64_t st = 0; st + W <= s.frames[i]; st += cfg_.m2c_data.stride)
        items.emplace_back(static_cast<int64_t>(i), st);
    }
  }
  Tensor batch(const Songs& s, const std::vector<std::pair<int64_t, int64_t>>& items,
               std::span<const int64_t> idx) const {
    const int64_t W = cfg_.model.m2c.window, F = cfg_.model.m2c.n_feat;
    const int64_t B = static_cast<int64_t>(idx.size());
    Tensor x = Tensor::empty({B, W, F});
    for (int64_t b = 0; b < B; ++b) {
      const auto& [song, st] = items[static_cast<size_t>(idx[b])];
      std::memcpy(x.data() + b * W * F, s.feats[song].data() + st * F, sizeof(float) * W * F);
    }
    return x;
  }
  RunConfig cfg_;
  models::Model model_;
  Songs train_, val_;
  std::vector<std::pair<int64_t, int64_t>> train_items_, val_items_;
  models::NormStats split_norm_;  // norm_stats "split": statistics of data.val_split
};

// ---------------------------------------------------------------------------------------------
// SM-GPT / Motion GPT: pose codes of the GPT windows + music features or M2C codes.
class GptTask : public Task {
 public:
  // codes_run: TrainRunOptions::pose_codes_run (the stage-1 run of data.pose_vqvae_run), or "".
  GptTask(const RunConfig& c, bool resume, const std::string& codes_run)
      : cfg_(c), model_(fresh_model(c, resume)) {
    const auto& g = c.model.smgpt;
    const auto& d = c.gpt_data;
    RunConfig pcfg;
    pose_ = load_trained_model(codes_run.empty() ? d.pose_vqvae_run : codes_run, "pose_vqvae", &pcfg);
    const auto& pm = pcfg.model.pose_vqvae;
    if (!codes_run.empty())
      log_info("smgpt: pose codes from '", codes_run, "' (the encoder and codebook of '",
               d.pose_vqvae_run, "', which is still training)");
    else if (pm.stage != 2)
      log_warn("smgpt: the pose VQ-VAE run '", d.pose_vqvae_run,
               "' is stage 1 (no root velocity); generated dances will not travel");
    M2C_CHECK(pm.l_bins == g.vocab_up && pm.l_bins == g.vocab_down, "smgpt: model.vocab_up/down (",
              g.vocab_up, "/", g.vocab_down, ") must equal the pose VQ-VAE's l_bins ", pm.l_bins,
              " (run '", d.pose_vqvae_run, "')");
    M2C_CHECK(d.windows.dance_window == d.windows.music_window * pm.hop() &&
                  d.windows.rate_ratio == pm.hop(),
              "smgpt: data.windows (dance ", d.windows.dance_window, ", music ", d.windows.music_window,
              ", rate_ratio ", d.windows.rate_ratio, ") do not match the pose VQ-VAE hop ", pm.hop());
    M2C_CHECK(d.windows.music_window - 1 <= g.block_size, "smgpt: data.windows.music_window - 1 = ",
              d.windows.music_window - 1, " tokens exceed model.block_size ", g.block_size);
    codes_ = g.music_entry == "codes";
    n_feat_ = g.n_music;
    if (codes_) {
      RunConfig mcfg;
      m2c_ = load_trained_model(d.m2c_run, "m2c", &mcfg);
      M2C_CHECK(mcfg.m2c_data.preset == d.preset, "smgpt: the M2C run '", d.m2c_run,
                "' was trained on preset '", mcfg.m2c_data.preset, "', this config reads '", d.preset, "'");
      M2C_CHECK(mcfg.model.m2c.n_codes == g.n_codes, "smgpt: model.n_codes ", g.n_codes,
                " != the M2C run's n_codes ", mcfg.model.m2c.n_codes);
      n_feat_ = mcfg.model.m2c.n_feat;
      if (d.new_norm) log_warn("smgpt: data.new_norm applies to the dense entry only; the M2C run's own normalisation is used");
    }
    data::Cache cache(d.source.cache);
    load(cache, cache.split(d.source.train_split), train_);
    load(cache, split_or_empty(cache, d.source.val_split), val_);
    M2C_CHECK(!train_.items.empty(), "smgpt: no GPT window in the '", d.source.train_split,
              "' split of '", d.source.cache, "' (dance ", d.windows.dance_window, " frames, music ",
              d.windows.music_window, " frames)");
    if (!codes_ && d.new_norm) {
      norm_ = models::compute_norm_stats(song_tensors(train_.songs, n_feat_), d.norm_min_std);
      normalise(train_.songs);
      normalise(val_.songs);
    }
    if (codes_) {
      song_codes(train_);
      song_codes(val_);
    }
    log_info("smgpt (", g.music_entry, g.res_sampling ? ", residual sampling" : "", "): ",
             train_.items.size(), " train windows, ", val_.items.size(), " val windows");
  }
  std::string type() const override { return "smgpt"; }
  nn::ParamList params() override { return model_.params(); }
  int64_t train_size() const override { return static_cast<int64_t>(train_.items.size()); }
  int64_t val_size() const override { return static_cast<int64_t>(val_.items.size()); }

  StepOutput train_step(std::span<const int64_t> idx, const StepInfo& info, Rng& rng) override {
    model_.train();
    const auto& g = cfg_.model.smgpt;
    const float w = g.res_sampling ? models::kl_weight(g, info.step, info.total_steps) : 1.f;
    models::GptBatch gb = batch(train_, idx);
    gb.shard = info.shard;  // dropout counters and residual-sampling noise by global sample
    if (cfg_.gpt_data.code_noise > 0.f)
      models::add_code_noise(gb, cfg_.gpt_data.code_noise, rng.next_u64(), cfg_.model.smgpt);
    models::GptOutput out = model_.smgpt->forward(gb, rng, w);
    return {out.losses.total, drop_total(out.losses)};
  }
  LossTerms val_step(std::span<const int64_t> idx, Rng& rng) override {
    return val_step_shard(idx, models::Shard{}, rng);
  }
  LossTerms val_step_shard(std::span<const int64_t> idx, const models::Shard& shard, Rng& rng) override {
    autograd::NoGradGuard g;
    model_.eval();
    models::GptBatch gb = batch(val_, idx);
    gb.shard = shard;
    models::GptOutput out = model_.smgpt->forward(gb, rng, cfg_.model.smgpt.kl_max_weight);
    model_.train();
    return with_loss(out.losses);
  }
  std::map<std::string, io::NdArray> save_state() override {
    std::map<std::string, io::NdArray> st;
    if (norm_.mean.defined()) {
      st["music_norm.mean"] = io::make_f32({n_feat_}, norm_.mean.data());
      st["music_norm.std"] = io::make_f32({n_feat_}, norm_.std.data());
    }
    return st;
  }

 private:
  struct Item {
    int64_t song, music_start;
    std::vector<int64_t> up, down;  // music_window codes each
  };
  struct Split {
    Songs songs;
    std::vector<std::vector<int64_t>> codes;  // per song (T, 2) M2C codes
    std::vector<Item> items;
  };

  void load(const data::Cache& cache, const std::vector<std::string>& names, Split& s) {
    const auto& w = cfg_.gpt_data.windows;
    const int64_t DW = w.dance_window, MW = w.music_window;
    std::vector<float> pending;  // dance windows waiting to be encoded, (n, DW, 72)
    std::vector<Item> pending_items;
    auto flush = [&] {
      if (pending_items.empty()) return;
      const int64_t n = static_cast<int64_t>(pending_items.size());
      Tensor x = Tensor::from_data({n, DW, 72}, pending.data());
      models::PoseCodes pc = pose_.pose_vqvae->encode(x);
      for (int64_t i = 0; i < n; ++i) {
        Item& it = pending_items[static_cast<size_t>(i)];
        it.up.assign(pc.up.data() + i * MW, pc.up.data() + (i + 1) * MW);
        it.down.assign(pc.down.data() + i * MW, pc.down.data() + (i + 1) * MW);
        s.items.push_back(std::move(it));
      }
      pending.clear();
      pending_items.clear();
    };
    for (const auto& q : names) {
      int64_t T = 0;
      std::vector<float> rep = load_rep(cache, q, motion::RootMode::kVelocity, &T);
      for (int64_t t = 0; t < T; ++t) rep[t * 72] = rep[t * 72 + 1] = rep[t * 72 + 2] = 0.f;  // §3.2 step 1
      const int64_t song = s.songs.add(cache.dir(), cache.music_of(q), cfg_.gpt_data.preset, n_feat_);
      for (const auto& gw : motion::gpt_windows(T, s.songs.frames[song], w)) {
        pending.insert(pending.end(), rep.begin() + gw.dance_start * 72,
                       rep.begin() + (gw.dance_start + DW) * 72);
        pending_items.push_back({song, gw.music_start, {}, {}});
        if (pending_items.size() == 64) flush();
      }
    }
    flush();
  }
  void normalise(Songs& s) const {
    for (auto& f : s.feats)
      for (size_t i = 0; i < f.size(); ++i) {
        const size_t d = i % static_cast<size_t>(n_feat_);
        f[i] = (f[i] - norm_.mean.data()[d]) / norm_.std.data()[d];
      }
  }
  void song_codes(Split& s) const {
    for (size_t i = 0; i < s.songs.ids.size(); ++i) {
      Tensor song = Tensor::from_data({s.songs.frames[i], n_feat_}, s.songs.feats[i].data());
      IndexTensor c = m2c_.m2c->extract_codes(song);
      s.codes.emplace_back(c.data(), c.data() + 2 * s.songs.frames[i]);
    }
  }
  models::GptBatch batch(const Split& s, std::span<const int64_t> idx) const {
    const int64_t B = static_cast<int64_t>(idx.size());
    const int64_t t = cfg_.gpt_data.windows.music_window - 1;
    models::GptBatch b;
    std::vector<int64_t> xu(B * t), xd(B * t), yu(B * t), yd(B * t), mc;
    if (codes_) mc.resize(static_cast<size_t>(B * t * 2));
    else b.music = Tensor::empty({B, t, n_feat_});
    for (int64_t i = 0; i < B; ++i) {
      const Item& it = s.items[static_cast<size_t>(idx[i])];
      for (int64_t j = 0; j < t; ++j) {
        xu[i * t + j] = it.up[j];
        xd[i * t + j] = it.down[j];
        yu[i * t + j] = it.up[j + 1];
        yd[i * t + j] = it.down[j + 1];
      }
      const int64_t m0 = it.music_start + 1;  // cond = music[1:30]
      if (codes_) {
        const auto& sc = s.codes[static_cast<size_t>(it.song)];
        std::copy(sc.begin() + m0 * 2, sc.begin() + (m0 + t) * 2, mc.begin() + i * t * 2);
      } else {
        std::memcpy(b.music.data() + i * t * n_feat_, s.songs.feats[it.song].data() + m0 * n_feat_,
                    sizeof(float) * t * n_feat_);
      }
    }
    b.x_up = IndexTensor({B, t}, xu);
    b.x_down = IndexTensor({B, t}, xd);
    b.y_up = IndexTensor({B, t}, yu);
    b.y_down = IndexTensor({B, t}, yd);
    if (codes_) b.music_codes = IndexTensor({B, t, 2}, mc);
    return b;
  }

  RunConfig cfg_;
  models::Model model_;
  models::Model pose_, m2c_;
  bool codes_ = false;
  int64_t n_feat_ = 438;
  models::NormStats norm_;
  Split train_, val_;
};

}  // namespace

std::unique_ptr<Task> make_task(const RunConfig& c, bool resume, const TrainRunOptions& opts) {
  if (c.type() == "pose_vqvae") return std::make_unique<PoseVqvaeTask>(c, resume);
  if (c.type() == "m2c") return std::make_unique<M2cTask>(c, resume);
  if (c.type() == "smgpt") return std::make_unique<GptTask>(c, resume, opts.pose_codes_run);
  models::check_model_type(c.type());
  M2C_FAIL("make_task: no task for model type '", c.type(), "'");
}

}  // namespace m2c::train
