// Inverted dropout with a counter-based mask: element i is kept iff counter_uniform(key, i) >= p,
// so the mask is a pure function of (key, i) — the same for any thread count — and backward
// regenerates it instead of saving it.
#include "m2c/ops/ops.h"
#include <algorithm>

#include "counter_rng.h"
#include "ops_internal.h"

namespace m2c::ops {

using namespace detail;

// y (n) = x (n) * keep(i) / (1 - p); the backward is the same map applied to the gradient.
// Blocks of kBlock elements (a multiple of the vector width) run in parallel.
static void dropout_apply(const float* x, int64_t n, float p, uint64_t key, uint64_t counter0, float* y,
                          DropStore store) {
  const float scale = p < 1.f ? 1.f / (1.f - p) : 0.f;
  constexpr int64_t kBlock = 4096;
  const int64_t nb = (n + kBlock - 1) / kBlock;
  M2C_PARALLEL_FOR_IF(n >= kParallelElems)
  for (int64_t b = 0; b < nb; ++b) {
    const int64_t i0 = b * kBlock, len = std::min(kBlock, n - i0);
    apply_counter_dropout(x + i0, len, p, scale, key, counter0 + static_cast<uint64_t>(i0), y + i0, store);
  }
}

Var dropout(const Var& a, float p, uint64_t key, bool training, uint64_t counter0) {
  M2C_CHECK(a.defined(), "dropout: undefined input");
  M2C_CHECK(p >= 0.f && p <= 1.f, "dropout: p must be in [0, 1], got ", p);
  if (!training || p == 0.f) return a;
  const int64_t n = a.numel();
  Tensor y = Tensor::empty(a.shape());
  dropout_apply(a.data().data(), n, p, key, counter0, y.data(), DropStore::kSet);
  return autograd::make_result(y, "dropout", {a},
                               [n, p, key, counter0](const Tensor& g, std::span<const Var> in) {
                                 const autograd::GradSlot gx = autograd::grad_slot(in[0]);
                                 dropout_apply(g.data(), n, p, key, counter0, gx.data,
                                               gx.fresh ? DropStore::kSetFromZero : DropStore::kAdd);
                               });
}

Var dropout(const Var& a, float p, Rng& rng, bool training, uint64_t counter0) {
  const uint64_t key = rng.next_u64();
  return dropout(a, p, key, training, counter0);
}

}  // namespace m2c::ops
