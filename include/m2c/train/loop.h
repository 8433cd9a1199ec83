// The generic training loop of `m2c train` (DESIGN §2-§3): epochs of batches drawn by a sampler,
// Adam with a per-epoch (or per-step) learning-rate schedule, optional gradient clipping, JSONL
// metrics, a progress bar with ETA and the current losses, a validation loss per epoch,
// periodic checkpoints and a bit-identical --resume.
//
// What a model type plugs in is a Task: its parameters (state-dict names), a forward on a list
// of train items returning the loss Var and its named terms, and an eval forward for validation.
// The loop owns everything else.
//
// Determinism and resume (STYLE C14): the order of epoch e is drawn from a fresh
// Rng(mix64(seed, e)), so it is a pure function of (seed, epoch, split size); the model's Rng
// (dropout, codebook resets, residual sampling) is saved in the checkpoint with the optimizer
// moments, the step, the epoch, the batch index inside the epoch and the task's extra state
// (EMA statistics). A checkpoint written mid-epoch (train.max_steps) resumes at the next batch of
// the same order; the continued run is bit-identical to an uninterrupted one.
//
// Data parallel (issue #8; `mpirun -np N m2c train ...`, the Comm of dist::world()): every rank
// draws the same epoch order and takes the contiguous shard dist::shard_range of each global
// batch (the batch size stays the configured one). Its loss is weighted by shard / batch, so the
// sum of the ranks' gradients is the single-process gradient; that sum is ONE allreduce of one
// flat float buffer of every trainable gradient per step, preceded by a small double allreduce
// of the weighted loss terms (the logged loss is the global one) and the which-grads-exist flags.
// The models see the shard through StepInfo::shard (EMA codebook statistics reduced before the
// update; dropout counters and residual-sampling noise indexed by global sample). A rank whose
// shard is empty (a last batch smaller than N) runs the batch's last item with weight 0. Only
// rank 0 writes metrics.jsonl, checkpoints and progress; checkpoints hold only global state, so
// --resume works with any N (every rank reads the checkpoint: a shared file system).
// Validation is sharded the same way and its sums reduced; a statistic of the whole batch (the
// prenorm, code perplexities) is formed inside the model from sums reduced over the ranks, so
// every val_* figure is the one-process one to round-off. At each checkpoint the ranks check
// that their weights are bit-identical.
//
// Kills (issue 16): at a kept epoch the snapshot checkpoint_e<N> is written before
// checkpoint.safetensors, with the same bytes; a kill between the two leaves the checkpoint at
// its previous write, and the resume redoes epoch N and writes both again (bit-identical). On
// --resume a kept snapshot missing beside a checkpoint of that epoch (written by an older m2c
// killed between its checkpoint and its copy) is written from the checkpoint. When it starts,
// rank 0 removes the temp files that killed atomic writes left in the run dir (io::
// remove_stale_temps) and logs how many and how large. --resume of a run whose checkpoint is at
// train.epochs logs that it is complete and returns already_complete, training and writing
// nothing. Test hook: M2C_TEST_KILL_AFTER=snapshot:<N> in the environment makes the process
// SIGKILL itself right after writing checkpoint_e<N> (tests only).
#pragma once

#include <cstdint>
#include <map>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "m2c/autograd/var.h"
#include "m2c/base/rng.h"
#include "m2c/dist/comm.h"
#include "m2c/io/config.h"
#include "m2c/models/common.h"
#include "m2c/nn/module.h"
#include "m2c/optim/optim.h"

