// Vectorised keep-masks for counter-based dropout: bit-identical to m2c::counter_uniform (same
// splitmix64 finaliser on 8 x 64-bit lanes with AVX-512DQ), so masks do not change when a
// kernel switches between this and the scalar function.
#pragma once

#include <cstdint>

#include "m2c/base/rng.h"

#if defined(__AVX512F__) && defined(__AVX512DQ__)
// GCC 12 flags the intentionally undefined vector inside its own _mm512_srli_epi64 as
// maybe-uninitialized once inlined (a false positive in a system header; gemm.cpp had the same
// with Eigen). The flag applies to the files including this header (dropout, attention).
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <immintrin.h>
#define M2C_VECTOR_COUNTER_RNG 1

namespace m2c::ops::detail {

inline __m512i mix64_x8(__m512i x) {
  const auto c = [](uint64_t v) { return _mm512_set1_epi64(static_cast<long long>(v)); };
  x = _mm512_add_epi64(x, c(0x9e3779b97f4a7c15ULL));
  x = _mm512_mullo_epi64(_mm512_xor_si512(x, _mm512_srli_epi64(x, 30)), c(0xbf58476d1ce4e5b9ULL));
  x = _mm512_mullo_epi64(_mm512_xor_si512(x, _mm512_srli_epi64(x, 27)), c(0x94d049bb133111ebULL));
  return _mm512_xor_si512(x, _mm512_srli_epi64(x, 31));
}

// Lanes i < 8 set iff counter_uniform(key, i0 + i) >= p.
inline __mmask8 keep_mask_x8(uint64_t key, uint64_t i0, float p) {
  const __m512i idx = _mm512_add_epi64(_mm512_set1_epi64(static_cast<long long>(i0)),
                                       _mm512_set_epi64(7, 6, 5, 4, 3, 2, 1, 0));
  const __m512i h = mix64_x8(
      _mm512_xor_si512(_mm512_set1_epi64(static_cast<long long>(key)), mix64_x8(idx)));
  // (h >> 40) has 24 bits: exact in float, as in counter_uniform.
  const __m256 u = _mm256_mul_ps(_mm512_cvtepu64_ps(_mm512_srli_epi64(h, 40)),
                                 _mm256_set1_ps(0x1.0p-24f));
  return _mm256_cmp_ps_mask(u, _mm256_set1_ps(p), _CMP_GE_OQ);
}

// Lanes i < 16 set iff counter_uniform(key, i0 + i) >= p.
inline __mmask16 keep_mask_x16(uint64_t key, uint64_t i0, float p) {
  return static_cast<__mmask16>(keep_mask_x8(key, i0, p) |
                                (static_cast<unsigned>(keep_mask_x8(key, i0 + 8, p)) << 8));
}

}  // namespace m2c::ops::detail
#endif

namespace m2c::ops::detail {

// How apply_counter_dropout stores v = x * keep * scale: y = v, y = 0 + v (a gradient's first
// write: exactly what adding to zeros gives, -0 included) or y += v.
enum class DropStore { kSet, kSetFromZero, kAdd };

// y (n) (= or +=) x (n) * keep(base + i) * scale, keep(j) = counter_uniform(key, j) >= p.
inline void apply_counter_dropout(const float* x, int64_t n, float p, float scale, uint64_t key,
                                  uint64_t base, float* y, DropStore store) {
  int64_t i = 0;
#if M2C_VECTOR_COUNTER_RNG
  const __m512 vs = _mm512_set1_ps(scale);
  for (; i + 16 <= n; i += 16) {
    const __mmask16 keep = keep_mask_x16(key, base + static_cast<uint64_t>(i), p);
    const __m512 v = _mm512_maskz_mul_ps(keep, _mm512_loadu_ps(x + i), vs);
    switch (store) {
      case DropStore::kSet: _mm512_storeu_ps(y + i, v); break;
      case DropStore::kSetFromZero: _mm512_storeu_ps(y + i, _mm512_add_ps(_mm512_setzero_ps(), v)); break;
      case DropStore::kAdd: _mm512_storeu_ps(y + i, _mm512_add_ps(_mm512_loadu_ps(y + i), v)); break;
    }
  }
#endif
  for (; i < n; ++i) {
    const float v = counter_uniform(key, base + static_cast<uint64_t>(i)) >= p ? x[i] * scale : 0.f;
    switch (store) {
      case DropStore::kSet: y[i] = v; break;
      case DropStore::kSetFromZero: y[i] = 0.f + v; break;
      case DropStore::kAdd: y[i] += v; break;
    }
  }
}

}  // namespace m2c::ops::detail
