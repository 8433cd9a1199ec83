// Inverted dropout with a counter-based mask: element i is kept iff counter_uniform(key, i) >= p,
// so the mask is a pure function of (key, i), the same for any thread count. A recorded dropout
// keeps the mask as 1 bit per element for its backward (AVX-512 builds; elsewhere the backward
// regenerates it): the same decisions either way.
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

#if M2C_VECTOR_COUNTER_RNG && M2C_MVEC
namespace {

// The forward, keeping its keep mask for the backward: bits[i / 16] bit i % 16 set iff element i
// is kept. The same decisions and products as dropout_apply (whole 16-lane groups by the vector
// hash, the tail by counter_uniform), so the backward reads what it would otherwise recompute.
void dropout_forward_bits(const float* x, int64_t n, float p, uint64_t key, uint64_t counter0, float* y,
                          uint16_t* bits) {
  const __m512 vs = _mm512_set1_ps(p < 1.f ? 1.f / (1.f - p) : 0.f);
  for_each_lane_group(n, [&](int64_t i, __mmask16 m) {
    __mmask16 keep = 0;
    if (m == 0xFFFF) {
      keep = keep_mask_x16(key, counter0 + static_cast<uint64_t>(i), p);
    } else {
      for (int64_t l = 0; i + l < n; ++l)
        if (counter_uniform(key, counter0 + static_cast<uint64_t>(i + l)) >= p) keep |= __mmask16(1u << l);
    }
    bits[i / 16] = keep;
    _mm512_mask_storeu_ps(y + i, m, _mm512_maskz_mul_ps(keep, _mm512_maskz_loadu_ps(m, x + i), vs));
  });
}

// gx (n) += g (n) keep / (1 - p) from the kept mask (add_to_grad16: = 0 + that where fresh).
void dropout_backward_bits(const float* g, int64_t n, float p, const uint16_t* bits, autograd::GradSlot gx) {
  const __m512 vs = _mm512_set1_ps(p < 1.f ? 1.f / (1.f - p) : 0.f);
  for_each_lane_group(n, [&](int64_t i, __mmask16 m) {
    add_to_grad16(gx, i, m, _mm512_maskz_mul_ps(__mmask16(bits[i / 16] & m), _mm512_maskz_loadu_ps(m, g + i), vs));
  });
}

}  // namespace
#endif

Var dropout(const Var& a, float p, uint64_t key, bool training, uint64_t counter0) {
  M2C_CHECK(a.defined(), "dropout: undefined input");
  M2C_CHECK(p >= 0.f && p <= 1.f, "dropout: p must be in [0, 1], got ", p);
  if (!training || p == 0.f) return a;
  const int64_t n = a.numel();
  Tensor y = Tensor::empty(a.shape());
#if M2C_VECTOR_COUNTER_RNG && M2C_MVEC
  // Recorded: the forward keeps its mask (1 bit per element) so the backward need not hash again.
  if (autograd::grad_enabled() && a.requires_grad()) {
    Tensor bits = Tensor::empty(Shape{((n + 15) / 16 + 1) / 2});  // 16-bit words, two per float
    dropout_forward_bits(a.data().data(), n, p, key, counter0, y.data(), reinterpret_cast<uint16_t*>(bits.data()));
    return autograd::make_result(y, "dropout", {a}, [n, p, bits](const Tensor& g, std::span<const Var> in) {
      dropout_backward_bits(g.data(), n, p, reinterpret_cast<const uint16_t*>(bits.data()),
                            autograd::grad_slot(in[0]));
    });
  }
#endif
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