namespace m2c::train {

// The loop's knobs (the "train" section of every run config).
struct LoopConfig {
  int epochs = 500;
  int batch_size = 32;
  std::string sampler = "replacement";  // Bailando's VQ-VAE: RandomSampler(replacement=True)
  bool drop_last = false;               // torch DataLoader default
  int64_t seed = 42;
  optim::AdamConfig optim;
  optim::LrScheduleConfig schedule;
  std::string schedule_unit = "epoch";  // MultiStepLR is stepped once per epoch in Bailando
  double grad_clip = 0.0;               // 0: no clipping (Bailando does not clip)
  int log_every = 1;                    // steps between metric lines
  int checkpoint_every = 1;             // epochs between writes of checkpoint.safetensors
  int keep_every = 20;                  // epochs between kept checkpoint_e<epoch> (and epoch 1)
  int64_t max_steps = 0;                // stop (with a checkpoint) after this many steps; 0: none
  int val_every = 1;                    // epochs between validation passes; 0: never
  int val_batches = 0;                  // batches per validation pass; 0: the whole split
  int threads = 0;                      // 0: OMP default
  double max_memory_gb = 0.0;           // resource check limit; 0: 90% of physical memory
  std::string precision = "fp32";       // of the products (ops::precision()); fp32 or bf16
  std::string init_from;                // run dir or checkpoint to load weights from (non-strict)
  template <class V>
  void fields(V& v) {
    v(epochs, "epochs", "[1,inf)", "number of epochs");
    v(batch_size, "batch_size", "[1,inf)", "items per batch");
    v(sampler, "sampler", "{replacement,shuffle,sequential}",
      "epoch order: N draws with replacement (Bailando VQ-VAE), a permutation (GPT), or in order");
    v(drop_last, "drop_last", "", "drop the last partial batch of an epoch");
    v(seed, "seed", "[0,inf)", "seed of initialisation, data order and sampling");
    v(optim, "optim", "", "Adam settings");
    v(schedule, "schedule", "", "learning-rate schedule");
    v(schedule_unit, "schedule_unit", "{epoch,step}", "what the schedule index t counts");
    v(grad_clip, "grad_clip", "[0,inf)", "clip the total grad 2-norm to this (0: off)");
    v(log_every, "log_every", "[1,inf)", "steps between metrics.jsonl lines");
    v(checkpoint_every, "checkpoint_every", "[1,inf)", "epochs between checkpoint.safetensors writes");
    v(keep_every, "keep_every", "[0,inf)", "epochs between kept checkpoint_e<epoch> files (0: none)");
    v(max_steps, "max_steps", "[0,inf)", "stop after this many steps in total, with a checkpoint (0: off)");
    v(val_every, "val_every", "[0,inf)", "epochs between validation passes (0: never)");
    v(val_batches, "val_batches", "[0,inf)", "batches per validation pass (0: the whole split)");
    v(threads, "threads", "[0,inf)", "OpenMP threads (0: default)");
    v(max_memory_gb, "max_memory_gb", "[0,inf)", "refuse runs estimated above this (0: 90% of RAM)");
    v(precision, "precision", "{fp32,bf16}",
      "matmul / linear / conv / attention products: fp32, or bf16 inputs with fp32 accumulation "
      "(weights, gradients, optimizer state and every other op stay fp32)");
    v(init_from, "init_from", "", "run dir or checkpoint whose weights initialise the model (non-strict)");
  }
};

// Named loss terms of one batch (e.g. {"rec", 0.1}, {"vel", 0.02}); "loss" is the total.
using LossTerms = std::vector<std::pair<std::string, double>>;

struct StepInfo {
  int64_t step = 0;         // global step index (0-based) of this batch
  int64_t total_steps = 1;  // steps of the whole run (for annealing)
  int64_t epoch = 0;
  models::Shard shard{};  // data parallel: idx is this rank's shard (inactive in one process)
};

struct StepOutput {
  autograd::Var loss;  // the scalar to differentiate
  LossTerms terms;     // logged values (need not include "loss")
  // The task already ran loss's backward (one process only: with ranks the loop weights the
  // loss before its backward, so a task must leave it to the loop when info.shard is active).
  bool backpropagated = false;
};

// A model type as the loop sees it.
class Task {
 public:
  virtual ~Task() = default;
  virtual std::string type() const = 0;
  // Every parameter and buffer saved in the checkpoint, by state-dict name.
  virtual nn::ParamList params() = 0;
  // The ones Adam updates (default: the trainable entries of params()).
  virtual nn::ParamList trainable_params();
  virtual int64_t train_size() const = 0;
  virtual int64_t val_size() const = 0;
  // Training-mode forward on train items `idx`; the loop calls backward on the returned loss.
  virtual StepOutput train_step(std::span<const int64_t> idx, const StepInfo& info, Rng& rng) = 0;
  // Called after the optimizer step.
  virtual void after_step(const StepInfo& /*info*/) {}
  // Eval-mode loss terms on validation items `idx` (no grad); "loss" must be present.
  virtual LossTerms val_step(std::span<const int64_t> idx, Rng& rng) = 0;
  // The same on a data-parallel shard of a validation batch (default: val_step, for tasks whose
  // validation draws no per-sample random numbers).
  virtual LossTerms val_step_shard(std::span<const int64_t> idx, const models::Shard& /*shard*/,
                                   Rng& rng) {
    return val_step(idx, rng);
  }
  // Extra checkpoint state ("state.<key>"), e.g. EMA codebook statistics.
  virtual std::map<std::string, io::NdArray> save_state() { return {}; }
  virtual void load_state(const std::map<std::string, io::NdArray>& /*extra*/) {}
  // Called when the best validation or the epoch ends, to log model statistics (code usage...).
  virtual LossTerms epoch_stats() { return {}; }
};

// Epoch order of `n` items (see the file comment): `sampler` replacement | shuffle | sequential.
std::vector<int64_t> epoch_order(int64_t n, const std::string& sampler, int64_t seed, int64_t epoch);

// Number of batches of an epoch.
int64_t batches_per_epoch(int64_t n, int batch_size, bool drop_last);

// The lr used at (epoch, step) under cfg.schedule / cfg.schedule_unit.
double lr_at(const LoopConfig& cfg, int64_t epoch, int64_t step);

struct LoopResult {
  int64_t steps = 0;        // total steps done (incl. before a resume)
  int64_t epoch = 0;        // completed epochs
  bool stopped_early = false;  // max_steps reached
  bool already_complete = false;  // --resume of a finished run: nothing trained or written
  double last_loss = 0;
  double last_val_loss = -1;  // -1: never validated
  double seconds = 0;
  int ranks = 1;               // processes of the data-parallel world
  double comm_seconds = 0;     // time in the per-step allreduces of this process (data parallel)
  int64_t comm_steps = 0;      // steps those cover
};

// Runs (or resumes) training of `task` into run_dir: metrics.jsonl, checkpoint.safetensors,
// checkpoint_e<epoch>.safetensors. `config` is the resolved run config, stored in each checkpoint.
// With resume, run_dir/checkpoint.safetensors must exist; metric lines after its step are dropped.
// comm: the data-parallel world (nullptr: dist::world(); a 1-process world is the plain loop).
LoopResult run_loop(Task& task, const LoopConfig& cfg, const io::Json& config,
                    const std::string& run_dir, bool resume, dist::Comm* comm = nullptr);

// ---- helpers shared by the tasks ----
// Paths of a run directory (DESIGN §2, fixed).
std::string checkpoint_path(const std::string& run_dir);
std::string epoch_checkpoint_path(const std::string& run_dir, int64_t epoch);
std::string metrics_path(const std::string& run_dir);
std::string run_config_path(const std::string& run_dir);
// A run dir or a checkpoint file -> the checkpoint file (run_dir/checkpoint.safetensors).
std::string resolve_checkpoint(const std::string& run_or_file);

}  // namespace m2c::train
