// m2c train --estimate (estimate.h).
#include "m2c/train/estimate.h"

#include <algorithm>
#include <cmath>
#include <optional>
#include <sstream>

#include "m2c/base/error.h"
#include "m2c/base/log.h"
#include "m2c/base/measure.h"
#include "m2c/base/parallel.h"
#include "m2c/base/rng.h"
#include "m2c/models/registry.h"
#include "m2c/ops/ops.h"
#include "m2c/optim/optim.h"

namespace m2c::train {

namespace {

std::string fmt(double v, int prec) {
  std::ostringstream os;
  os.setf(std::ios::fixed);
  os.precision(prec);
  os << v;
  return os.str();
}

std::string duration_str(double s) {
  if (s < 120) return fmt(s, 1) + " s";
  if (s < 2 * 3600) return fmt(s / 60, 1) + " min";
  if (s < 2 * 86400) return fmt(s / 3600, 1) + " h";
  return fmt(s / 86400, 1) + " days";
}

std::string bytes_str(double b) {
  if (b < 1e9) return fmt(b / 1e6, 1) + " MB";
  return fmt(b / 1e9, 2) + " GB";
}

// The pose VQ-VAE batch as `m2c train` builds it: losses only, and the down codes when set.
models::PoseBatch trainer_pose_batch(const RandomBatch& b) {
  models::PoseBatch pb{b.x};
  pb.losses_only = true;
  pb.down_codes = b.down_codes;
  return pb;
}

// One training step on random inputs of the configured shapes (no data, no frozen models).
class RandomBatchStep {
 public:
  explicit RandomBatchStep(const RunConfig& c) : rng_(static_cast<uint64_t>(c.train.seed)) {
    Rng init(static_cast<uint64_t>(c.train.seed));
    m_ = models::create_model(c.model, init);
    m_.train();
    opt_.emplace(nn::trainable(m_.params()), c.train.optim);
    const int64_t T = c.type() == "smgpt" ? c.model.smgpt.block_size
                      : c.type() == "m2c"   ? c.model.m2c.window
                                            : c.pose_data.windows.window;
    batch_ = random_batch(c.model, c.train.batch_size, T, rng_);
    if (c.type() == "pose_vqvae" && c.model.pose_vqvae.stage == 2)  // encoded once, as the trainer does
      batch_.down_codes = m_.pose_vqvae->encode_down(batch_.x);
  }
  void step() {
    opt_->zero_grad();
    if (batch_.type == "pose_vqvae")  // the trainer's fused step (stage 1: halves side by side)
      m_.pose_vqvae->forward_backward(trainer_pose_batch(batch_), rng_);
    else
      random_batch_losses(m_, batch_, rng_).total.backward();
    opt_->step();
  }

