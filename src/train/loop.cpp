// The generic training loop: sampler, schedule, Adam, metrics, validation, checkpoints, resume.
#include "m2c/train/loop.h"

#include <algorithm>
#include <cmath>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <functional>
#include <memory>
#include <optional>
#include <sstream>

#include "m2c/base/log.h"
#include "m2c/base/measure.h"
#include "m2c/base/parallel.h"
#include "m2c/io/file.h"
#include "m2c/ops/ops.h"
#include "m2c/optim/checkpoint.h"

namespace m2c::train {

namespace {

constexpr const char* kBatchKey = "loop.batch_in_epoch";

io::NdArray i64_scalar(int64_t v) {
  io::NdArray a;
  a.dtype = io::DType::kI64;
  a.bytes.resize(8);
  std::memcpy(a.bytes.data(), &v, 8);
  return a;
}

// Keys of the "train" section that may differ between a run and its resumption.
bool resumable_difference(const std::string& key) {
  static const char* kFree[] = {"epochs",    "max_steps",  "log_every",  "checkpoint_every",
                                "keep_every", "val_every", "val_batches", "threads",
                                "max_memory_gb", "precision"};
  for (const char* k : kFree)
    if (key == k) return true;
  return false;
}

// First differing key path between two configs ("" when equal), skipping the free train keys.
std::string first_difference(const io::Json& a, const io::Json& b, const std::string& path) {
  if (a.is_object() && b.is_object()) {
    for (auto it = a.begin(); it != a.end(); ++it) {
      const std::string key = path.empty() ? it.key() : path + "." + it.key();
      if (path == "train" && resumable_difference(it.key())) continue;
      if (!b.contains(it.key())) return key;
      std::string d = first_difference(it.value(), b.at(it.key()), key);
      if (!d.empty()) return d;
    }
    for (auto it = b.begin(); it != b.end(); ++it) {
      if (path == "train" && resumable_difference(it.key())) continue;
      if (!a.contains(it.key())) return path.empty() ? it.key() : path + "." + it.key();
    }
    return "";
  }
  return a == b ? "" : (path.empty() ? std::string("<root>") : path);
}

// Drops metric lines whose "step" is beyond `step` (the resumed checkpoint's).
void truncate_metrics(const std::string& path, int64_t step) {
  if (!io::file_exists(path)) return;
  std::istringstream in(io::read_text_file(path));
  std::string line, kept;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    try {
      io::Json j = io::Json::parse(line);
      if (j.contains("step") && j["step"].is_number_integer() && j["step"].get<int64_t>() > step)
        continue;
    } catch (const io::Json::exception&) {
      continue;  // a torn last line of a killed run
    }
    kept += line + "\n";
  }
  io::atomic_write_text(path, kept);
}

// Epochs whose checkpoint is kept as checkpoint_e<epoch>: every keep_every-th, and the first.
bool kept_epoch(const LoopConfig& cfg, int64_t epoch) {
  return cfg.keep_every > 0 && epoch >= 1 && (epoch % cfg.keep_every == 0 || epoch == 1);
}

constexpr const char* kKillEnv = "M2C_TEST_KILL_AFTER";

// The test hook of loop.h: SIGKILL this process if $M2C_TEST_KILL_AFTER is "<point>:<epoch>".
void test_kill_point(const char* point, int64_t epoch) {
  const char* spec = std::getenv(kKillEnv);
  if (spec && str_cat(point, ":", epoch) == spec) std::raise(SIGKILL);
}

std::string format_bytes(int64_t b) {
  if (b < 1000000) return str_cat(b, " bytes");
  std::ostringstream os;
  os.setf(std::ios::fixed);
  os.precision(1);
  os << static_cast<double>(b) / 1e6 << " MB";
  return os.str();
}

// Removes the temp files killed atomic writes left in the run dir, and says so.
void remove_killed_temps(const std::string& run_dir) {
  const io::StaleTemps t = io::remove_stale_temps(run_dir);
  if (t.removed > 0)
    log_info("removed ", t.removed, t.removed == 1 ? " temp file" : " temp files", " of killed writes (",
             format_bytes(t.bytes), ") from '", run_dir, "'");
  for (const auto& [path, pid] : t.live) log_warn("left '", path, "': its writer, process ", pid, ", is running");
}

std::string format_status(const LossTerms& t) {
  std::ostringstream os;
  os.precision(4);
  for (size_t i = 0; i < t.size() && i < 4; ++i) os << (i ? " " : "") << t[i].first << " " << t[i].second;
  return os.str();
}

}  // namespace

