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

// GCC 12 flags the intentionally undefined vectors inside its own AVX-512 intrinsics (masked
// loads, Eigen's GEBP kernel) as maybe-uninitialized: a false positive in a system header.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#if defined(__AVX512F__)
#include <immintrin.h>
#define M2C_GEMM_PACKED 1
#else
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
constexpr int64_t kKc = 512;   // max inner chunk (fixes the summation order)
constexpr int64_t kMc = 192;   // rows of a macro tile (its A block stays in L2)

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

// In-register transpose of a 16x16 block: on entry r[i] is row i, on return r[j] is column j.
inline void transpose16(__m512 r[16]) {
  __m512 t[16], u[16];
  for (int i = 0; i < 8; ++i) {  // interleave row pairs (32-bit)
    t[2 * i] = _mm512_unpacklo_ps(r[2 * i], r[2 * i + 1]);
    t[2 * i + 1] = _mm512_unpackhi_ps(r[2 * i], r[2 * i + 1]);
  }
  for (int i = 0; i < 4; ++i) {  // interleave pairs of pairs (64-bit): 4x4 blocks per 128-bit lane
    const __m512d a = _mm512_castps_pd(t[4 * i]), b = _mm512_castps_pd(t[4 * i + 2]);
    const __m512d c = _mm512_castps_pd(t[4 * i + 1]), d = _mm512_castps_pd(t[4 * i + 3]);
    u[4 * i] = _mm512_castpd_ps(_mm512_unpacklo_pd(a, b));
    u[4 * i + 1] = _mm512_castpd_ps(_mm512_unpackhi_pd(a, b));
    u[4 * i + 2] = _mm512_castpd_ps(_mm512_unpacklo_pd(c, d));
    u[4 * i + 3] = _mm512_castpd_ps(_mm512_unpackhi_pd(c, d));
  }
  for (int m = 0; m < 4; ++m) {  // move the 128-bit lanes into place
    const __m512 a0 = _mm512_shuffle_f32x4(u[m], u[4 + m], 0x88);
    const __m512 a1 = _mm512_shuffle_f32x4(u[m], u[4 + m], 0xdd);
    const __m512 b0 = _mm512_shuffle_f32x4(u[8 + m], u[12 + m], 0x88);
    const __m512 b1 = _mm512_shuffle_f32x4(u[8 + m], u[12 + m], 0xdd);
    r[m] = _mm512_shuffle_f32x4(a0, b0, 0x88);
    r[4 + m] = _mm512_shuffle_f32x4(a1, b1, 0x88);
    r[8 + m] = _mm512_shuffle_f32x4(a0, b0, 0xdd);
    r[12 + m] = _mm512_shuffle_f32x4(a1, b1, 0xdd);
  }
}

inline __mmask16 lane_mask(int n) {
  return n >= 16 ? __mmask16(0xFFFF) : n <= 0 ? __mmask16(0) : __mmask16((1u << n) - 1);
}

// Interleave `rows` (<= 16) stored rows src + r ld, columns [0, kc), into dst: dst[k dstride + r]
// = src[r ld + k] for r < rows, 0 for rows <= r < width (width <= 16 lanes are written per k).
void interleave_rows(const float* src, int64_t ld, int rows, int64_t kc, float* dst,
                     int64_t dstride, int width) {
  const __mmask16 wm = lane_mask(width);
  int64_t k0 = 0;
  for (; k0 + 16 <= kc; k0 += 16) {
    __m512 r[16];
    for (int i = 0; i < 16; ++i)
      r[i] = i < rows ? _mm512_loadu_ps(src + i * ld + k0) : _mm512_setzero_ps();
    transpose16(r);
    for (int kk = 0; kk < 16; ++kk) _mm512_mask_storeu_ps(dst + (k0 + kk) * dstride, wm, r[kk]);
  }
  for (; k0 < kc; ++k0) {
    float* d = dst + k0 * dstride;
    int i = 0;
    for (; i < rows; ++i) d[i] = src[i * ld + k0];
    for (; i < width; ++i) d[i] = 0.f;
  }
}