 private:
  Rng rng_;
  models::Model m_;
  std::optional<optim::Adam> opt_;
  RandomBatch batch_;
};

}  // namespace

RandomBatch random_batch(const models::ModelConfig& m, int64_t B, int64_t T, Rng& rng) {
  M2C_CHECK(B >= 1 && T >= 1, "random_batch: batch ", B, " x ", T, " steps must be >= 1");
  RandomBatch b;
  b.type = m.type;
  if (m.type == "smgpt") {
    const auto& g = m.smgpt;
    auto codes = [&](int v, int64_t last) {
      std::vector<int64_t> x(static_cast<size_t>(B * T * last));
      for (auto& e : x) e = static_cast<int64_t>(rng.randint(static_cast<uint64_t>(v)));
      return last == 1 ? tensor::IndexTensor(tensor::Shape{B, T}, x) : tensor::IndexTensor(tensor::Shape{B, T, last}, x);
    };
    b.gpt.x_up = codes(g.vocab_up, 1);
    b.gpt.x_down = codes(g.vocab_down, 1);
    b.gpt.y_up = codes(g.vocab_up, 1);
    b.gpt.y_down = codes(g.vocab_down, 1);
    if (g.music_entry == "codes")
      b.gpt.music_codes = codes(g.n_codes, 2);
    else
      b.gpt.music = tensor::Tensor::randn(tensor::Shape{B, T, g.n_music}, rng);
  } else if (m.type == "m2c") {
    b.x = tensor::Tensor::randn(tensor::Shape{B, T, m.m2c.n_feat}, rng);
  } else {
    M2C_CHECK(m.type == "pose_vqvae", "random_batch: unknown model type '", m.type, "'");
    b.x = tensor::Tensor::randn(tensor::Shape{B, T, 72}, rng);
  }
  return b;
}

models::Losses random_batch_losses(models::Model& m, const RandomBatch& b, Rng& rng) {
  if (b.type == "smgpt") return m.smgpt->forward(b.gpt, rng).losses;
  if (b.type == "m2c") return m.m2c->forward(b.x).losses;
  return m.pose_vqvae->forward(models::PoseBatch{b.x}, rng).losses;
}

int64_t aistpp_train_items(const RunConfig& c) {
  // The README's basis (AIST++ train split, 952 sequences, Bailando's windows): 447 steps of 32
  // (stage 1, stride 40), 8.4 k of 8 (stage 2, stride 8), 1.26 k of 32 (M2C), 371 of 32 (GPT).
  if (c.type() == "pose_vqvae") return c.model.pose_vqvae.stage == 2 ? 67200 : 14304;
  if (c.type() == "m2c") return 40320;
  return 11872;
}

RunEstimate estimate_run(const RunConfig& c, const EstimateOptions& o) {
  M2C_CHECK(o.steps >= 1 && o.warmup >= 0, "--estimate: needs >= 1 timed step and >= 0 warm-up steps");
  const tensor::Precision precision = ops::precision_from_name(c.train.precision, "train.precision");
  if (c.train.threads > 0) set_num_threads(c.train.threads);
  RunEstimate e;
  e.type = c.type();
  e.precision = c.train.precision;
  e.threads = num_threads();
  const bool bf16 = precision == tensor::Precision::bf16;
  const ops::PrecisionScope scope(precision);
  std::function<void()> one_step;
  std::unique_ptr<Task> task;
  std::optional<optim::Adam> opt;
  std::optional<RandomBatchStep> rb;
  Rng model_rng(static_cast<uint64_t>(c.train.seed));
  std::vector<int64_t> order;
  int64_t cursor = 0;
  try {
    task = make_task(c, false);
    e.real_data = task->train_size() > 0;
    if (!e.real_data) e.data_note = "the config's data has no train items";
  } catch (const Error& err) {
    e.data_note = err.what();
  }
  if (e.real_data) {
    e.items = task->train_size();
    opt.emplace(task->trainable_params(), c.train.optim);
    order = epoch_order(e.items, c.train.sampler, c.train.seed, 0);
    one_step = [&] {
      const int64_t B = std::min<int64_t>(c.train.batch_size, e.items);
      std::vector<int64_t> idx;
      for (int64_t i = 0; i < B; ++i) idx.push_back(order[(cursor + i) % e.items]);
      cursor += B;
      opt->zero_grad();
      StepInfo info{0, 1, 0};
      StepOutput out = task->train_step(idx, info, model_rng);
      if (!out.backpropagated) out.loss.backward();
      opt->step();
      task->after_step(info);
    };
  } else {
    e.items = o.items > 0 ? o.items : aistpp_train_items(c);
    e.data_note = str_cat("data not used (", e.data_note, "); random batches of the configured shapes, ",
                          o.items > 0 ? "an epoch of " + std::to_string(e.items) + " items (--estimate-items)"
                                      : "an epoch of " + std::to_string(e.items) +
                                            " items (AIST++'s train split; --estimate-items to change)");
    rb.emplace(c);
    one_step = [&] { rb->step(); };
  }
  auto timed_step = [&] {
    std::optional<ops::Bf16WeightCache> wc;
    if (bf16) wc.emplace();
    const double t0 = now_s();
    one_step();
    return now_s() - t0;
  };
  for (int i = 0; i < o.warmup; ++i) timed_step();
  std::vector<double> t;
  for (int i = 0; i < o.steps; ++i) t.push_back(timed_step());
  e.ms_per_step = 1e3 * median(t);
  e.steps_per_epoch = batches_per_epoch(e.items, c.train.batch_size, c.train.drop_last);
  e.total_steps = e.steps_per_epoch * c.train.epochs;
  if (c.train.max_steps > 0) e.total_steps = std::min<int64_t>(e.total_steps, c.train.max_steps);
  e.wall_seconds = 1e-3 * e.ms_per_step * static_cast<double>(e.total_steps);
  e.peak_rss_bytes = peak_rss_bytes();
  const ResourceEstimate r = estimate_resources(c);
  e.params = r.params;
  e.frozen_params = r.frozen_params;
  e.checkpoint_bytes = 12.0 * static_cast<double>(r.params);  // weights + 2 Adam moments, f32
  const int64_t epochs = c.train.epochs;
  int64_t kept = 0;
  if (c.train.keep_every > 0)
    for (int64_t ep = 1; ep <= epochs; ++ep) kept += ep == 1 || ep % c.train.keep_every == 0;
  e.checkpoint_files = 1 + kept;
  return e;
}

io::Json RunEstimate::json() const {
  return {{"type", type},
          {"precision", precision},
          {"threads", threads},
          {"real_data", real_data},
          {"data", data_note},
          {"items_per_epoch", items},
          {"steps_per_epoch", steps_per_epoch},
          {"total_steps", total_steps},
          {"ms_per_step", ms_per_step},
          {"wall_seconds", wall_seconds},
          {"peak_rss_bytes", peak_rss_bytes},
          {"checkpoint_bytes", checkpoint_bytes},
          {"checkpoint_files", checkpoint_files},
          {"disk_bytes", checkpoint_bytes * static_cast<double>(checkpoint_files)},
          {"params", params},
          {"frozen_params", frozen_params}};
}

std::string RunEstimate::text() const {
  std::ostringstream os;
  os << "estimate of a " << type << " run (" << precision << ", " << threads << " threads; "
     << fmt(params / 1e6, 2) << " M params";
  if (frozen_params) os << " + " << fmt(frozen_params / 1e6, 2) << " M frozen";
  os << ")\n";
  os << "  data:            " << (real_data ? "the config's own (" + std::to_string(items) + " train items)" : data_note)
     << "\n";
  os << "  steps:           " << steps_per_epoch << " per epoch, " << total_steps << " in all\n";
  os << "  time per step:   " << fmt(ms_per_step, 1) << " ms (median of the timed steps, after warm-up)\n";
  os << "  projected wall:  " << duration_str(wall_seconds) << " at " << threads
     << " threads (training steps only; validation, checkpoint writes and data loading not counted)\n";
  os << "  peak memory:     " << bytes_str(peak_rss_bytes) << " (peak RSS of these steps)\n";
  os << "  checkpoint disk: " << bytes_str(checkpoint_bytes) << " per file x " << checkpoint_files
     << (checkpoint_files == 1 ? " file" : " files (checkpoint.safetensors + kept snapshots)") << " = "
     << bytes_str(checkpoint_bytes * static_cast<double>(checkpoint_files)) << "\n";
  return os.str();
}

}  // namespace m2c::train