nn::ParamList Task::trainable_params() { return nn::trainable(params()); }

std::vector<int64_t> epoch_order(int64_t n, const std::string& sampler, int64_t seed,
                                 int64_t epoch) {
  M2C_CHECK(n > 0, "epoch_order: no items");
  Rng rng(mix64(static_cast<uint64_t>(seed) * 0x9E3779B97F4A7C15ull + static_cast<uint64_t>(epoch)));
  std::vector<int64_t> order(static_cast<size_t>(n));
  if (sampler == "replacement") {
    for (auto& o : order) o = static_cast<int64_t>(rng.randint(static_cast<uint64_t>(n)));
  } else if (sampler == "shuffle") {
    for (int64_t i = 0; i < n; ++i) order[i] = i;
    for (int64_t i = n - 1; i > 0; --i) {  // Fisher-Yates
      const int64_t j = static_cast<int64_t>(rng.randint(static_cast<uint64_t>(i + 1)));
      std::swap(order[i], order[j]);
    }
  } else if (sampler == "sequential") {
    for (int64_t i = 0; i < n; ++i) order[i] = i;
  } else {
    M2C_FAIL("unknown sampler '", sampler, "'; allowed: replacement, shuffle, sequential");
  }
  return order;
}

int64_t batches_per_epoch(int64_t n, int batch_size, bool drop_last) {
  M2C_CHECK(batch_size > 0, "batch_size must be positive");
  return drop_last ? n / batch_size : (n + batch_size - 1) / batch_size;
}

double lr_at(const LoopConfig& cfg, int64_t epoch, int64_t step) {
  const int64_t t = cfg.schedule_unit == "step" ? step : epoch;
  return optim::scheduled_lr(cfg.schedule, cfg.optim.lr, t);
}

std::string checkpoint_path(const std::string& run_dir) { return run_dir + "/checkpoint.safetensors"; }
std::string epoch_checkpoint_path(const std::string& run_dir, int64_t epoch) {
  return str_cat(run_dir, "/checkpoint_e", epoch, ".safetensors");
}
std::string metrics_path(const std::string& run_dir) { return run_dir + "/metrics.jsonl"; }
std::string run_config_path(const std::string& run_dir) { return run_dir + "/config.json"; }

std::string resolve_checkpoint(const std::string& run_or_file) {
  if (run_or_file.size() > 12 && run_or_file.substr(run_or_file.size() - 12) == ".safetensors") {
    M2C_CHECK(io::file_exists(run_or_file), "checkpoint '", run_or_file, "' does not exist");
    return run_or_file;
  }
  const std::string p = checkpoint_path(run_or_file);
  M2C_CHECK(io::file_exists(p), "run '", run_or_file, "' has no checkpoint (", p,
            " missing): train it first");
  return p;
}

