// Single-precision GEMM, the one matrix-multiply kernel of m2c, and its bf16 variant.
//
// With AVX-512 (compile time, -march=native on this machine) a packed BLIS-style GEMM: op(A) and
// op(B) are packed into MR-row / NR-column micro-panels (zero padded, transposes resolved while
// packing), and a 12x32 register-blocked micro-kernel (24 zmm accumulators, broadcast-FMA) runs
// over them. op(B) is packed per block of columns (all of K, <= 8 MB, two buffers alternating)
// by the whole team, op(A) per tile of <= 192 rows x chunk by the thread that uses it, right
// before use; one parallel region per product, tasks handed out dynamically with no barrier
// (see GemmJob). The inner dimension is cut into fixed chunks of at most kKc (a function of K
// only): every C element is  C = beta C + alpha sum_chunk0, then C += alpha sum_chunk for each
// further chunk, each chunk an FMA chain in k order. That order does not depend on where the
// element sits in a tile, on M, N, or on how C is split between threads, so results are
// bit-identical for any thread count and gemm() == gemm_serial() bit for bit.
// Precision::bf16 (AVX512_BF16, checked at run time) runs the same scheduler over panels of
// bf16 pairs with a vdpbf16ps micro-kernel of the same 12x32 shape and chunks of kKc16 values
// (see "bf16" below); elsewhere it falls back to fp32.
// Without AVX-512: Eigen maps (EIGEN_DONT_PARALLELIZE), parallelised over a fixed grid of output
// blocks that depends only on (M, N, K).
#include "m2c/tensor/gemm.h"

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <string>
#include <tuple>
#include <utility>
#include <vector>

#include "m2c/base/error.h"
#include "m2c/base/log.h"
#include "m2c/base/parallel.h"

// GCC 12 flags the intentionally undefined vectors inside its own AVX-512 intrinsics (masked
// loads, the unpacks' `__m512 __Y = __Y` placeholder, Eigen's GEBP kernel) as (maybe-)
// uninitialized, depending on where they are inlined: a false positive in a system header.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#if defined(__AVX512F__)
#include <cpuid.h>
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
constexpr int64_t kMc = 192;   // max rows of a packed A block (mc, kc): 384 KB, in L2
constexpr int kPfB = 8;        // B prefetch distance in the micro-kernel (k steps)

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

