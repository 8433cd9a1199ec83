// Single-precision GEMM, the one matrix-multiply kernel of m2c.
//
// With AVX-512 (compile time, -march=native on this machine) a packed BLIS-style GEMM: op(A) and
// op(B) are packed into MR-row / NR-column micro-panels (zero padded, transposes resolved while
// packing), and a 12x32 register-blocked micro-kernel (24 zmm accumulators, broadcast-FMA) runs
// over them. The inner dimension is cut into fixed chunks of at most kKc (a function of K only):
// every C element is  C = beta C + alpha sum_chunk0, then C += alpha sum_chunk for each further
// chunk, each chunk an FMA chain in k order. That order does not depend on where the element sits
// in a tile, on M, N, or on how C is split between threads, so results are bit-identical for any
// thread count and gemm() == gemm_serial() bit for bit.
// Without AVX-512: Eigen maps (EIGEN_DONT_PARALLELIZE), parallelised over a fixed grid of output
// blocks that depends only on (M, N, K).
#include "m2c/tensor/gemm.h"

#include <algorithm>
#include <cstdlib>
#include <cstring>

#include "m2c/base/error.h"
#include "m2c/base/parallel.h"

#if defined(__AVX512F__)
#include <immintrin.h>
#define M2C_GEMM_PACKED 1
#else
// GCC 12 flags an intentionally undefined vector inside its own AVX-512 intrinsics as inlined
// into Eigen's GEBP kernel (a false positive in a system header).
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <Eigen/Core>
#endif

