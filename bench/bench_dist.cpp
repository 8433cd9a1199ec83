// m2c_bench dist: data-parallel step time and allreduce time (issue #8). Run it alone (1 rank) or
// under `mpirun -np N` (one process per rank; OpenMP threads per rank from --threads). Every rank
// builds the same model (same seed) and the same global batch of the train-step preset (shapes of
// ../shared/bench/torch_*.py, as bench_train_step.cpp), takes its shard (dist::shard_range),
// runs forward + weighted backward (the pose VQ-VAE's EMA statistics reduced inside, as in
// training), then ONE allreduce of the flat gradient buffer, then Adam. Rank 0 prints one JSON
// line: step ms (wall, incl. waiting for the slowest rank), compute ms (forward + backward),
// allreduce ms (after a barrier: the collective alone, incl. packing), the gradient bytes and the
// implied allreduce bus bandwidth 2 (N-1)/N bytes / time.
#include <cstdio>
#include <cstring>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench.h"
#include "m2c/apps/args.h"
#include "m2c/base/error.h"
#include "m2c/base/parallel.h"
#include "m2c/dist/comm.h"
#include "m2c/models/registry.h"
#include "m2c/ops/ops.h"
#include "m2c/optim/optim.h"

namespace m2c::bench {

using tensor::IndexTensor;
using tensor::Shape;
using tensor::Tensor;

int bench_dist(const std::vector<std::string>& argv) {
  apps::Args a("dist", "data-parallel step and allreduce time per step (run under mpirun -np N)");
  a.option("model", "gpt|pose_vqvae", "model", true)
      .option("size", "tiny|small|full", "shape preset of ../shared/bench/README.md", true)
      .option("threads", "N", "OpenMP threads per rank", false, "1")
      .option("steps", "S", "timed steps", false, "10")
      .option("warmup", "W", "untimed warm-up steps", false, "2");
  if (!a.parse(argv)) {
    std::printf("%s", a.usage().c_str());
    return 0;
  }
  const std::string model = a.get("model"), size = a.get("size");
  M2C_CHECK(model == "gpt" || model == "pose_vqvae", "dist: --model must be gpt or pose_vqvae, got '", model, "'");
  M2C_CHECK(size == "tiny" || size == "small" || size == "full", "dist: --size must be tiny, small or full");
  const int threads = a.get_int("threads"), steps = a.get_int("steps"), warmup = a.get_int("warmup");
  M2C_CHECK(threads >= 1 && steps >= 1 && warmup >= 0, "dist: bad --threads/--steps/--warmup");
  set_num_threads(threads);
  dist::Comm& comm = dist::world();
  const int ranks = comm.size();

  // The train-step presets (bench_train_step.cpp).
  const int si = size == "tiny" ? 0 : size == "small" ? 1 : 2;
  models::ModelConfig cfg;
  optim::AdamConfig adam;
  adam.beta1 = 0.5;
  int B = 0, T = 0;
  if (model == "gpt") {
    cfg.type = "smgpt";
    const int layers[3] = {2, 4, 6}, heads[3] = {4, 8, 12}, width[3] = {128, 256, 768}, batch[3] = {16, 32, 32};
    cfg.smgpt.n_layer_base = cfg.smgpt.n_layer_head = layers[si];
    cfg.smgpt.n_head = heads[si];
    cfg.smgpt.n_embd = width[si];
    B = batch[si];
    T = cfg.smgpt.block_size;
    adam.kind = "adamw";
    adam.lr = 3e-4;
  } else {
    cfg.type = "pose_vqvae";
    const int width[3] = {64, 128, 512}, batch[3] = {8, 32, 32};
    cfg.pose_vqvae.width = cfg.pose_vqvae.emb_width = width[si];
    B = batch[si];
    T = 240;
    adam.lr = 3e-5;
  }
  Rng init(0), data(1);
  models::Model m = models::create_model(cfg, init);
  m.train();
  optim::Adam opt(nn::trainable(m.params()), adam);
  int64_t n_grad = 0;
  for (const auto& p : opt.params()) n_grad += p.var.numel();
  std::vector<float> flat(static_cast<size_t>(n_grad));

  const dist::Range sh = dist::shard_range(B, comm.rank(), ranks);
  M2C_CHECK(sh.size() > 0, "dist: global batch ", B, " has no sample for rank ", comm.rank(), " of ", ranks);
  const int64_t b = sh.size();
  models::Shard shard;
  if (ranks > 1) {
    shard = {sh.begin, B, b, [&comm](std::span<double> buf) { comm.allreduce_sum(buf); }};
  }
  // The global batch, this rank's rows.
  models::GptBatch gb;
  Tensor x;
  if (model == "gpt") {
    auto codes = [&](int v) {
      std::vector<int64_t> c(static_cast<size_t>(B * T));
      for (auto& e : c) e = static_cast<int64_t>(data.randint(static_cast<uint64_t>(v)));
      return IndexTensor(Shape{b, T}, std::vector<int64_t>(c.begin() + sh.begin * T, c.begin() + sh.end * T));
    };
    gb.x_up = codes(cfg.smgpt.vocab_up);
    gb.x_down = codes(cfg.smgpt.vocab_down);
    gb.y_up = codes(cfg.smgpt.vocab_up);
    gb.y_down = codes(cfg.smgpt.vocab_down);
    const Tensor music = Tensor::randn(Shape{B, T, cfg.smgpt.n_music}, data);
    gb.music = Tensor::from_data(Shape{b, T, cfg.smgpt.n_music}, music.data() + sh.begin * T * cfg.smgpt.n_music);
    gb.shard = shard;
  } else {
    const Tensor all = Tensor::randn(Shape{B, T, 72}, data);
    x = Tensor::from_data(Shape{b, T, 72}, all.data() + sh.begin * T * 72);
  }
  const float w = static_cast<float>(b) / static_cast<float>(B);
  Rng rng(2);
  std::vector<double> t_step, t_compute, t_ar;
  for (int i = 0; i < warmup + steps; ++i) {
    comm.barrier();
    const double t0 = now_s();
    opt.zero_grad();
    models::Losses l = model == "gpt" ? m.smgpt->forward(gb, rng).losses
                                      : m.pose_vqvae->forward(models::PoseBatch{x, shard}, rng).losses;
    ops::mul_scalar(l.total, w).backward();
    const double t1 = now_s();
    comm.barrier();
    const double t2 = now_s();
    if (ranks > 1) {
      size_t off = 0;
      for (const auto& p : opt.params()) {
        if (!p.var.grad().defined()) continue;
        std::memcpy(flat.data() + off, p.var.grad().data(), sizeof(float) * static_cast<size_t>(p.var.numel()));
        off += static_cast<size_t>(p.var.numel());
      }
      comm.allreduce_sum(std::span<float>(flat.data(), off));
      off = 0;
      for (const auto& p : opt.params()) {
        if (!p.var.grad().defined()) continue;
        std::memcpy(p.var.impl()->grad.data(), flat.data() + off, sizeof(float) * static_cast<size_t>(p.var.numel()));
        off += static_cast<size_t>(p.var.numel());
      }
    }
    const double t3 = now_s();
    opt.step();
    const double t4 = now_s();
    if (i < warmup) continue;
    t_step.push_back(t4 - t0);
    t_compute.push_back(t1 - t0);
    t_ar.push_back(t3 - t2);
  }
  if (comm.is_root()) {
    const double ar = median(t_ar), bytes = 4.0 * static_cast<double>(n_grad);
    nlohmann::json r;
    r["model"] = model;
    r["size"] = size;
    r["global_batch"] = B;
    r["ranks"] = ranks;
    r["backend"] = comm.backend();
    r["threads_per_rank"] = threads;
    r["ms_per_step_median"] = 1e3 * median(t_step);
    r["compute_ms_median"] = 1e3 * median(t_compute);
    r["allreduce_ms_median"] = 1e3 * ar;
    r["grad_mb"] = bytes / 1e6;
    if (ranks > 1 && ar > 0) r["allreduce_bus_gb_per_s"] = 2.0 * (ranks - 1) / ranks * bytes / ar / 1e9;
    r["steps"] = steps;
    r["peak_rss_mb"] = peak_rss_mb();
    std::printf("%s\n", r.dump().c_str());
  }
  return 0;
}

}  // namespace m2c::bench