// Chunk boundaries of the packed inner dimension, D steps deep (fp32: D = K values; bf16: D =
// ceil(K / 2) pairs): nk chunks of nearly equal size <= dc (fp32: kKc; bf16: kKc16 / 2 pairs).
inline int64_t n_kchunks(int64_t D, int64_t dc) { return (D + dc - 1) / dc; }
inline int64_t kchunk_begin(int64_t D, int64_t dc, int64_t c) {
  const int64_t nk = n_kchunks(D, dc);
  const int64_t base = D / nk, extra = D % nk;  // the first `extra` chunks get one more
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

// Bp: ceil(nc/kNr) panels of (kc, kNr), panel p at Bp + p pstride (pstride >= kc kNr):
// Bp[p pstride + k kNr + c] = op(B)(p0 + k, j0 + p kNr + c).
void pack_b(bool tb, const float* B, int64_t ldb, int64_t j0, int64_t nc, int64_t p0, int64_t kc,
            float* Bp, int64_t pstride) {
  if (!tb) {  // B stored (K, N): row k read contiguously across the panels
    for (int64_t k = 0; k < kc; ++k) {
      const float* src = B + (p0 + k) * ldb + j0;
      for (int64_t jr = 0; jr < nc; jr += kNr) {
        const int nr = static_cast<int>(std::min<int64_t>(kNr, nc - jr));
        float* d = Bp + jr / kNr * pstride + k * kNr;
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
      interleave_rows(B + (j0 + jr + 16 * h) * ldb + p0, ldb, rows, kc,
                      Bp + jr / kNr * pstride + 16 * h, kNr, 16);
    }
  }
}

// The validity bits of an Im2colOperand: per tap k, bit l (l < L) set iff column l reads inside
// its own sample (0 <= l % T + k d - p < T). Each tap's row is padded by 8 bytes for bits_at.
struct Im2colBits {
  std::vector<uint8_t> bits;
  int64_t bytes_per_tap = 0;
  void build(const Im2colOperand& im, int64_t L) {
    bytes_per_tap = (L + 7) / 8 + 8;
    bits.assign(static_cast<size_t>(im.K * bytes_per_tap), 0);
    for (int64_t k = 0; k < im.K; ++k) {
      const int64_t base = k * im.d - im.p;
      uint8_t* b = bits.data() + k * bytes_per_tap;
      for (int64_t l = 0; l < L; ++l) {
        const int64_t t = l % im.T + base;
        if (t >= 0 && t < im.T) b[l >> 3] = static_cast<uint8_t>(b[l >> 3] | (1u << (l & 7)));
      }
    }
  }
  const uint8_t* tap(int64_t k) const { return bits.data() + k * bytes_per_tap; }
};

// 32 validity bits starting at bit l.
inline uint32_t bits_at(const uint8_t* b, int64_t l) {
  uint64_t w;
  std::memcpy(&w, b + (l >> 3), sizeof w);
  return static_cast<uint32_t>(w >> (l & 7));
}

// pack_b for an implicit im2col operand: the same Bp as pack_b on the materialised matrix.
// !tb: op(B) = col, rows p0 + k are (channel, tap) rows, columns j0 + ... are frames;
// tb: op(B) = col^T, rows p0 + k are frames, columns j0 + ... are (channel, tap) rows.
void pack_b_im2col(bool tb, const Im2colOperand& im, const Im2colBits& ib, int64_t j0, int64_t nc,
                   int64_t p0, int64_t kc, float* Bp, int64_t pstride) {
  auto row_src = [&](int64_t r) {  // col row r = (c, k) starts here; its bits
    const int64_t c = r / im.K, k = r % im.K;
    return std::pair<const float*, const uint8_t*>(im.x + c * im.ldx + k * im.d - im.p, ib.tap(k));
  };
  if (!tb) {
    for (int64_t k = 0; k < kc; ++k) {
      const auto [src, bits] = row_src(p0 + k);
      for (int64_t jr = 0; jr < nc; jr += kNr) {
        const int nr = static_cast<int>(std::min<int64_t>(kNr, nc - jr));
        const uint32_t m = bits_at(bits, j0 + jr);
        float* d = Bp + jr / kNr * pstride + k * kNr;
        _mm512_store_ps(d, _mm512_maskz_loadu_ps(lane_mask(nr) & __mmask16(m), src + j0 + jr));
        _mm512_store_ps(d + 16, _mm512_maskz_loadu_ps(lane_mask(nr - 16) & __mmask16(m >> 16),
                                                      src + j0 + jr + 16));
      }
    }
    return;
  }
  for (int64_t jr = 0; jr < nc; jr += kNr) {  // 16 (channel, tap) rows at a time, transposed
    const int nr = static_cast<int>(std::min<int64_t>(kNr, nc - jr));
    for (int h = 0; h < 2; ++h) {
      const int rows = std::max(0, std::min(16, nr - 16 * h));
      float* dst = Bp + jr / kNr * pstride + 16 * h;
      const float* src[16];
      const uint8_t* bits[16];
      for (int i = 0; i < rows; ++i) std::tie(src[i], bits[i]) = row_src(j0 + jr + 16 * h + i);
      int64_t k0 = 0;
      for (; k0 + 16 <= kc; k0 += 16) {
        __m512 r[16];
        for (int i = 0; i < 16; ++i)
          r[i] = i < rows ? _mm512_maskz_loadu_ps(__mmask16(bits_at(bits[i], p0 + k0)), src[i] + p0 + k0)
                          : _mm512_setzero_ps();
        transpose16(r);
        for (int kk = 0; kk < 16; ++kk) _mm512_store_ps(dst + (k0 + kk) * kNr, r[kk]);
      }
      for (; k0 < kc; ++k0) {
        float* d = dst + k0 * kNr;
        const int64_t l = p0 + k0;
        int i = 0;
        for (; i < rows; ++i) d[i] = (bits[i][l >> 3] >> (l & 7)) & 1 ? src[i][l] : 0.f;
        for (; i < 16; ++i) d[i] = 0.f;
      }
    }
  }
}

// The end of a micro-kernel: C tile (mr <= 12, nr <= 32) (first ? = beta C + alpha acc :
// += alpha acc), or with a column bias (beta 0) first = bias + alpha acc, the bits of C filled
// with bias and beta 1. Shared by the fp32 and bf16 kernels (inlined into both).
__attribute__((always_inline)) inline void store_tile(const __m512 (&acc)[kMr][2], float* C,
                                                      int64_t ldc, int mr, int nr, float alpha,
                                                      float beta, bool first, const float* bias) {
  const __m512 va = _mm512_set1_ps(alpha), vb = _mm512_set1_ps(beta);
  if (mr == kMr && nr == kNr) {
    const bool ow = first && beta == 0.f, sc = first && beta != 1.f;
    if (ow && bias) {
      const __m512 b0 = _mm512_loadu_ps(bias), b1 = _mm512_loadu_ps(bias + 16);
#pragma GCC unroll 12
      for (int r = 0; r < kMr; ++r) {
        _mm512_storeu_ps(C + r * ldc, _mm512_fmadd_ps(va, acc[r][0], b0));
        _mm512_storeu_ps(C + r * ldc + 16, _mm512_fmadd_ps(va, acc[r][1], b1));
      }
      return;
    }
#pragma GCC unroll 12
    for (int r = 0; r < kMr; ++r) {
      float* c = C + r * ldc;
      if (ow) {
        _mm512_storeu_ps(c, _mm512_mul_ps(va, acc[r][0]));
        _mm512_storeu_ps(c + 16, _mm512_mul_ps(va, acc[r][1]));
      } else {
        __m512 o0 = _mm512_loadu_ps(c), o1 = _mm512_loadu_ps(c + 16);
        if (sc) {
          o0 = _mm512_mul_ps(vb, o0);
          o1 = _mm512_mul_ps(vb, o1);
        }
        _mm512_storeu_ps(c, _mm512_fmadd_ps(va, acc[r][0], o0));
        _mm512_storeu_ps(c + 16, _mm512_fmadd_ps(va, acc[r][1], o1));
      }
    }
    return;
  }
  const __mmask16 m0 = nr >= 16 ? __mmask16(0xFFFF) : __mmask16((1u << nr) - 1);
  const __mmask16 m1 = nr >= 32   ? __mmask16(0xFFFF)
                       : nr <= 16 ? __mmask16(0)
                                  : __mmask16((1u << (nr - 16)) - 1);
  for (int r = 0; r < mr; ++r) {
    float* c = C + r * ldc;
    const __mmask16 mk[2] = {m0, m1};
    for (int h = 0; h < 2; ++h) {
      if (!mk[h]) continue;
      __m512 v;
      if (first && beta == 0.f && bias) {
        v = _mm512_fmadd_ps(va, acc[r][h], _mm512_maskz_loadu_ps(mk[h], bias + 16 * h));
      } else if (first && beta == 0.f) {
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

// C tile (mr <= 12, nr <= 32) (first ? = beta C + alpha acc : += alpha acc), acc = Ap^T Bp over kc;
// bias: see store_tile. Kept out of line: one call per kc-long loop costs nothing and keeps the
// tile loops small.
__attribute__((noinline)) void micro_kernel(int64_t kc, const float* __restrict a,
                                            const float* __restrict b, float* C, int64_t ldc,
                                            int mr, int nr, float alpha, float beta, bool first,
                                            const float* bias) {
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
    _mm_prefetch(reinterpret_cast<const char*>(b + kPfB * kNr), _MM_HINT_T0);
    _mm_prefetch(reinterpret_cast<const char*>(b + kPfB * kNr + 16), _MM_HINT_T0);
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
  store_tile(acc, C, ldc, mr, nr, alpha, beta, first, bias);
}

// ---- bf16: the same panels, each 32-bit word a pair (k, k+1) of bfloat16 ----
// A pair word holds op(X)(., k) in its low half and op(X)(., k + 1) in its high half, k even
// relative to the chunk start; a missing k + 1 (K odd) is zero. Ap panels (kcp, kMr) and Bp
// panels (kcp, kNr) of words, kcp = pairs of the chunk, so every offset of the fp32 code holds
// in words. Values are rounded to nearest even while packed (vcvtne2ps2bf16, which also flushes
// fp32 denormals to zero, as vdpbf16ps's DAZ would); a bf16-stored operand is widened exactly
// first and goes through the same conversion (an identity on it). These functions carry their
// own target attribute so the library builds without -mavx512bf16; they run only when CPUID
// reports AVX512_BF16.
#define M2C_BF16_TARGET __attribute__((target("avx512f,avx512bw,avx512vl,avx512bf16")))

constexpr int64_t kKc16 = 1024;   // max inner chunk of a bf16 product (k values; 512 pairs)
constexpr int64_t kMc16 = 192;    // rows of a packed bf16 A block (<= kMc)
constexpr int64_t kNsub16 = 256;  // columns one bf16 A micro-panel sweeps

// Prefetch the cache lines of elements [c, c + n) of a row of T.
template <class T>
inline void prefetch_row(const T* p, int64_t c, int64_t n) {
  const char* b = reinterpret_cast<const char*>(p + c);
  const char* e = reinterpret_cast<const char*>(p + c + n);
  for (; b < e; b += 64) _mm_prefetch(b, _MM_HINT_T0);
}

// One stored row of a bf16-path operand: load(c, m) = 16 values from column c as fp32 (lanes
// outside m zero); prefetch(c, n): the lines of columns [c, c + n).
struct RowF32 {
  const float* p;
  M2C_BF16_TARGET __m512 load(int64_t c, __mmask16 m) const {
    return _mm512_maskz_loadu_ps(m, p + c);
  }
  void prefetch(int64_t c, int64_t n) const { prefetch_row(p, c, n); }
};
struct RowU16 {  // bf16 storage, widened exactly
  const uint16_t* p;
  M2C_BF16_TARGET __m512 load(int64_t c, __mmask16 m) const {
    const __m512i w = _mm512_cvtepu16_epi32(_mm256_maskz_loadu_epi16(m, p + c));
    return _mm512_castsi512_ps(_mm512_slli_epi32(w, 16));
  }
  void prefetch(int64_t c, int64_t n) const { prefetch_row(p, c, n); }
};
struct RowIm2col {  // one (channel, tap) row of an im2col matrix: x shifted, validity bits
  const float* p;
  const uint8_t* bits;
  M2C_BF16_TARGET __m512 load(int64_t c, __mmask16 m) const {
    return _mm512_maskz_loadu_ps(m & __mmask16(bits_at(bits, c)), p + c);
  }
  void prefetch(int64_t c, int64_t n) const { prefetch_row(p, c, n); }
};

struct RowIm2colU16 {  // the same over bf16-stored activations, widened exactly
  const uint16_t* p;
  const uint8_t* bits;
  M2C_BF16_TARGET __m512 load(int64_t c, __mmask16 m) const {
    return RowU16{p}.load(c, m & __mmask16(bits_at(bits, c)));
  }
  void prefetch(int64_t c, int64_t n) const { prefetch_row(p, c, n); }
};

// The operands, row by row: a stored matrix (row r at x + r ld), or the im2col matrix (row r =
// channel r / K shifted by tap r % K).
template <class T, class Row>
struct SrcMat {
  const T* x;
  int64_t ld;
  Row row(int64_t r) const { return {x + r * ld}; }
};
using SrcF32 = SrcMat<float, RowF32>;
using SrcU16 = SrcMat<uint16_t, RowU16>;
template <class T, class Row>
struct SrcIm2colOf {
  const T* x;  // im->x or im->x16
  const Im2colOperand* im;
  const Im2colBits* ib;
  Row row(int64_t r) const {
    const int64_t c = r / im->K, k = r % im->K;
    return {x + c * im->ldx + k * im->d - im->p, ib->tap(k)};
  }
};
using SrcIm2col = SrcIm2colOf<float, RowIm2col>;
using SrcIm2colU16 = SrcIm2colOf<uint16_t, RowIm2colU16>;

// 32 values (two vectors lo, hi) rounded to bf16: 16 words, word i = (value 2i, value 2i + 1).
M2C_BF16_TARGET inline __m512 to_pairs(__m512 lo, __m512 hi) {
  return _mm512_castsi512_ps((__m512i)_mm512_cvtne2ps_pbh(hi, lo));
}

inline int clamp_lanes(int64_t n) { return static_cast<int>(std::clamp<int64_t>(n, 0, 32)); }

// to_bf16_as_packed with the packers' own instruction, 32 values at a time.
M2C_BF16_TARGET void to_bf16_packed_avx(const float* x, uint16_t* out, int64_t n) {
  for (int64_t i = 0; i < n; i += 32) {
    const int left = clamp_lanes(n - i);
    const __m512 lo = _mm512_maskz_loadu_ps(lane_mask(left), x + i);
    const __m512 hi = _mm512_maskz_loadu_ps(lane_mask(left - 16), x + i + 16);
    const __m512i v = (__m512i)_mm512_cvtne2ps_pbh(hi, lo);
    _mm512_mask_storeu_epi16(out + i, left >= 32 ? ~__mmask32(0) : (__mmask32(1) << left) - 1, v);
  }
}

// Rows r0 .. r0 + rows (<= 16) of s, whose stored rows run along k, transposed into pair words:
// dst[p dstride + i] = (s(r0 + i, k0 + 2p), s(r0 + i, k0 + 2p + 1)) for p < kcp, i < rows; zero
// for rows <= i < width and for k >= k0 + ke. (op(A) plain, op(B) = B^T, im2col^T.)
template <class Src>
M2C_BF16_TARGET void pack_pairs_t(const Src& s, int64_t r0, int rows, int64_t k0, int64_t ke,
                                  int64_t kcp, float* dst, int64_t dstride, int width) {
  decltype(s.row(0)) row[16];
  for (int i = 0; i < rows; ++i) row[i] = s.row(r0 + i);
  const __mmask16 wm = lane_mask(width);
  // Each step reads 32 values from each of up to 16 rows; their segments kPf steps ahead are
  // prefetched (16 row streams at once are more than the hardware prefetcher follows).
  constexpr int64_t kPf = 4;
  for (int64_t p = 0; p < kcp; p += 16) {
    if (p + 16 * kPf < kcp)
      for (int i = 0; i < rows; ++i) row[i].prefetch(k0 + 2 * (p + 16 * kPf), 32);
    const int left = clamp_lanes(ke - 2 * p);
    const __mmask16 m0 = lane_mask(left), m1 = lane_mask(left - 16);
    __m512 r[16];
    for (int i = 0; i < 16; ++i)
      r[i] = i < rows ? to_pairs(row[i].load(k0 + 2 * p, m0), row[i].load(k0 + 2 * p + 16, m1))
                      : _mm512_setzero_ps();
    transpose16(r);
    const int np = static_cast<int>(std::min<int64_t>(16, kcp - p));
    for (int q = 0; q < np; ++q) _mm512_mask_storeu_ps(dst + (p + q) * dstride, wm, r[q]);
  }
}

// Columns j0 .. j0 + nc of s, whose stored rows are k, interleaved by pairs of rows into panels
// of width W (12 or 32), panel jp at dst + jp pstride: dst[jp pstride + p W + c] = (s(k0 + 2p,
// j), s(k0 + 2p + 1, j)), j = j0 + jp W + c; zero for columns >= nc and k >= k0 + ke.
// (op(A) = A^T, op(B) plain, im2col.)
template <class Src>
M2C_BF16_TARGET void pack_pairs_n(const Src& s, int64_t j0, int64_t nc, int64_t k0, int64_t ke,
                                  int64_t kcp, float* dst, int W, int64_t pstride) {
  alignas(64) static constexpr uint16_t kIdx[32] = {0,  16, 1,  17, 2,  18, 3,  19, 4,  20, 5,
                                                    21, 6,  22, 7,  23, 8,  24, 9,  25, 10, 26,
                                                    11, 27, 12, 28, 13, 29, 14, 30, 15, 31};
  const __m512i idx = _mm512_load_si512(kIdx);
  // Blocks of kPb pairs, one panel at a time: 2 kPb row streams read and one panel written
  // sequentially (per pair over all panels, the writes would touch a page per panel); the
  // rows' next segments prefetched kPfPan panels ahead.
  constexpr int kPb = 4, kPfPan = 4;
  using Row = decltype(s.row(0));
  for (int64_t pb = 0; pb < kcp; pb += kPb) {
    const int np = static_cast<int>(std::min<int64_t>(kPb, kcp - pb));
    Row ra[kPb], rb[kPb];
    bool odd[kPb];
    for (int q = 0; q < np; ++q) {
      const int64_t k = k0 + 2 * (pb + q);
      odd[q] = 2 * (pb + q) + 1 >= ke;  // no row k + 1
      ra[q] = s.row(k);
      rb[q] = s.row(odd[q] ? k : k + 1);
    }
    for (int64_t jr = 0; jr < nc; jr += W) {
      if (kPfPan > 0 && jr + kPfPan * W < nc)
        for (int q = 0; q < np; ++q) {
          ra[q].prefetch(j0 + jr + kPfPan * W, W);
          if (!odd[q]) rb[q].prefetch(j0 + jr + kPfPan * W, W);
        }
      float* d = dst + jr / W * pstride + pb * W;
      for (int q = 0; q < np; ++q)
        for (int h = 0; h < W; h += 16) {
          const __mmask16 m = lane_mask(clamp_lanes(nc - jr - h));
          const __m512 lo = ra[q].load(j0 + jr + h, m);
          const __m512 hi = odd[q] ? _mm512_setzero_ps() : rb[q].load(j0 + jr + h, m);
          const __m512i v = _mm512_permutexvar_epi16(idx, _mm512_castps_si512(to_pairs(lo, hi)));
          _mm512_mask_storeu_epi32(d + q * W + h, lane_mask(W - h), v);
        }
    }
  }
}

// Calls f with the source object of a stored fp32 or bf16 operand.
template <class F>
void with_src(const float* f32, const uint16_t* bf16, int64_t ld, F&& f) {
  if (bf16)
    f(SrcU16{bf16, ld});
  else
    f(SrcF32{f32, ld});
}

// C tile += over kcp pairs: the fp32 micro-kernel's loop with vdpbf16ps, A broadcast by words.
M2C_BF16_TARGET __attribute__((noinline)) void micro_kernel_bf16(
    int64_t kcp, const float* __restrict a, const float* __restrict b, float* C, int64_t ldc,
    int mr, int nr, float alpha, float beta, bool first, const float* bias) {
  __m512 c00 = _mm512_setzero_ps(), c01 = _mm512_setzero_ps(), c10 = _mm512_setzero_ps(),
         c11 = _mm512_setzero_ps(), c20 = _mm512_setzero_ps(), c21 = _mm512_setzero_ps(),
         c30 = _mm512_setzero_ps(), c31 = _mm512_setzero_ps(), c40 = _mm512_setzero_ps(),
         c41 = _mm512_setzero_ps(), c50 = _mm512_setzero_ps(), c51 = _mm512_setzero_ps(),
         c60 = _mm512_setzero_ps(), c61 = _mm512_setzero_ps(), c70 = _mm512_setzero_ps(),
         c71 = _mm512_setzero_ps(), c80 = _mm512_setzero_ps(), c81 = _mm512_setzero_ps(),
         c90 = _mm512_setzero_ps(), c91 = _mm512_setzero_ps(), ca0 = _mm512_setzero_ps(),
         ca1 = _mm512_setzero_ps(), cb0 = _mm512_setzero_ps(), cb1 = _mm512_setzero_ps();
  const uint32_t* aw = reinterpret_cast<const uint32_t*>(a);
#define M2C_ROW(r, x0, x1)                                       \
  {                                                              \
    const __m512bh av = (__m512bh)_mm512_set1_epi32(int(aw[r])); \
    x0 = _mm512_dpbf16_ps(x0, av, b0);                           \
    x1 = _mm512_dpbf16_ps(x1, av, b1);                           \
  }
  for (int r = 0; r < mr; ++r) {
    _mm_prefetch(reinterpret_cast<const char*>(C + r * ldc), _MM_HINT_T0);
    _mm_prefetch(reinterpret_cast<const char*>(C + r * ldc + nr - 1), _MM_HINT_T0);
  }
  for (int64_t k = 0; k < kcp; ++k) {
    const __m512bh b0 = (__m512bh)_mm512_load_si512(b);
    const __m512bh b1 = (__m512bh)_mm512_load_si512(b + 16);
    _mm_prefetch(reinterpret_cast<const char*>(b + kPfB * kNr), _MM_HINT_T0);
    _mm_prefetch(reinterpret_cast<const char*>(b + kPfB * kNr + 16), _MM_HINT_T0);
    // clang-format off
    M2C_ROW(0, c00, c01) M2C_ROW(1, c10, c11) M2C_ROW(2, c20, c21) M2C_ROW(3, c30, c31)
    M2C_ROW(4, c40, c41) M2C_ROW(5, c50, c51) M2C_ROW(6, c60, c61) M2C_ROW(7, c70, c71)
    M2C_ROW(8, c80, c81) M2C_ROW(9, c90, c91) M2C_ROW(10, ca0, ca1) M2C_ROW(11, cb0, cb1)
    // clang-format on
    aw += kMr;
    b += kNr;
  }
#undef M2C_ROW
  const __m512 acc[kMr][2] = {{c00, c01}, {c10, c11}, {c20, c21}, {c30, c31},
                              {c40, c41}, {c50, c51}, {c60, c61}, {c70, c71},
                              {c80, c81}, {c90, c91}, {ca0, ca1}, {cb0, cb1}};
  store_tile(acc, C, ldc, mr, nr, alpha, beta, first, bias);
}

inline int64_t round_up(int64_t x, int64_t m) { return (x + m - 1) / m * m; }

// Cache blocking of the loops around the micro-kernel. None of these changes a bit of the
// result (only kKc's chunking does): they decide which tiles are computed when and by whom.
constexpr int64_t kBBlock = int64_t{1} << 21;  // max floats of a packed B block (8 MB; 2 buffers)
constexpr int64_t kNsub = 256;  // columns one A micro-panel sweeps: B (kc, 256) 512 KB, in L2
constexpr int64_t kBGroup = 4;  // B micro-panels packed per task
// bf16: max words of a packed B block (32 MB): op(A) is packed again for every block, so the
// fewer the better; the GPT products' B fit in one.
constexpr int64_t kBBlock16 = int64_t{1} << 23;

// Columns of one packed B block (all of the depth D, nc): N split into the fewest equal blocks
// (multiples of kNr) of at most max_words words (at least one micro-panel).
inline int64_t block_cols(int64_t N, int64_t D, int64_t max_words) {
  const int64_t np = round_up(N, kNr);
  const int64_t nblk = std::max<int64_t>(1, (np * D + max_words - 1) / max_words);
  return std::max<int64_t>(kNr, round_up((np + nblk - 1) / nblk, kNr));
}

// [lo, hi) of `count` items, part i of n (contiguous, sizes differ by at most one).
inline void share(int64_t count, int64_t i, int64_t n, int64_t& lo, int64_t& hi) {
  lo = count * i / n;
  hi = count * (i + 1) / n;
}

// Micro-panels of the next guided row task when `left` remain: ~left / (2 nt), in [4, kMc/kMr].
inline int64_t guided_size(int64_t left, int nt) {
  const int64_t s = std::max<int64_t>(4, (left + 2 * nt - 1) / (2 * nt));
  return std::min<int64_t>({s, kMc / kMr, left});
}

// The C tiles of one packed B block: row tasks of <= kMc rows x column tasks. One thread: row
// tasks of kMc rows. A team: enough tiles for the dynamic hand-out to balance the threads even
// when one of them is slowed (a shared machine): when M has >= 8 micro-panels per thread, row
// tasks only, shrinking like guided scheduling (about 1/(2 nt) of the rows left, >= 4 panels)
// so the last ones are small; else equal row tasks x column tasks (>= 4 B panels each; each
// column task packs its own copy of the A block, so no more than needed).
struct TaskGrid {
  int64_t row_tasks, col_tasks;
  bool guided;  // row task r: panels [GemmJob::guided_start[r], guided_start[r + 1])
};

TaskGrid task_grid(int64_t M, int64_t npan, int nt) {
  const int64_t mpan = (M + kMr - 1) / kMr;
  const int64_t rt = (mpan + kMc / kMr - 1) / (kMc / kMr);
  if (nt <= 1) return {rt, 1, false};
  if (mpan >= 8 * nt) {
    int64_t n = 0;
    for (int64_t left = mpan; left > 0; ++n) left -= guided_size(left, nt);
    return {n, 1, true};
  }
  int64_t ct = (2 * nt + rt - 1) / rt;
  while ((rt * ct) % nt != 0) ++ct;
  return {rt, std::max<int64_t>(1, std::min(ct, npan / 4)), false};
}

// One product's shared state. The work is one list of tasks, handed out in order by `next`:
// for each packed B block b (nc columns, all of K): its pack tasks (a group of kBGroup B panels
// of one inner chunk into Bp[b % 2]), then its C tiles. A tile waits until block b is fully
// packed; a pack task of block b waits until every tile of block b - 2 (the previous user of
// its buffer) is done. Both only wait for tasks earlier in the list, which have already been
// taken by running threads, so the team never deadlocks, and it never meets at a barrier.
struct GemmJob {
  bool ta, tb;
  bool bf16;  // the bf16 kernel: packed depth in pairs of k, panels of pair words
  int64_t M, N, K;
  int64_t D, dc;  // packed depth (K or ceil(K / 2) pairs) and its max chunk
  float alpha, beta;
  const float* A;
  const uint16_t* A16;  // bf16-stored A (A null then); bf16 kernel only
  int64_t lda;
  const float* B;
  const uint16_t* B16;
  int64_t ldb;
  const Im2colOperand* im;  // B is this implicit im2col (B, ldb unused), or null
  const Im2colBits* im_bits;
  const float* bias;  // (N) added to every row of C with the first chunk (beta 0), or null
  float* C;
  int64_t ldc;
  float* Bp[2];
  int64_t nk, ncb, nblocks;  // inner chunks, columns per B block, B blocks
  int64_t chunk_begin(int64_t q) const { return kchunk_begin(D, dc, q); }
  const int64_t* guided_start;     // panel where each guided row task starts (+ the end)
  std::atomic<int64_t> next{0};
  std::atomic<int64_t>* packed;    // finished pack tasks per block
  std::atomic<int64_t>* computed;  // finished tiles per block
};

// Per-thread array of task counters, grown on demand (no allocation per product).
struct Counters {
  std::unique_ptr<std::atomic<int64_t>[]> p;
  int64_t n = 0;
  std::atomic<int64_t>* get(int64_t want) {
    if (want > n) {
      p = std::make_unique<std::atomic<int64_t>[]>(static_cast<size_t>(want));
      n = want;
    }
    for (int64_t i = 0; i < want; ++i) p[i].store(0, std::memory_order_relaxed);
    return p.get();
  }
};

// Waits until counter >= target: a bounded spin (kWaitSpins pauses, about 30 us at this
// machine's 32 ns per pause), then asleep on the counter (a futex), woken by the finishing task's
// notify. On a shared machine the task we wait for may sit on a descheduled thread; a waiter that
// kept spinning would hold the core that thread needs.
constexpr int kWaitSpins = 1024;
inline void wait_until(const std::atomic<int64_t>& counter, int64_t target) {
  for (int spins = 0; spins < kWaitSpins; ++spins) {
    if (counter.load(std::memory_order_acquire) >= target) return;
    _mm_pause();
  }
  for (int64_t v = counter.load(std::memory_order_acquire); v < target;
       v = counter.load(std::memory_order_acquire))
    counter.wait(v, std::memory_order_acquire);
}

// Marks one task of a counter done and wakes its waiters.
inline void finish_task(std::atomic<int64_t>& counter) {
  counter.fetch_add(1, std::memory_order_release);
  counter.notify_all();
}

// Block b's columns and task counts.
struct BlockInfo {
  int64_t jc, nc, npan, groups, pack_tasks, tiles;
  TaskGrid grid;
};

BlockInfo block_info(const GemmJob& j, int64_t b, int nt) {
  BlockInfo o;
  o.jc = b * j.ncb;
  o.nc = std::min(j.ncb, j.N - o.jc);
  o.npan = (o.nc + kNr - 1) / kNr;
  o.groups = (o.npan + kBGroup - 1) / kBGroup;
  o.pack_tasks = o.groups * j.nk;
  o.grid = task_grid(j.M, o.npan, nt);
  o.tiles = o.grid.row_tasks * o.grid.col_tasks;
  return o;
}

// bf16 pack_a: Ap panels of pair words for rows [i0, i0 + mc), pairs [p0, p0 + kcp).
void pack_a_bf16(const GemmJob& j, int64_t i0, int64_t mc, int64_t p0, int64_t kcp, float* Ap) {
  const int64_t k0 = 2 * p0, ke = std::min(j.K, 2 * (p0 + kcp)) - k0;
  with_src(j.A, j.A16, j.lda, [&](const auto& s) {
    if (j.ta) {  // A stored (K, M): pairs of rows interleaved, 12 columns per panel
      pack_pairs_n(s, i0, mc, k0, ke, kcp, Ap, kMr, kMr * kcp);
      return;
    }
    for (int64_t ir = 0; ir < mc; ir += kMr)  // A stored (M, K): 12 rows transposed
      pack_pairs_t(s, i0 + ir, static_cast<int>(std::min<int64_t>(kMr, mc - ir)), k0, ke, kcp,
                   Ap + ir * kcp, kMr, kMr);
  });
}

// bf16 pack_b: Bp panels of pair words for columns [j0, j0 + nc), pairs [p0, p0 + kcp).
void pack_b_bf16(const GemmJob& j, int64_t j0, int64_t nc, int64_t p0, int64_t kcp, float* Bp,
                 int64_t pstride) {
  const int64_t k0 = 2 * p0, ke = std::min(j.K, 2 * (p0 + kcp)) - k0;
  auto pack = [&](const auto& s) {
    if (!j.tb) {  // stored rows are k: pairs of rows interleaved
      pack_pairs_n(s, j0, nc, k0, ke, kcp, Bp, kNr, pstride);
      return;
    }
    for (int64_t jr = 0; jr < nc; jr += kNr)  // stored rows are columns: 16 at a time transposed
      for (int h = 0; h < 2; ++h)
        pack_pairs_t(s, j0 + jr + 16 * h,
                     static_cast<int>(std::clamp<int64_t>(nc - jr - 16 * h, 0, 16)), k0, ke, kcp,
                     Bp + jr / kNr * pstride + 16 * h, kNr, 16);
  };
  if (j.im && j.im->x16)
    pack(SrcIm2colU16{j.im->x16, j.im, j.im_bits});
  else if (j.im)
    pack(SrcIm2col{j.im->x, j.im, j.im_bits});
  else
    with_src(j.B, j.B16, j.ldb, pack);
}

// Pack task t of block b: chunk q, panels [g kBGroup, ...) into Bp[b % 2] (chunk q at p0 Np).
// bf16 with the stored rows along k (op(B) = B or im2col): part g of the chunk's pairs for all
// the block's columns instead, so each task streams whole row segments.
void run_pack(const GemmJob& j, const BlockInfo& bi, int64_t b, int64_t t) {
  const int64_t q = t / bi.groups, g = t % bi.groups, c = g * kBGroup * kNr;
  const int64_t p0 = j.chunk_begin(q), kc = j.chunk_begin(q + 1) - p0;
  if (j.bf16 && !j.tb) {
    int64_t lo, hi;
    share(kc, g, bi.groups, lo, hi);
    pack_b_bf16(j, bi.jc, bi.nc, p0 + lo, hi - lo, j.Bp[b % 2] + p0 * bi.npan * kNr + lo * kNr,
                kNr * kc);
    return;
  }
  float* dst = j.Bp[b % 2] + p0 * bi.npan * kNr + c * kc;
  const int64_t nc = std::min(kBGroup * kNr, bi.nc - c);
  if (j.bf16)
    pack_b_bf16(j, bi.jc + c, nc, p0, kc, dst, kNr * kc);
  else if (j.im)
    pack_b_im2col(j.tb, *j.im, *j.im_bits, bi.jc + c, nc, p0, kc, dst, kNr * kc);
  else
    pack_b(j.tb, j.B, j.ldb, bi.jc + c, nc, p0, kc, dst, kNr * kc);
}

// Tile `task` of block b: the chunks in order, each packing op(A)(its rows, chunk) into this
// thread's buffer right before use and sweeping, per A micro-panel (L1), the B micro-panels of
// kNsub columns (L2). Every element gets beta C + alpha sum_chunk0, then + alpha sum_chunk1, ...
// kBf16: j.bf16 (kc and the panels in pairs); a template so the fp32 loop is untouched.
template <bool kBf16>
void run_tile(const GemmJob& j, const BlockInfo& bi, int64_t b, int64_t task, float* Ap) {
  const int64_t mpan = (j.M + kMr - 1) / kMr, Np = bi.npan * kNr;
  int64_t i0, i1, c0, c1;
  if (bi.grid.guided) {
    i0 = j.guided_start[task / bi.grid.col_tasks];
    i1 = j.guided_start[task / bi.grid.col_tasks + 1];
  } else {
    share(mpan, task / bi.grid.col_tasks, bi.grid.row_tasks, i0, i1);
  }
  share(bi.npan, task % bi.grid.col_tasks, bi.grid.col_tasks, c0, c1);
  i0 *= kMr;
  i1 = std::min(j.M, i1 * kMr);
  c0 *= kNr;
  c1 = std::min(bi.nc, c1 * kNr);
  for (int64_t q = 0; q < j.nk; ++q) {
    const int64_t p0 = j.chunk_begin(q), kc = j.chunk_begin(q + 1) - p0;
    const float* Bq = j.Bp[b % 2] + p0 * Np;
    constexpr int64_t mc_max = kBf16 ? kMc16 : kMc, nsub = kBf16 ? kNsub16 : kNsub;
    for (int64_t ic = i0; ic < i1; ic += mc_max) {
      const int64_t mc = std::min(mc_max, i1 - ic);
      if constexpr (kBf16)
        pack_a_bf16(j, ic, mc, p0, kc, Ap);
      else
        pack_a(j.ta, j.A, j.lda, ic, mc, p0, kc, Ap);
      for (int64_t js = c0; js < c1; js += nsub) {
        const int64_t je = std::min(c1, js + nsub);
        for (int64_t ir = 0; ir < mc; ir += kMr) {
          const int mr = static_cast<int>(std::min<int64_t>(kMr, mc - ir));
          const float* a = Ap + ir * kc;
          float* c_row = j.C + (ic + ir) * j.ldc + bi.jc;
          const float* bias = j.bias ? j.bias + bi.jc : nullptr;
          for (int64_t jr = js; jr < je; jr += kNr) {
            const int nr = static_cast<int>(std::min<int64_t>(kNr, je - jr));
            (kBf16 ? micro_kernel_bf16 : micro_kernel)(kc, a, Bq + jr * kc, c_row + jr, j.ldc, mr,
                                                       nr, j.alpha, j.beta, q == 0,
                                                       bias ? bias + jr : nullptr);
          }
        }
      }
    }
  }
}

// Every thread of the team (or the caller alone) takes tasks until the list is exhausted.
void gemm_worker(GemmJob& j, int nt) {
  thread_local PackBuf abuf;
  float* Ap = abuf.get(static_cast<size_t>(kMc * j.chunk_begin(1)));
  int64_t b = 0, begin = 0;  // current block and its first task index
  BlockInfo bi = block_info(j, 0, nt);
  for (;;) {
    const int64_t t = j.next.fetch_add(1, std::memory_order_relaxed);
    while (b < j.nblocks && t >= begin + bi.pack_tasks + bi.tiles) {
      begin += bi.pack_tasks + bi.tiles;
      if (++b < j.nblocks) bi = block_info(j, b, nt);
    }
    if (b >= j.nblocks) return;
    const int64_t u = t - begin;
    if (u < bi.pack_tasks) {
      if (b >= 2) wait_until(j.computed[b - 2], block_info(j, b - 2, nt).tiles);
      run_pack(j, bi, b, u);
      finish_task(j.packed[b]);
    } else {
      wait_until(j.packed[b], bi.pack_tasks);
      if (j.bf16)
        run_tile<true>(j, bi, b, u - bi.pack_tasks, Ap);
      else
        run_tile<false>(j, bi, b, u - bi.pack_tasks, Ap);
      finish_task(j.computed[b]);
    }
  }
}

// C (M, N) = alpha op(A) op(B) + beta C. `par`: the OpenMP threads share the work in one
// parallel region; otherwise the calling thread does it all (same bits either way).
// im: B is that implicit im2col operand (B and ldb are ignored). bf16: the bf16 kernel (the
// caller checked the CPU); otherwise A and B must be fp32. bias (N; beta 0): C = bias + alpha
// op(A) op(B), the bits of C filled with bias and beta 1.
void packed_gemm(bool par, bool bf16, bool ta, bool tb, int64_t M, int64_t N, int64_t K,
                 float alpha, GemmIn A, int64_t lda, GemmIn B, int64_t ldb, float beta, float* C,
                 int64_t ldc, const Im2colOperand* im = nullptr, const float* bias = nullptr) {
  if (K == 0) {
    if (bias)
      for (int64_t r = 0; r < M; ++r) std::copy_n(bias, N, C + r * ldc);
    else
      scale_c(M, N, beta, C, ldc);
    return;
  }
  const int nt = par ? std::max(1, num_threads()) : 1;
  GemmJob j;
  j.ta = ta;
  j.tb = tb;
  j.bf16 = bf16;
  j.M = M;
  j.N = N;
  j.K = K;
  j.D = bf16 ? (K + 1) / 2 : K;
  j.dc = bf16 ? kKc16 / 2 : kKc;
  j.alpha = alpha;
  j.beta = beta;
  j.A = A.f32;
  j.A16 = A.bf16;
  j.lda = lda;
  j.B = B.f32;
  j.B16 = B.bf16;
  j.ldb = ldb;
  j.im = im;
  thread_local Im2colBits im_bits;  // the caller's, shared by its team
  if (im) im_bits.build(*im, tb ? K : N);
  j.im_bits = &im_bits;
  j.bias = bias;
  j.C = C;
  j.ldc = ldc;
  j.nk = n_kchunks(j.D, j.dc);
  j.ncb = block_cols(N, j.D, bf16 ? kBBlock16 : kBBlock);
  j.nblocks = (N + j.ncb - 1) / j.ncb;
  const TaskGrid g = task_grid(M, (std::min(j.ncb, N) + kNr - 1) / kNr, nt);
  std::vector<int64_t> starts;
  if (g.guided) {
    starts.push_back(0);
    for (int64_t left = (M + kMr - 1) / kMr; left > 0;) {
      left -= guided_size(left, nt);
      starts.push_back((M + kMr - 1) / kMr - left);
    }
  }
  j.guided_start = starts.data();
  thread_local Counters counters;  // the caller's, shared by its team
  j.packed = counters.get(2 * j.nblocks);
  j.computed = j.packed + j.nblocks;
  thread_local PackBuf bbuf[2];
  const size_t block_floats = static_cast<size_t>(j.ncb * j.D);
  j.Bp[0] = bbuf[0].get(block_floats);
  j.Bp[1] = j.nblocks > 1 ? bbuf[1].get(block_floats) : j.Bp[0];
  if (nt <= 1) {
    gemm_worker(j, 1);
    return;
  }
#ifdef M2C_HAVE_OPENMP
#pragma omp parallel num_threads(nt)
  gemm_worker(j, nt);
#endif
}

void gemm_block(bool ta, bool tb, int64_t m, int64_t n, int64_t k, float alpha, const float* A,
                int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc) {
  packed_gemm(false, false, ta, tb, m, n, k, alpha, A, lda, B, ldb, beta, C, ldc);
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

#if M2C_GEMM_PACKED
// Whether the packed kernel shares a product of this many flops with the OpenMP team: big enough,
// a team to share with, and not already inside someone's parallel region.
bool packed_in_parallel(double flops) {
  return flops >= 4.0e6 && num_threads() > 1 && !in_parallel_region();
}
#endif

// The fp32 product of fp32 operands (the kernel above, or Eigen over a fixed grid of blocks);
// bias (N, beta 0): C = bias + alpha op(A) op(B), as packed_gemm.
void gemm_f32(bool ta, bool tb, int64_t M, int64_t N, int64_t K, float alpha, const float* A,
              int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc,
              const float* bias) {
  const double flops = 2.0 * M * N * K;
#if M2C_GEMM_PACKED
  // Packed kernel: no element's summation order depends on the split, so the work is shared
  // by whatever threads there are.
  packed_gemm(packed_in_parallel(flops), false, ta, tb, M, N, K, alpha, A, lda, B, ldb, beta, C,
              ldc, nullptr, bias);
#else
  if (bias) {  // the rows filled with the bias, then accumulated into
    for (int64_t r = 0; r < M; ++r) std::copy_n(bias, N, C + r * ldc);
    beta = 1.f;
  }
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

// Why Precision::bf16 runs the fp32 kernel in this process, empty if it does not. Decided once:
// CPUID leaf 7 subleaf 1, EAX bit 5 (AVX512_BF16), and M2C_DISABLE_BF16 (set and not "0").
const std::string& bf16_fallback_reason() {
  static const std::string reason = []() -> std::string {
    const char* env = std::getenv("M2C_DISABLE_BF16");
    if (env != nullptr && *env != '\0' && std::strcmp(env, "0") != 0)
      return "M2C_DISABLE_BF16 is set";
#if M2C_GEMM_PACKED
    unsigned eax = 0, ebx = 0, ecx = 0, edx = 0;
    if (!__get_cpuid_count(7, 0, &eax, &ebx, &ecx, &edx) || eax < 1 ||  // eax: max subleaf
        !__get_cpuid_count(7, 1, &eax, &ebx, &ecx, &edx) || (eax & (1u << 5)) == 0)
      return "this CPU lacks AVX512_BF16";
    return {};
#else
    return "m2c was built without AVX-512";
#endif
  }();
  return reason;
}

// Whether a product of precision prec runs the bf16 kernel; the first bf16 request that cannot
// logs one warning line.
bool run_bf16(Precision prec) {
  if (prec != Precision::bf16) return false;
  if (bf16_gemm_available()) return true;
  static std::atomic<bool> warned{false};
  if (!warned.exchange(true))
    log_warn("gemm: Precision::bf16 runs the fp32 kernel instead (", bf16_fallback_reason(), ")");
  return false;
}

// Operand x, (rows, cols) with row stride ld, as fp32: its own pointer, or its bf16 values
// widened (exactly) into tmp, ld then becoming cols.
const float* fp32_view(GemmIn x, int64_t rows, int64_t cols, int64_t& ld, std::vector<float>& tmp) {
  if (x.bf16 == nullptr) return x.f32;
  tmp.resize(static_cast<size_t>(rows * cols));
  for (int64_t r = 0; r < rows; ++r) from_bf16(x.bf16 + r * ld, tmp.data() + r * cols, cols);
  ld = std::max<int64_t>(1, cols);
  return tmp.data();
}

void check_in(GemmIn A, GemmIn B, int64_t K) {
  M2C_CHECK(K == 0 || ((A.f32 != nullptr || A.bf16 != nullptr) &&
                       (B.f32 != nullptr || B.bf16 != nullptr)),
            "gemm: null operand");
}

}  // namespace

bool bf16_gemm_available() { return bf16_fallback_reason().empty(); }

int64_t gemm_inner_chunk(Precision prec) {
#if M2C_GEMM_PACKED
  return prec == Precision::bf16 && bf16_gemm_available() ? kKc16 : kKc;
#else
  (void)prec;
  return 0;
#endif
}

uint16_t to_bf16(float x) {
  uint32_t u;
  std::memcpy(&u, &x, sizeof u);
  if ((u & 0x7fffffffu) > 0x7f800000u) return static_cast<uint16_t>((u >> 16) | 0x40u);  // NaN
  u += 0x7fffu + ((u >> 16) & 1u);  // round to nearest, ties to even (overflow carries to inf)
  return static_cast<uint16_t>(u >> 16);
}

float from_bf16(uint16_t h) {
  const uint32_t u = static_cast<uint32_t>(h) << 16;
  float x;
  std::memcpy(&x, &u, sizeof x);
  return x;
}

void to_bf16(const float* x, uint16_t* out, int64_t n) {
  for (int64_t i = 0; i < n; ++i) out[i] = to_bf16(x[i]);
}

void to_bf16_as_packed(const float* x, uint16_t* out, int64_t n) {
  // Blocks of a fixed size (a multiple of 32) in parallel: each writes its own outputs.
  constexpr int64_t kBlock = int64_t{1} << 14;
  const int64_t nb = (n + kBlock - 1) / kBlock;
#if M2C_GEMM_PACKED
  const bool avx = bf16_gemm_available();
#endif
  M2C_PARALLEL_FOR_IF(n >= 4 * kBlock)
  for (int64_t b = 0; b < nb; ++b) {
    const int64_t i0 = b * kBlock, len = std::min(kBlock, n - i0);
#if M2C_GEMM_PACKED
    if (avx) {
      to_bf16_packed_avx(x + i0, out + i0, len);
      continue;
    }
#endif
    for (int64_t i = i0; i < i0 + len; ++i) {
      uint32_t u;
      std::memcpy(&u, &x[i], sizeof u);
      // Zero and denormal inputs (exponent field 0) give the zero of their sign.
      out[i] = (u & 0x7f800000u) == 0 ? static_cast<uint16_t>((u >> 16) & 0x8000u) : to_bf16(x[i]);
    }
  }
}

void from_bf16(const uint16_t* h, float* out, int64_t n) {
  for (int64_t i = 0; i < n; ++i) out[i] = from_bf16(h[i]);
}

void gemm_serial(bool ta, bool tb, int64_t M, int64_t N, int64_t K, float alpha, GemmIn A,
                 int64_t lda, GemmIn B, int64_t ldb, float beta, float* C, int64_t ldc,
                 Precision prec) {
  check_args(ta, tb, M, N, K, lda, ldb, ldc);
  if (M == 0 || N == 0) return;
  check_in(A, B, K);
#if M2C_GEMM_PACKED
  if (run_bf16(prec)) {
    packed_gemm(false, true, ta, tb, M, N, K, alpha, A, lda, B, ldb, beta, C, ldc);
    return;
  }
#else
  run_bf16(prec);
#endif
  std::vector<float> wa, wb;
  const float* a = fp32_view(A, ta ? K : M, ta ? M : K, lda, wa);
  const float* b = fp32_view(B, tb ? N : K, tb ? K : N, ldb, wb);
  gemm_block(ta, tb, M, N, K, alpha, a, lda, b, ldb, beta, C, ldc);
}

void gemm_im2col(bool trans_b, int64_t M, int64_t N, int64_t Kd, float alpha, GemmIn A, int64_t lda,
                 const Im2colOperand& col, float beta, float* C, int64_t ldc, Precision prec) {
  const int64_t rows = trans_b ? N : Kd, L = trans_b ? Kd : N;  // col is (rows, L)
  M2C_CHECK((col.x != nullptr) != (col.x16 != nullptr) && col.T >= 1 && col.K >= 1 && col.d >= 1 &&
                col.p >= 0 && rows % col.K == 0 && L % col.T == 0 && col.ldx >= L,
            "gemm_im2col: bad operand (T=", col.T, " K=", col.K, " ldx=", col.ldx, ") for ", rows,
            " x ", L);
  check_args(false, trans_b, M, N, Kd, lda, trans_b ? Kd : N, ldc);
  if (M == 0 || N == 0) return;
  const GemmIn none(static_cast<const float*>(nullptr));
  const bool bf16 = run_bf16(prec);
  // The fp32 paths read fp32 activations: bf16-stored ones widened (exactly) first. Their
  // extent: (channels - 1) ldx + L values.
  Im2colOperand im = col;
  std::vector<float> wx;
  if (!bf16 && col.x16 != nullptr) {
    const int64_t n = (rows / col.K - 1) * col.ldx + L;
    wx.resize(static_cast<size_t>(n));
    from_bf16(col.x16, wx.data(), n);
    im.x = wx.data();
    im.x16 = nullptr;
  }
  check_in(A, im.x ? GemmIn(im.x) : GemmIn(im.x16), Kd);
#if M2C_GEMM_PACKED
  std::vector<float> wa;
  if (!bf16) A = fp32_view(A, M, Kd, lda, wa);
  packed_gemm(packed_in_parallel(2.0 * M * N * Kd), bf16, false, trans_b, M, N, Kd, alpha, A, lda,
              none, 0, beta, C, ldc, &im);
#else
  (void)none;
  std::vector<float> m(static_cast<size_t>(rows * L));
  for (int64_t r = 0; r < rows; ++r) {
    const int64_t base = r % im.K * im.d - im.p;
    const float* src = im.x + r / im.K * im.ldx;
    for (int64_t l = 0; l < L; ++l) {
      const int64_t t = l % col.T + base;
      m[r * L + l] = t >= 0 && t < col.T ? src[l + base] : 0.f;
    }
  }
  gemm(false, trans_b, M, N, Kd, alpha, A, lda, m.data(), L, beta, C, ldc);
#endif
}

namespace {

// gemm and gemm_bias: C (M, N) = alpha op(A) op(B) + (bias ? bias in every row : beta C).
void gemm_any(bool ta, bool tb, int64_t M, int64_t N, int64_t K, float alpha, GemmIn A, int64_t lda,
              GemmIn B, int64_t ldb, float beta, const float* bias, float* C, int64_t ldc,
              Precision prec) {
  check_args(ta, tb, M, N, K, lda, ldb, ldc);
  if (M == 0 || N == 0) return;
  check_in(A, B, K);
#if M2C_GEMM_PACKED
  if (run_bf16(prec)) {
    packed_gemm(packed_in_parallel(2.0 * M * N * K), true, ta, tb, M, N, K, alpha, A, lda, B, ldb,
                beta, C, ldc, nullptr, bias);
    return;
  }
#else
  run_bf16(prec);
#endif
  std::vector<float> wa, wb;
  const float* a = fp32_view(A, ta ? K : M, ta ? M : K, lda, wa);
  const float* b = fp32_view(B, tb ? N : K, tb ? K : N, ldb, wb);
  gemm_f32(ta, tb, M, N, K, alpha, a, lda, b, ldb, beta, C, ldc, bias);
}

}  // namespace

void gemm_bias(bool ta, bool tb, int64_t M, int64_t N, int64_t K, float alpha, GemmIn A,
               int64_t lda, GemmIn B, int64_t ldb, const float* bias, float* C, int64_t ldc,
               Precision prec) {
  M2C_CHECK(bias != nullptr, "gemm_bias: null bias");
  gemm_any(ta, tb, M, N, K, alpha, A, lda, B, ldb, 0.f, bias, C, ldc, prec);
}

void gemm(bool ta, bool tb, int64_t M, int64_t N, int64_t K, float alpha, GemmIn A, int64_t lda,
          GemmIn B, int64_t ldb, float beta, float* C, int64_t ldc, Precision prec) {
  gemm_any(ta, tb, M, N, K, alpha, A, lda, B, ldb, beta, nullptr, C, ldc, prec);
}

}  // namespace m2c::tensor