// Ap: ceil(mc/kMr) panels of (kc, kMr): Ap[panel][k][r] = op(A)(i0 + panel kMr + r, p0 + k).
void pack_a(bool ta, const float* A, int64_t lda, int64_t i0, int64_t mc, int64_t p0, int64_t kc,
            float* Ap) {
  if (ta) {  // A stored (K, M): row k holds op(A)(., k) contiguously; copy 12 at a time
    for (int64_t k = 0; k < kc; ++k) {
      const float* src = A + (p0 + k) * lda + i0;
      for (int64_t ir = 0; ir < mc; ir += kMr) {
        const int mr = static_cast<int>(std::min<int64_t>(kMr, mc - ir));
        const __m512 v = _mm512_maskz_loadu_ps(lane_mask(mr), src + ir);
        _mm512_mask_storeu_ps(Ap + ir * kc + k * kMr, lane_mask(kMr), v);
      }
    }
    return;
  }
  for (int64_t ir = 0; ir < mc; ir += kMr) {  // A stored (M, K): transpose 12 rows at a time
    const int mr = static_cast<int>(std::min<int64_t>(kMr, mc - ir));
    interleave_rows(A + (i0 + ir) * lda + p0, lda, mr, kc, Ap + ir * kc, kMr, kMr);
  }
}