LoopResult run_loop(Task& task, const LoopConfig& cfg, const io::Json& config,
                    const std::string& run_dir, bool resume, dist::Comm* comm_in) {
  const double t_start = now_s();
  dist::Comm& comm = comm_in ? *comm_in : dist::world();
  const int ranks = comm.size(), me = comm.rank();
  const bool dp = ranks > 1, root = comm.is_root();
  if (cfg.threads > 0) set_num_threads(cfg.threads);
  // Without AVX512_BF16, bf16 runs the fp32 kernel (tensor::gemm says so once).
  const tensor::Precision precision = ops::precision_from_name(cfg.precision, "train.precision");
  const bool bf16 = precision == tensor::Precision::bf16;
  const ops::PrecisionScope precision_scope(precision);
  if (root) {
    io::make_dirs(run_dir);
    remove_killed_temps(run_dir);
    if (const char* k = std::getenv(kKillEnv))
      log_warn(kKillEnv, "='", k, "' is set: this process kills itself at that point (a test hook)");
  }
  const nn::ParamList params = task.params();
  optim::Adam opt(task.trainable_params(), cfg.optim);
  M2C_CHECK(!opt.params().empty(), "train ", task.type(), ": the model has no trainable parameters");
  Rng model_rng(mix64(static_cast<uint64_t>(cfg.seed) ^ 0x6d6f64656c5f726eull));
  optim::TrainState ts;
  ts.rngs = {{"model", &model_rng}};
  int64_t batch_in_epoch = 0;
  const std::string ck = checkpoint_path(run_dir);
  if (resume) {
    M2C_CHECK(io::file_exists(ck), "--resume: '", ck, "' does not exist (nothing to resume)",
              dp ? str_cat(" on rank ", me, " (data parallel: every rank reads it; use a shared file system)")
                 : std::string());
    io::Json stored = optim::load_checkpoint(ck, params, &opt, &ts);
    if (!stored.is_null()) {
      const std::string d = first_difference(stored, config, "");
      M2C_CHECK(d.empty(), "--resume: config key '", d, "' differs from the one of '", ck,
                "' (", stored.contains("type") ? stored["type"].dump() : std::string("?"),
                "); only train.{epochs,max_steps,log_every,...} may change");
    }
    auto it = ts.extra.find(kBatchKey);
    M2C_CHECK(it != ts.extra.end(), "--resume: '", ck, "' has no ", kBatchKey, " entry");
    batch_in_epoch = it->second.to_i64().at(0);
    ts.extra.erase(it);
    task.load_state(ts.extra);
    // m2c before issue 16 wrote checkpoint.safetensors first and copied it to checkpoint_e<N>
    // after: a kill in between lost the snapshot for good. The checkpoint holds its bytes.
    const std::string kept = epoch_checkpoint_path(run_dir, ts.epoch);
    if (root && batch_in_epoch == 0 && kept_epoch(cfg, ts.epoch) && !io::file_exists(kept)) {
      io::atomic_write(kept, io::read_file(ck));
      log_info("wrote the missing kept snapshot '", kept, "' from '", ck, "' (epoch ", ts.epoch, ")");
    }
    if (ts.epoch >= cfg.epochs) {
      log_info("run '", run_dir, "' is complete (epoch ", ts.epoch,
               ts.epoch == cfg.epochs ? str_cat(" of ", cfg.epochs) : str_cat("; train.epochs is ", cfg.epochs),
               "); nothing to train");
      LoopResult done;
      done.steps = ts.step;
      done.epoch = ts.epoch;
      done.already_complete = true;
      done.ranks = ranks;
      done.seconds = now_s() - t_start;
      return done;
    }
    if (root) truncate_metrics(metrics_path(run_dir), ts.step);
    log_info("resuming ", task.type(), " from '", ck, "' at step ", ts.step, ", epoch ", ts.epoch + 1,
             ", batch ", batch_in_epoch, dp ? str_cat(" on ", ranks, " ranks") : std::string());
  } else if (root) {
    // A fresh run replaces any previous metrics.
    io::atomic_write_text(metrics_path(run_dir), "");
  }

  const int64_t n = task.train_size();
  M2C_CHECK(n > 0, "train ", task.type(), ": the training split has no items (windows)");
  const int64_t nb = batches_per_epoch(n, cfg.batch_size, cfg.drop_last);
  M2C_CHECK(nb > 0, "train ", task.type(), ": ", n, " items make no full batch of ",
            cfg.batch_size, " with drop_last");
  const int64_t total_steps = static_cast<int64_t>(cfg.epochs) * nb;
  if (dp) {
    log_info("train ", task.type(), ": data parallel over ", ranks, " ranks (", comm.backend(),
             "), global batch ", cfg.batch_size, ", ", num_threads(), " threads per rank");
    if (cfg.batch_size < ranks)
      log_warn("train.batch_size ", cfg.batch_size, " < ", ranks, " ranks: some ranks idle every step");
  }

  std::ofstream metrics;
  if (root) {
    metrics.open(metrics_path(run_dir), std::ios::app);
    M2C_CHECK(metrics.good(), "cannot open '", metrics_path(run_dir), "' for writing");
  }

  // The flat gradient buffer of the data-parallel sum, and the shard callback of the models.
  std::vector<float> flat;
  if (dp) {
    int64_t total = 0;
    for (const auto& p : opt.params()) total += p.var.numel();
    flat.resize(static_cast<size_t>(total));
  }
  const std::function<void(std::span<double>)> reduce_d = [&comm](std::span<double> b) { comm.allreduce_sum(b); };
  // Shard of the global batch [lo, hi) of `order` for this rank: idx, and the model's view.
  struct ShardView {
    std::span<const int64_t> idx;
    models::Shard shard;
    double weight = 1.0;
  };
  auto shard_of = [&](const std::vector<int64_t>& ord, int64_t lo, int64_t hi) {
    ShardView v;
    const int64_t len = hi - lo;
    if (!dp) {
      v.idx = std::span<const int64_t>(ord.data() + lo, static_cast<size_t>(len));
      return v;
    }
    const dist::Range r = dist::shard_range(len, me, ranks);
    v.shard.global = len;
    v.shard.owned = r.size();
    v.shard.allreduce_sum = reduce_d;
    if (r.size() > 0) {
      v.shard.sample0 = r.begin;
      v.idx = std::span<const int64_t>(ord.data() + lo + r.begin, static_cast<size_t>(r.size()));
    } else {  // a stand-in: the batch's last item, weight 0
      v.shard.sample0 = len - 1;
      v.idx = std::span<const int64_t>(ord.data() + hi - 1, 1);
    }
    v.weight = static_cast<double>(r.size()) / static_cast<double>(len);
    return v;
  };
  // Replicas must stay bit-identical: compared (FNV-1a of every parameter) before each write.
  auto check_replicas = [&](int64_t step_now) {
    if (!dp) return;
    uint64_t h = 1469598103934665603ull;
    for (const auto& p : params) {
      const auto* b = reinterpret_cast<const unsigned char*>(p.var.data().data());
      for (int64_t i = 0; i < p.var.numel() * 4; ++i) h = (h ^ b[i]) * 1099511628211ull;
    }
    uint64_t h0 = h;
    comm.broadcast(std::as_writable_bytes(std::span<uint64_t>(&h0, 1)), 0);
    std::vector<double> bad = {h0 == h ? 0.0 : 1.0};
    comm.allreduce_sum(bad);
    M2C_CHECK(bad[0] == 0.0, "train ", task.type(), ": the weights of ", bad[0], " of ", ranks,
              " ranks differ from rank 0's at step ", step_now,
              " (the allreduce did not give every rank the same sum)");
  };

  // keep: also the snapshot checkpoint_e<epoch>, written first (the same bytes), so a kill
  // between the two leaves checkpoint.safetensors at its previous write: the resume redoes
  // this epoch and writes both again.
  auto save = [&](int64_t epoch, int64_t batch, bool keep) {
    check_replicas(ts.step);
    if (!root) return;
    ts.epoch = epoch;
    ts.extra = task.save_state();
    ts.extra[kBatchKey] = i64_scalar(batch);
    const std::vector<uint8_t> bytes = optim::checkpoint_bytes(params, &opt, ts, config);
    if (keep) {
      io::atomic_write(epoch_checkpoint_path(run_dir, epoch), bytes);
      test_kill_point("snapshot", epoch);
    }
    io::atomic_write(ck, bytes);
  };

  LoopResult res;
  res.ranks = ranks;
  int64_t step = ts.step;
  const int64_t steps_left_total =
      cfg.max_steps > 0 ? std::min(total_steps, cfg.max_steps) - step : total_steps - step;
  std::unique_ptr<Progress> bar;
  if (root) bar = std::make_unique<Progress>(str_cat("train ", task.type()), std::max<int64_t>(steps_left_total, 0));
  const int64_t step0 = step;
  double t_log = now_s();
  int64_t items_since_log = 0;
  LossTerms last_terms;

  for (int64_t epoch = ts.epoch; epoch < cfg.epochs; ++epoch) {
    const std::vector<int64_t> order = epoch_order(n, cfg.sampler, cfg.seed, epoch);
    for (int64_t b = batch_in_epoch; b < nb; ++b) {
      apply_thread_request();  // a stage beside this one may have ended and left its cores
      if (cfg.max_steps > 0 && step >= cfg.max_steps) {
        ts.step = step;
        save(epoch, b, false);
        if (bar) bar->finish(str_cat("stopped at step ", step, " (max_steps)"));
        res.steps = step;
        res.epoch = epoch;
        res.stopped_early = true;
        res.seconds = now_s() - t_start;
        return res;
      }
      const int64_t lo = b * cfg.batch_size, hi = std::min<int64_t>(n, lo + cfg.batch_size);
      const ShardView sv = shard_of(order, lo, hi);
      const double lr = lr_at(cfg, epoch, step);
      opt.set_lr(lr);
      opt.zero_grad();
      StepInfo info{step, total_steps, epoch};
      info.shard = sv.shard;
      std::optional<ops::Bf16WeightCache> wcache;  // bf16 weights converted once per step
      if (bf16) wcache.emplace();
      StepOutput out = task.train_step(sv.idx, info, model_rng);
      double loss = out.loss.item();
      if (!dp) {
        M2C_CHECK(std::isfinite(loss), "train ", task.type(), ": non-finite loss ", loss, " at step ", step,
                  " (epoch ", epoch + 1, "), first non-finite tensor 'loss'; stopped without saving (the "
                  "last good checkpoint is kept): lower train.optim.lr or check the data");
        if (!out.backpropagated) out.loss.backward();
      } else {
        M2C_CHECK(!out.backpropagated, "train ", task.type(), ": the task ran its backward itself in a ",
                  ranks, "-rank run (it must leave it to the loop when info.shard is active)");
        ops::mul_scalar(out.loss, static_cast<float>(sv.weight)).backward();
        // The weighted loss terms and which gradients exist, summed over the ranks.
        const double t0 = now_s();
        std::vector<double> tb;
        tb.push_back(sv.weight * loss);
        for (const auto& t : out.terms) tb.push_back(sv.weight * t.second);
        for (const auto& p : opt.params()) tb.push_back(p.var.grad().defined() ? 1.0 : 0.0);
        comm.allreduce_sum(tb);
        loss = tb[0];
        for (size_t i = 0; i < out.terms.size(); ++i) out.terms[i].second = tb[1 + i];
        M2C_CHECK(std::isfinite(loss), "train ", task.type(), ": non-finite loss ", loss, " at step ", step,
                  " (epoch ", epoch + 1, "), first non-finite tensor 'loss' (summed over ", ranks,
                  " ranks); stopped without saving (the last good checkpoint is kept): lower "
                  "train.optim.lr or check the data");
        // ONE allreduce of every gradient that exists on some rank, as one flat buffer.
        size_t off = 0, fi = 1 + out.terms.size();
        for (const auto& p : opt.params()) {
          const bool any = tb[fi++] > 0;
          if (!any) continue;
          if (!p.var.grad().defined()) p.var.impl()->grad = tensor::Tensor::zeros(p.var.data().shape());
          const int64_t m = p.var.numel();
          std::memcpy(flat.data() + off, p.var.grad().data(), sizeof(float) * static_cast<size_t>(m));
          off += static_cast<size_t>(m);
        }
        comm.allreduce_sum(std::span<float>(flat.data(), off));
        off = 0;
        for (const auto& p : opt.params()) {
          if (!p.var.grad().defined()) continue;
          const int64_t m = p.var.numel();
          std::memcpy(p.var.impl()->grad.data(), flat.data() + off, sizeof(float) * static_cast<size_t>(m));
          off += static_cast<size_t>(m);
        }
        res.comm_seconds += now_s() - t0;
        ++res.comm_steps;
      }
      wcache.reset();
      const double gn = cfg.grad_clip > 0 ? optim::clip_grad_norm(opt.params(), cfg.grad_clip)
                                          : optim::grad_norm(opt.params());
      if (!std::isfinite(gn)) {  // non-finite gradient guard (before the step touches any weight)
        for (const auto& p : opt.params()) {
          const tensor::Tensor& g = p.var.grad();
          if (!g.defined()) continue;
          const float* d = g.data();
          for (int64_t i = 0; i < g.numel(); ++i)
            M2C_CHECK(std::isfinite(d[i]), "train ", task.type(), ": non-finite gradient ", d[i],
                      " at step ", step, " (epoch ", epoch + 1, "), first non-finite tensor 'grad of ",
                      p.name, "' at flat index ", i, "; stopped without saving (the last good "
                      "checkpoint is kept): lower train.optim.lr, set train.grad_clip or check the data");
        }
        M2C_FAIL("train ", task.type(), ": gradient norm is ", gn, " at step ", step,
                 "; stopped without saving");
      }
      opt.step();
      task.after_step(info);
      ++step;
      items_since_log += hi - lo;
      last_terms.clear();
      last_terms.push_back({"loss", loss});
      for (auto& t : out.terms)
        if (t.first != "loss") last_terms.push_back(t);
      res.last_loss = loss;
      if (step % cfg.log_every == 0 && root) {
        const double t = now_s();
        io::Json j;
        j["step"] = step;
        j["epoch"] = epoch + 1;
        for (auto& [k, v] : last_terms) j[k] = v;
        j["lr"] = lr;
        j["grad_norm"] = gn;
        j["items_per_s"] = items_since_log / std::max(t - t_log, 1e-9);
        metrics << j.dump() << "\n";
        metrics.flush();
        t_log = t;
        items_since_log = 0;
      }
      if (bar) bar->update(step - step0, str_cat("ep ", epoch + 1, "/", cfg.epochs, " ", format_status(last_terms)));
    }
    batch_in_epoch = 0;
    const int64_t done = epoch + 1;
    ts.step = step;
    if (cfg.val_every > 0 && done % cfg.val_every == 0 && task.val_size() > 0) {
      const int64_t nv = task.val_size();
      const std::vector<int64_t> vorder = epoch_order(nv, "sequential", cfg.seed, 0);
      int64_t nvb = batches_per_epoch(nv, cfg.batch_size, false);
      if (cfg.val_batches > 0) nvb = std::min<int64_t>(nvb, cfg.val_batches);
      Rng vrng(mix64(static_cast<uint64_t>(cfg.seed) ^ 0x76616c0000000000ull));
      std::map<std::string, double> acc;
      std::vector<std::string> keys;
      int64_t items = 0;
      std::optional<ops::Bf16WeightCache> wcache;  // the weights do not change during validation
      if (bf16) wcache.emplace();
      for (int64_t b = 0; b < nvb; ++b) {
        const int64_t lo = b * cfg.batch_size, hi = std::min<int64_t>(nv, lo + cfg.batch_size);
        const ShardView sv = shard_of(vorder, lo, hi);
        LossTerms t = dp ? task.val_step_shard(sv.idx, sv.shard, vrng) : task.val_step(sv.idx, vrng);
        const double w = dp ? static_cast<double>(sv.shard.owned) : static_cast<double>(hi - lo);
        for (auto& [k, v] : t) {
          if (!acc.count(k)) keys.push_back(k);
          acc[k] += v * w;
        }
        items += hi - lo;
      }
      // Batch statistics (prenorm, code usage) come back from a sharded step as the global
      // batch's value on every rank, so weighting by owned items gives the one-process sum.
      if (dp) {  // the sums of every rank (same keys in the same order on each)
        std::vector<double> vb;
        for (const auto& k : keys) vb.push_back(acc[k]);
        comm.allreduce_sum(vb);
        for (size_t i = 0; i < keys.size(); ++i) acc[keys[i]] = vb[i];
      }
      io::Json j;
      j["step"] = step;
      j["epoch"] = done;
      j["split"] = "val";
      for (const auto& k : keys) j["val_" + k] = acc[k] / static_cast<double>(items);
      for (auto& [k, v] : task.epoch_stats()) j[k] = v;
      if (acc.count("loss")) res.last_val_loss = acc["loss"] / static_cast<double>(items);
      if (root) {
        metrics << j.dump() << "\n";
        metrics.flush();
      }
      log_debug("epoch ", done, " val loss ", res.last_val_loss);
    }
    if (done % cfg.checkpoint_every == 0 || done == cfg.epochs || kept_epoch(cfg, done))
      save(done, 0, kept_epoch(cfg, done));
  }
  if (bar) bar->finish(format_status(last_terms));
  res.steps = step;
  res.epoch = cfg.epochs;
  res.seconds = now_s() - t_start;
  if (dp && res.comm_steps > 0)
    log_info("train ", task.type(), ": ", ranks, " ranks, allreduce ",
             1e3 * res.comm_seconds / static_cast<double>(res.comm_steps), " ms/step of ",
             1e3 * res.seconds / static_cast<double>(std::max<int64_t>(1, step - step0)), " ms/step (rank 0)");
  return res;
}

}  // namespace m2c::train
