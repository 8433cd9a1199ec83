// Inverted dropout with a counter-based mask: element i is kept iff counter_uniform(key, i) >= p,
// so the mask is a pure function of (key, i) — the same for any thread count — and backward
// regenerates it instead of saving it.
#include "m2c/ops/ops.h"
#include "ops_internal.h"

namespace m2c::ops {

using namespace detail;

// y (n) = x (n) * keep(i) / (1 - p); the backward is the same map applied to the gradient.
static void dropout_apply(const float* x, int64_t n, float p, uint64_t key, float* y, bool add) {
  const float scale = p < 1.f ? 1.f / (1.f - p) : 0.f;
  M2C_PARALLEL_FOR_IF(n >= kParallelElems)
  for (int64_t i = 0; i < n; ++i) {
    const float v = counter_uniform(key, static_cast<uint64_t>(i)) >= p ? x[i] * scale : 0.f;
    if (add)
      y[i] += v;
    else
      y[i] = v;
  }
}

Var dropout(const Var& a, float p, uint64_t key, bool training) {
  M2C_CHECK(a.defined(), "dropout: undefined input");
  M2C_CHECK(p >= 0.f && p <= 1.f, "dropout: p must be in [0, 1], got ", p);
  if (!training || p == 0.f) return a;
  const int64_t n = a.numel();
  Tensor y = Tensor::empty(a.shape());
  dropout_apply(a.data().data(), n, p, key, y.data(), false);
  return autograd::make_result(y, "dropout", {a},
                               [n, p, key](const Tensor& g, std::span<const Var> in) {
                                 dropout_apply(g.data(), n, p, key, gptr(in[0]), true);
                               });
}

Var dropout(const Var& a, float p, Rng& rng, bool training) {
  const uint64_t key = rng.next_u64();
  return dropout(a, p, key, training);
}

}  // namespace m2c::ops