// Bp: ceil(nc/kNr) panels of (kc, kNr): Bp[panel][k][c] = op(B)(p0 + k, j0 + panel kNr + c).
void pack_b(bool tb, const float* B, int64_t ldb, int64_t j0, int64_t nc, int64_t p0, int64_t kc,
            float* Bp) {
  if (!tb) {  // B stored (K, N): row k read contiguously across the panels
    for (int64_t k = 0; k < kc; ++k) {
      const float* src = B + (p0 + k) * ldb + j0;
      for (int64_t jr = 0; jr < nc; jr += kNr) {
        const int nr = static_cast<int>(std::min<int64_t>(kNr, nc - jr));
        float* d = Bp + jr * kc + k * kNr;
        _mm512_store_ps(d, _mm512_maskz_loadu_ps(lane_mask(nr), src + jr));
        _mm512_store_ps(d + 16, _mm512_maskz_loadu_ps(lane_mask(nr - 16), src + jr + 16));
      }
    }
    return;
  }
  for (int64_t jr = 0; jr < nc; jr += kNr) {  // B stored (N, K): transpose 16 rows at a time
    const int nr = static_cast<int>(std::min<int64_t>(kNr, nc - jr));
    for (int h = 0; h < 2; ++h) {
      const int rows = std::max(0, std::min(16, nr - 16 * h));
      interleave_rows(B + (j0 + jr + 16 * h) * ldb + p0, ldb, rows, kc, Bp + jr * kc + 16 * h,
                      kNr, 16);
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
  for (int r = 0; r < mr; ++r) {  // the C tile is needed right after the k loop
    _mm_prefetch(reinterpret_cast<const char*>(C + r * ldc), _MM_HINT_T0);
    _mm_prefetch(reinterpret_cast<const char*>(C + r * ldc + nr - 1), _MM_HINT_T0);
  }
  for (int64_t k = 0; k < kc; ++k) {
    const __m512 b0 = _mm512_load_ps(b), b1 = _mm512_load_ps(b + 16);
    _mm_prefetch(reinterpret_cast<const char*>(b + 8 * kNr), _MM_HINT_T0);
    _mm_prefetch(reinterpret_cast<const char*>(b + 8 * kNr + 16), _MM_HINT_T0);
    M2C_ROW(0, c00, c01) M2C_ROW(1, c10, c11) M2C_ROW(2, c20, c21) M2C_ROW(3, c30, c31)
    M2C_ROW(4, c40, c41) M2C_ROW(5, c50, c51) M2C_ROW(6, c60, c61) M2C_ROW(7, c70, c71)
    M2C_ROW(8, c80, c81) M2C_ROW(9, c90, c91) M2C_ROW(10, ca0, ca1) M2C_ROW(11, cb0, cb1)
    a += kMr;
    b += kNr;
  }
#undef M2C_ROW
  if (mr == kMr && nr == kNr) {
    const __m512 va = _mm512_set1_ps(alpha), vb = _mm512_set1_ps(beta);
    const bool ow = first && beta == 0.f, sc = first && beta != 1.f;
#define M2C_ST(r, x0, x1)                                                   \
  {                                                                         \
    float* c = C + r * ldc;                                                 \
    if (ow) {                                                               \
      _mm512_storeu_ps(c, _mm512_mul_ps(va, x0));                           \
      _mm512_storeu_ps(c + 16, _mm512_mul_ps(va, x1));                      \
    } else {                                                                \
      __m512 o0 = _mm512_loadu_ps(c), o1 = _mm512_loadu_ps(c + 16);         \
      if (sc) { o0 = _mm512_mul_ps(vb, o0); o1 = _mm512_mul_ps(vb, o1); }   \
      _mm512_storeu_ps(c, _mm512_fmadd_ps(va, x0, o0));                     \
      _mm512_storeu_ps(c + 16, _mm512_fmadd_ps(va, x1, o1));                \
    }                                                                       \
  }
    M2C_ST(0, c00, c01) M2C_ST(1, c10, c11) M2C_ST(2, c20, c21) M2C_ST(3, c30, c31)
    M2C_ST(4, c40, c41) M2C_ST(5, c50, c51) M2C_ST(6, c60, c61) M2C_ST(7, c70, c71)
    M2C_ST(8, c80, c81) M2C_ST(9, c90, c91) M2C_ST(10, ca0, ca1) M2C_ST(11, cb0, cb1)
#undef M2C_ST
    return;
  }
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

inline int64_t round_up(int64_t x, int64_t m) { return (x + m - 1) / m * m; }

// C (M, N) = alpha op(A) op(B) + beta C. op(A) is packed whole (every chunk q of the inner
// dimension at offset p0 Mp, panel ir at + ir kc), op(B) in column slabs of at most 16 M floats;
// then macro tiles of C run as independent tasks. `par`: both loops use the OpenMP threads.
void packed_gemm(bool par, bool ta, bool tb, int64_t M, int64_t N, int64_t K, float alpha,
                 const float* A, int64_t lda, const float* B, int64_t ldb, float beta, float* C,
                 int64_t ldc) {
  if (K == 0) {
    scale_c(M, N, beta, C, ldc);
    return;
  }
  thread_local PackBuf abuf, bbuf;
  const int64_t nk = n_kchunks(K), Mp = round_up(M, kMr), na = Mp / kMr;
  const int64_t slab = std::max<int64_t>(kNr, (int64_t{1} << 24) / K / kNr * kNr);
  float* Ap = abuf.get(static_cast<size_t>(Mp * K));
  float* Bp = bbuf.get(static_cast<size_t>(round_up(std::min(N, slab), kNr) * K));
  const int nt = par ? std::max(1, num_threads()) : 1;
  constexpr int64_t kGroup = 8;  // panels packed per task
  const int64_t ga = (na + kGroup - 1) / kGroup;
  for (int64_t j0 = 0; j0 < N; j0 += slab) {
    const int64_t nc = std::min(slab, N - j0), Np = round_up(nc, kNr), nb = Np / kNr;
    const int64_t gb = (nb + kGroup - 1) / kGroup;
    const int64_t npa = j0 == 0 ? ga * nk : 0;  // A is packed once, with the first slab
    const int64_t ntask = npa + gb * nk;
#ifdef M2C_HAVE_OPENMP
#pragma omp parallel for schedule(static) if (par)
#endif
    for (int64_t t = 0; t < ntask; ++t) {
      if (t < npa) {
        const int64_t q = t / ga, ir = (t % ga) * kGroup * kMr;
        const int64_t p0 = kchunk_begin(K, q), kc = kchunk_begin(K, q + 1) - p0;
        pack_a(ta, A, lda, ir, std::min<int64_t>(kGroup * kMr, M - ir), p0, kc,
               Ap + p0 * Mp + ir * kc);
      } else {
        const int64_t u = t - npa, q = u / gb, jr = (u % gb) * kGroup * kNr;
        const int64_t p0 = kchunk_begin(K, q), kc = kchunk_begin(K, q + 1) - p0;
        pack_b(tb, B, ldb, j0 + jr, std::min<int64_t>(kGroup * kNr, nc - jr), p0, kc,
               Bp + p0 * Np + jr * kc);
      }
    }
    // Macro tiles (tm, tn), shrunk until there are >= 2 per thread (no effect on any bit).
    int64_t tm = kMc, tn = 256;
    auto count = [&] { return ((M + tm - 1) / tm) * ((nc + tn - 1) / tn); };
    while (par && count() < 2 * nt && (tn > kNr || tm > kMr)) {
      if (tn > kNr && (tn >= tm || tm <= kMr))
        tn /= 2;
      else
        tm = round_up(tm / 2, kMr);
    }
    const int64_t gi = (M + tm - 1) / tm, gj = (nc + tn - 1) / tn;
#ifdef M2C_HAVE_OPENMP
#pragma omp parallel for schedule(dynamic, 1) if (par)
#endif
    for (int64_t t = 0; t < gi * gj; ++t) {
      const int64_t i0 = (t / gj) * tm, i1 = std::min(M, i0 + tm);
      const int64_t c0 = (t % gj) * tn, c1 = std::min(nc, c0 + tn);
      for (int64_t q = 0; q < nk; ++q) {
        const int64_t p0 = kchunk_begin(K, q), kc = kchunk_begin(K, q + 1) - p0;
        const float* Aq = Ap + p0 * Mp;
        const float* Bq = Bp + p0 * Np;
        for (int64_t ir = i0; ir < i1; ir += kMr) {
          const int mr = static_cast<int>(std::min<int64_t>(kMr, i1 - ir));
          for (int64_t jr = c0; jr < c1; jr += kNr) {
            const int nr = static_cast<int>(std::min<int64_t>(kNr, c1 - jr));
            micro_kernel(kc, Aq + ir * kc, Bq + jr * kc, C + ir * ldc + j0 + jr, ldc, mr, nr,
                         alpha, beta, q == 0);
          }
        }
      }
    }
  }
}

void gemm_block(bool ta, bool tb, int64_t m, int64_t n, int64_t k, float alpha, const float* A,
                int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc) {
  packed_gemm(false, ta, tb, m, n, k, alpha, A, lda, B, ldb, beta, C, ldc);
}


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
#if M2C_GEMM_PACKED
  // Packed kernel: no element's summation order depends on the split, so the work is shared
  // by whatever threads there are.
  packed_gemm(flops >= 4.0e6 && num_threads() > 1 && !in_parallel_region(), ta, tb, M, N, K,
              alpha, A, lda, B, ldb, beta, C, ldc);
#else
  // Eigen: the grid is a function of the shape only. Split the larger output dim into nblk parts
  // (aligned to 16 columns / 8 rows, each >= 64 wide), more parts for bigger products.
  const bool split_cols = N >= M;
  const int64_t len = split_cols ? N : M;
  const int64_t align = split_cols ? 16 : 8;
  int64_t nblk = 1;
  if (flops >= 4.0e6) nblk = 2;
  if (flops >= 3.2e7) nblk = 4;
  if (flops >= 1.0e9) nblk = 8;
  nblk = std::min<int64_t>(nblk, std::max<int64_t>(1, len / 64));
  if (nblk <= 1 || in_parallel_region()) {
    gemm_block(ta, tb, M, N, K, alpha, A, lda, B, ldb, beta, C, ldc);
    return;
  }
  int64_t step = (len + nblk - 1) / nblk;
  step = (step + align - 1) / align * align;
  nblk = (len + step - 1) / step;
  M2C_PARALLEL_FOR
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
#endif
}

}  // namespace m2c::tensor