namespace m2c::tensor {

namespace {

void check_args(bool ta, bool tb, int64_t M, int64_t N, int64_t K, int64_t lda, int64_t ldb,
                int64_t ldc) {
  M2C_CHECK(M >= 0 && N >= 0 && K >= 0, "gemm: negative size M=", M, " N=", N, " K=", K);
  M2C_CHECK(lda >= std::max<int64_t>(1, ta ? M : K) && ldb >= std::max<int64_t>(1, tb ? K : N) &&
                ldc >= std::max<int64_t>(1, N),
            "gemm: leading dimensions too small (lda=", lda, " ldb=", ldb, " ldc=", ldc,
            ") for M=", M, " N=", N, " K=", K);
}

// C (m,n) *= beta (beta == 0 overwrites with zeros).
void scale_c(int64_t m, int64_t n, float beta, float* C, int64_t ldc) {
  for (int64_t i = 0; i < m; ++i) {
    float* c = C + i * ldc;
    if (beta == 0.f)
      std::fill(c, c + n, 0.f);
    else if (beta != 1.f)
      for (int64_t j = 0; j < n; ++j) c[j] *= beta;
  }
}

#if M2C_GEMM_PACKED

constexpr int kMr = 12;        // micro-tile rows
constexpr int kNr = 32;        // micro-tile columns (2 zmm)
constexpr int64_t kKc = 256;   // max inner chunk (fixes the summation order)
constexpr int64_t kMc = 192;   // rows of A packed at once (L2)
constexpr int64_t kNc = 2048;  // columns of B packed at once

// Per-thread packing buffers, 64-byte aligned, grown on demand.
struct PackBuf {
  float* p = nullptr;
  size_t n = 0;
  ~PackBuf() { std::free(p); }
  float* get(size_t want) {
    if (want > n) {
      std::free(p);
      n = (want + 15) / 16 * 16;
      p = static_cast<float*>(std::aligned_alloc(64, n * sizeof(float)));
      M2C_CHECK(p != nullptr, "gemm: out of memory packing ", want, " floats");
    }
    return p;
  }
};

// Chunk boundaries of the inner dimension: nk chunks of nearly equal size <= kKc.
inline int64_t n_kchunks(int64_t K) { return (K + kKc - 1) / kKc; }
inline int64_t kchunk_begin(int64_t K, int64_t c) {
  const int64_t nk = n_kchunks(K);
  const int64_t base = K / nk, extra = K % nk;  // the first `extra` chunks get one more
  return c * base + std::min(c, extra);
}

// Ap: ceil(mc/kMr) panels of (kc, kMr): Ap[panel][k][r] = op(A)(i0 + panel kMr + r, p0 + k).
void pack_a(bool ta, const float* A, int64_t lda, int64_t i0, int64_t mc, int64_t p0, int64_t kc,
            float* Ap) {
  for (int64_t ir = 0; ir < mc; ir += kMr) {
    const int mr = static_cast<int>(std::min<int64_t>(kMr, mc - ir));
    float* dst = Ap + ir * kc;
    if (ta) {  // A stored (K, M): row k holds op(A)(., k) contiguously
      for (int64_t k = 0; k < kc; ++k) {
        const float* src = A + (p0 + k) * lda + i0 + ir;
        float* d = dst + k * kMr;
        int r = 0;
        for (; r < mr; ++r) d[r] = src[r];
        for (; r < kMr; ++r) d[r] = 0.f;
      }
    } else {
      for (int r = 0; r < mr; ++r) {
        const float* src = A + (i0 + ir + r) * lda + p0;
        for (int64_t k = 0; k < kc; ++k) dst[k * kMr + r] = src[k];
      }
      for (int r = mr; r < kMr; ++r)
        for (int64_t k = 0; k < kc; ++k) dst[k * kMr + r] = 0.f;
    }
  }
}

// Bp: ceil(nc/kNr) panels of (kc, kNr): Bp[panel][k][c] = op(B)(p0 + k, j0 + panel kNr + c).
void pack_b(bool tb, const float* B, int64_t ldb, int64_t j0, int64_t nc, int64_t p0, int64_t kc,
            float* Bp) {
  for (int64_t jr = 0; jr < nc; jr += kNr) {
    const int nr = static_cast<int>(std::min<int64_t>(kNr, nc - jr));
    float* dst = Bp + jr * kc;
    if (!tb) {  // B stored (K, N)
      if (nr == kNr) {
        for (int64_t k = 0; k < kc; ++k)
          std::memcpy(dst + k * kNr, B + (p0 + k) * ldb + j0 + jr, sizeof(float) * kNr);
      } else {
        for (int64_t k = 0; k < kc; ++k) {
          const float* src = B + (p0 + k) * ldb + j0 + jr;
          float* d = dst + k * kNr;
          int c = 0;
          for (; c < nr; ++c) d[c] = src[c];
          for (; c < kNr; ++c) d[c] = 0.f;
        }
      }
    } else {  // B stored (N, K): row j holds op(B)(., j)
      for (int c = 0; c < nr; ++c) {
        const float* src = B + (j0 + jr + c) * ldb + p0;
        for (int64_t k = 0; k < kc; ++k) dst[k * kNr + c] = src[k];
      }
      for (int c = nr; c < kNr; ++c)
        for (int64_t k = 0; k < kc; ++k) dst[k * kNr + c] = 0.f;
    }
  }
}

// C tile (mr <= 12, nr <= 32) (first ? = beta C + alpha acc : += alpha acc), acc = Ap^T Bp over kc.
void micro_kernel(int64_t kc, const float* __restrict a, const float* __restrict b, float* C,
                  int64_t ldc, int mr, int nr, float alpha, float beta, bool first) {
  __m512 c00 = _mm512_setzero_ps(), c01 = _mm512_setzero_ps(), c10 = _mm512_setzero_ps(),
         c11 = _mm512_setzero_ps(), c20 = _mm512_setzero_ps(), c21 = _mm512_setzero_ps(),
         c30 = _mm512_setzero_ps(), c31 = _mm512_setzero_ps(), c40 = _mm512_setzero_ps(),
         c41 = _mm512_setzero_ps(), c50 = _mm512_setzero_ps(), c51 = _mm512_setzero_ps(),
         c60 = _mm512_setzero_ps(), c61 = _mm512_setzero_ps(), c70 = _mm512_setzero_ps(),
         c71 = _mm512_setzero_ps(), c80 = _mm512_setzero_ps(), c81 = _mm512_setzero_ps(),
         c90 = _mm512_setzero_ps(), c91 = _mm512_setzero_ps(), ca0 = _mm512_setzero_ps(),
         ca1 = _mm512_setzero_ps(), cb0 = _mm512_setzero_ps(), cb1 = _mm512_setzero_ps();
#define M2C_ROW(r, x0, x1)                        \
  {                                               \
    const __m512 av = _mm512_set1_ps(a[r]);       \
    x0 = _mm512_fmadd_ps(av, b0, x0);             \
    x1 = _mm512_fmadd_ps(av, b1, x1);             \
  }
  for (int64_t k = 0; k < kc; ++k) {
    const __m512 b0 = _mm512_load_ps(b), b1 = _mm512_load_ps(b + 16);
    _mm_prefetch(reinterpret_cast<const char*>(b + 8 * kNr), _MM_HINT_T0);
    M2C_ROW(0, c00, c01) M2C_ROW(1, c10, c11) M2C_ROW(2, c20, c21) M2C_ROW(3, c30, c31)
    M2C_ROW(4, c40, c41) M2C_ROW(5, c50, c51) M2C_ROW(6, c60, c61) M2C_ROW(7, c70, c71)
    M2C_ROW(8, c80, c81) M2C_ROW(9, c90, c91) M2C_ROW(10, ca0, ca1) M2C_ROW(11, cb0, cb1)
    a += kMr;
    b += kNr;
  }
#undef M2C_ROW
  const __m512 acc[kMr][2] = {{c00, c01}, {c10, c11}, {c20, c21}, {c30, c31},
                              {c40, c41}, {c50, c51}, {c60, c61}, {c70, c71},
                              {c80, c81}, {c90, c91}, {ca0, ca1}, {cb0, cb1}};
  const __m512 va = _mm512_set1_ps(alpha), vb = _mm512_set1_ps(beta);
  const __mmask16 m0 = nr >= 16 ? __mmask16(0xFFFF) : __mmask16((1u << nr) - 1);
  const __mmask16 m1 = nr >= 32 ? __mmask16(0xFFFF)
                                : nr <= 16 ? __mmask16(0) : __mmask16((1u << (nr - 16)) - 1);
  for (int r = 0; r < mr; ++r) {
    float* c = C + r * ldc;
    const __mmask16 mk[2] = {m0, m1};
    for (int h = 0; h < 2; ++h) {
      if (!mk[h]) continue;
      __m512 v;
      if (first && beta == 0.f) {
        v = _mm512_mul_ps(va, acc[r][h]);
      } else {
        __m512 old = _mm512_maskz_loadu_ps(mk[h], c + 16 * h);
        if (first && beta != 1.f) old = _mm512_mul_ps(vb, old);
        v = _mm512_fmadd_ps(va, acc[r][h], old);
      }
      _mm512_mask_storeu_ps(c + 16 * h, mk[h], v);
    }
  }
}

// The whole product on the calling thread.
void packed_gemm(bool ta, bool tb, int64_t M, int64_t N, int64_t K, float alpha, const float* A,
                 int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc) {
  thread_local PackBuf abuf, bbuf;
  const int64_t nk = n_kchunks(K);
  const int64_t kc_max = (K + nk - 1) / nk;
  float* Ap = abuf.get(static_cast<size_t>((kMc + kMr) * kc_max));
  float* Bp = bbuf.get(static_cast<size_t>(
      (std::min(kNc, (N + kNr - 1) / kNr * kNr) + kNr) * kc_max));
  for (int64_t jc = 0; jc < N; jc += kNc) {
    const int64_t nc = std::min(kNc, N - jc);
    for (int64_t q = 0; q < nk; ++q) {
      const int64_t p0 = kchunk_begin(K, q), kc = kchunk_begin(K, q + 1) - p0;
      pack_b(tb, B, ldb, jc, nc, p0, kc, Bp);
      for (int64_t ic = 0; ic < M; ic += kMc) {
        const int64_t mc = std::min(kMc, M - ic);
        pack_a(ta, A, lda, ic, mc, p0, kc, Ap);
        for (int64_t jr = 0; jr < nc; jr += kNr) {
          const int nr = static_cast<int>(std::min<int64_t>(kNr, nc - jr));
          for (int64_t ir = 0; ir < mc; ir += kMr) {
            const int mr = static_cast<int>(std::min<int64_t>(kMr, mc - ir));
            micro_kernel(kc, Ap + ir * kc, Bp + jr * kc, C + (ic + ir) * ldc + jc + jr, ldc, mr,
                         nr, alpha, beta, q == 0);
          }
        }
      }
    }
  }
}

void gemm_block(bool ta, bool tb, int64_t m, int64_t n, int64_t k, float alpha, const float* A,
                int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc) {
  if (k == 0) {
    scale_c(m, n, beta, C, ldc);
    return;
  }
  packed_gemm(ta, tb, m, n, k, alpha, A, lda, B, ldb, beta, C, ldc);
}

constexpr int64_t kRowAlign = kMr, kColAlign = kNr;

#else  // Eigen fallback

using RowMat = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using CMap = Eigen::Map<const RowMat, Eigen::Unaligned, Eigen::OuterStride<>>;
using MMap = Eigen::Map<RowMat, Eigen::Unaligned, Eigen::OuterStride<>>;

// One block: C (m,n) = alpha op(A) op(B) + beta C, where A, B, C already point at the block.
void gemm_block(bool ta, bool tb, int64_t m, int64_t n, int64_t k, float alpha, const float* A,
                int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc) {
  scale_c(m, n, beta, C, ldc);
  if (k == 0) return;
  MMap c(C, m, n, Eigen::OuterStride<>(ldc));
  // A is (m,k) row-major, or (k,m) when transposed; B is (k,n), or (n,k) when transposed.
  if (!ta && !tb) {
    c.noalias() += alpha * (CMap(A, m, k, Eigen::OuterStride<>(lda)) *
                            CMap(B, k, n, Eigen::OuterStride<>(ldb)));
  } else if (!ta && tb) {
    c.noalias() += alpha * (CMap(A, m, k, Eigen::OuterStride<>(lda)) *
                            CMap(B, n, k, Eigen::OuterStride<>(ldb)).transpose());
  } else if (ta && !tb) {
    c.noalias() += alpha * (CMap(A, k, m, Eigen::OuterStride<>(lda)).transpose() *
                            CMap(B, k, n, Eigen::OuterStride<>(ldb)));
  } else {
    c.noalias() += alpha * (CMap(A, k, m, Eigen::OuterStride<>(lda)).transpose() *
                            CMap(B, n, k, Eigen::OuterStride<>(ldb)).transpose());
  }
}

constexpr int64_t kRowAlign = 8, kColAlign = 16;

#endif

}  // namespace

void gemm_serial(bool ta, bool tb, int64_t M, int64_t N, int64_t K, float alpha, const float* A,
                 int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc) {
  check_args(ta, tb, M, N, K, lda, ldb, ldc);
  if (M == 0 || N == 0) return;
  gemm_block(ta, tb, M, N, K, alpha, A, lda, B, ldb, beta, C, ldc);
}

void gemm(bool ta, bool tb, int64_t M, int64_t N, int64_t K, float alpha, const float* A,
          int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc) {
  check_args(ta, tb, M, N, K, lda, ldb, ldc);
  if (M == 0 || N == 0) return;
  const double flops = 2.0 * M * N * K;
  const bool split_cols = N >= M;
  const int64_t len = split_cols ? N : M;
  const int64_t align = split_cols ? kColAlign : kRowAlign;
#if M2C_GEMM_PACKED
  // Packed kernel: every element's summation order is independent of the split, so the grid may
  // follow the thread count: 2 blocks per thread (dynamic, for a shared machine), each >= 128.
  int64_t nblk = flops >= 4.0e6 ? 2 * std::max(1, num_threads()) : 1;
  nblk = std::min<int64_t>(nblk, std::max<int64_t>(1, len / 128));
  if (num_threads() <= 1) nblk = 1;
#else
  // Eigen: the grid is a function of the shape only. Split the larger output dim into nblk parts
  // (aligned to 16 columns / 8 rows, each >= 64 wide), more parts for bigger products.
  int64_t nblk = 1;
  if (flops >= 4.0e6) nblk = 2;
  if (flops >= 3.2e7) nblk = 4;
  if (flops >= 1.0e9) nblk = 8;
  nblk = std::min<int64_t>(nblk, std::max<int64_t>(1, len / 64));
#endif
  if (nblk <= 1 || in_parallel_region()) {
    gemm_block(ta, tb, M, N, K, alpha, A, lda, B, ldb, beta, C, ldc);
    return;
  }
  int64_t step = (len + nblk - 1) / nblk;
  step = (step + align - 1) / align * align;
  nblk = (len + step - 1) / step;
  M2C_PARALLEL_FOR_DYNAMIC
  for (int64_t b = 0; b < nblk; ++b) {
    const int64_t lo = b * step, hi = std::min(len, lo + step);
    if (split_cols) {
      const float* Bb = tb ? B + lo * ldb : B + lo;
      gemm_block(ta, tb, M, hi - lo, K, alpha, A, lda, Bb, ldb, beta, C + lo, ldc);
    } else {
      const float* Ab = ta ? A + lo : A + lo * lda;
      gemm_block(ta, tb, hi - lo, N, K, alpha, Ab, lda, B, ldb, beta, C + lo * ldc, ldc);
    }
  }
}

}  // namespace m2c::tensor
