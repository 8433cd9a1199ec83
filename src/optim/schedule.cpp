// Learning-rate schedules as pure functions of the epoch/step index (closed forms of torch's
// MultiStepLR and LinearLR -> CosineAnnealingLR).
#include <cmath>

#include "m2c/base/error.h"
#include "m2c/optim/optim.h"

namespace m2c::optim {

double multistep_lr(double base, const std::vector<int>& milestones, double gamma, int64_t t) {
  int n = 0;
  for (size_t i = 0; i < milestones.size(); ++i) {
    M2C_CHECK(i == 0 || milestones[i] > milestones[i - 1],
              "multistep_lr: milestones must be increasing, got ", milestones[i - 1], " then ",
              milestones[i]);
    if (milestones[i] <= t) ++n;
  }
  return base * std::pow(gamma, n);
}

double warmup_cosine_lr(double base, double start_factor, int64_t warmup, int64_t total,
                        double eta_min, int64_t t) {
  M2C_CHECK(warmup >= 0 && total > warmup, "warmup_cosine_lr: need 0 <= warmup < total, got ",
            warmup, " and ", total);
  if (t < warmup) {
    return base * (start_factor + (1.0 - start_factor) * static_cast<double>(t) /
                                      static_cast<double>(warmup));
  }
  if (t >= total) return eta_min;
  const double x = static_cast<double>(t - warmup) / static_cast<double>(total - warmup);
  return eta_min + (base - eta_min) * (1.0 + std::cos(M_PI * x)) / 2.0;
}

double scheduled_lr(const LrScheduleConfig& s, double base, int64_t t) {
  if (s.kind == "constant") return base;
  if (s.kind == "multistep") return multistep_lr(base, s.milestones, s.gamma, t);
  if (s.kind == "warmup_cosine")
    return warmup_cosine_lr(base, s.start_factor, s.warmup, s.total, s.eta_min, t);
  M2C_FAIL("lr schedule: unknown kind '", s.kind, "' (allowed: constant, multistep, warmup_cosine)");
}

}  // namespace m2c::optim
