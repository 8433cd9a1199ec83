// Optimizers, gradient clipping and learning-rate schedules with PyTorch's exact semantics.
//
// Adam / AdamW (torch.optim.Adam / AdamW, 1.13, single-tensor path), per parameter with a grad:
//   step += 1                                   (per-parameter count, as torch)
//   AdamW:  p *= 1 - lr wd                       (decoupled decay, before the update)
//   Adam:   g = g + wd p                         (L2 added to the gradient)
//   m = b1 m + (1 - b1) g;  v = b2 v + (1 - b2) g^2
//   p -= lr / (1 - b1^step) * m / (sqrt(v) / sqrt(1 - b2^step) + eps)   (eps outside the sqrt)
// Parameters whose grad is undefined are skipped (moments and step untouched), as torch does
// for p.grad None. Moments are allocated (zeros) at construction so checkpoints always hold
// them. Optimizer state is visitable by name: "state.<param>.exp_avg", ".exp_avg_sq", ".step".
//
// clip_grad_norm (torch.nn.utils.clip_grad_norm_, norm 2): total = sqrt(sum over params of
// |g|^2); every grad *= min(1, max_norm / (total + 1e-6)); returns total (before clipping).
// The sum is taken in double over fixed chunks, so it does not depend on the thread count.
//
// Schedules are pure functions of the epoch (or step) index t = 0, 1, ...: the lr used during t.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "m2c/nn/module.h"

namespace m2c::optim {

using nn::ParamList;
using tensor::Tensor;

struct AdamConfig {
  std::string kind = "adam";  // "adam": L2 wd in the grad; "adamw": decoupled decay
  double lr = 1e-3;
  double beta1 = 0.9;
  double beta2 = 0.999;
  double eps = 1e-8;
  double weight_decay = 0.0;
  template <class V>
  void fields(V& v) {
    v(kind, "kind", "{adam,adamw}", "adam: L2 weight decay added to the grad; adamw: decoupled");
    v(lr, "lr", "[0,inf)", "base learning rate (schedules scale it)");
    v(beta1, "beta1", "[0,1)", "first-moment decay");
    v(beta2, "beta2", "[0,1)", "second-moment decay");
    v(eps, "eps", "(0,inf)", "added to sqrt(v) (outside the sqrt, as PyTorch)");
    v(weight_decay, "weight_decay", "[0,inf)", "weight decay");
  }
};

// Visitors for checkpointing: float tensors (moments) and integer counters (steps).
using StateTensorVisitor = std::function<void(const std::string& name, Tensor& t)>;
using StateCounterVisitor = std::function<void(const std::string& name, int64_t& n)>;

namespace detail {
// Adam's float coefficients for one tensor: p <- p decay (AdamW, if dec); g <- g + wd p (if l2);
// m <- m b1 + omb1 g; v <- v b2 + omb2 g^2; p <- p + neg_step m / (sqrt(v) / bc2_sqrt + eps).
struct AdamScalars {
  float decay = 1.f, wd = 0.f, b1 = 0.9f, omb1 = 0.1f, b2 = 0.999f, omb2 = 0.001f;
  float bc2_sqrt = 1.f, eps = 1e-8f, neg_step = 0.f;
  bool l2 = false, dec = false;
};
// The update of n elements: AVX-512 lanes in parallel blocks where the build has AVX-512; the
// scalar form gives the same bits (tested).
void adam_update(float* p, const float* g, float* m, float* v, int64_t n, const AdamScalars& s);
void adam_update_scalar(float* p, const float* g, float* m, float* v, int64_t n,
                        const AdamScalars& s);
}  // namespace detail

class Adam {
 public:
  // Keeps the trainable entries of `params` (requires_grad); the list's Vars are shared handles.
  Adam(const ParamList& params, const AdamConfig& cfg);

  void step();
  void zero_grad() const;
  void set_lr(double lr) { lr_ = lr; }
  double lr() const { return lr_; }
  const AdamConfig& config() const { return cfg_; }
  const ParamList& params() const { return params_; }

  // "state.<param>.exp_avg" / ".exp_avg_sq" (same shape as the param) and "state.<param>.step".
  void visit_state(const StateTensorVisitor& tensors, const StateCounterVisitor& counters);

 private:
  struct Slot {
    Tensor exp_avg, exp_avg_sq;
    int64_t step = 0;
  };
  AdamConfig cfg_;
  double lr_;
  ParamList params_;
  std::vector<Slot> slots_;
};

// Returns the total 2-norm of all defined grads before clipping. max_norm > 0.
double clip_grad_norm(const ParamList& params, double max_norm);
// The total 2-norm without modifying anything.
double grad_norm(const ParamList& params);

// ---- learning-rate schedules ----
// torch MultiStepLR: base * gamma^(number of milestones <= t). Milestones must be increasing.
double multistep_lr(double base, const std::vector<int>& milestones, double gamma, int64_t t);
// torch SequentialLR(LinearLR(start_factor, 1, warmup), CosineAnnealingLR(total - warmup,
// eta_min), milestones [warmup]) in closed form:
//   t < warmup:  base (start_factor + (1 - start_factor) t / warmup)
//   t >= warmup: eta_min + (base - eta_min) (1 + cos(pi (t - warmup) / (total - warmup))) / 2,
//                held at eta_min for t >= total.
double warmup_cosine_lr(double base, double start_factor, int64_t warmup, int64_t total,
                        double eta_min, int64_t t);

struct LrScheduleConfig {
  std::string kind = "constant";  // constant | multistep | warmup_cosine
  std::vector<int> milestones;    // multistep
  double gamma = 0.1;             // multistep
  int warmup = 0;                 // warmup_cosine
  int total = 1;                  // warmup_cosine
  double start_factor = 0.0;      // warmup_cosine
  double eta_min = 0.0;           // warmup_cosine
  template <class V>
  void fields(V& v) {
    v(kind, "kind", "{constant,multistep,warmup_cosine}", "schedule shape");
    v(milestones, "milestones", "[0,inf)", "multistep: epochs at which lr *= gamma");
    v(gamma, "gamma", "(0,inf)", "multistep: factor per milestone");
    v(warmup, "warmup", "[0,inf)", "warmup_cosine: linear warm-up length");
    v(total, "total", "[1,inf)", "warmup_cosine: end of the cosine (lr = eta_min after)");
    v(start_factor, "start_factor", "[0,1]", "warmup_cosine: lr factor at t = 0");
    v(eta_min, "eta_min", "[0,inf)", "warmup_cosine: final lr");
  }
};
double scheduled_lr(const LrScheduleConfig& s, double base, int64_t t);

}  // namespace m2c::optim
