// GEMM through Eigen maps, parallelised by our own OpenMP over a fixed grid of output blocks.
// The grid depends only on (M, N, K), so the summation order of every output element (and hence
// every bit of the result) is independent of the thread count.
#include "m2c/tensor/gemm.h"

// GCC 12 flags an intentionally undefined vector inside its own AVX-512 intrinsics as inlined
// into Eigen's GEBP kernel (a false positive in a system header).
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <Eigen/Core>
#include <algorithm>

#include "m2c/base/error.h"
#include "m2c/base/parallel.h"

namespace m2c::tensor {

namespace {

using RowMat = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using CMap = Eigen::Map<const RowMat, Eigen::Unaligned, Eigen::OuterStride<>>;
using MMap = Eigen::Map<RowMat, Eigen::Unaligned, Eigen::OuterStride<>>;

// One block: C (m,n) = alpha op(A) op(B) + beta C, where A, B, C already point at the block.
void gemm_block(bool ta, bool tb, int64_t m, int64_t n, int64_t k, float alpha, const float* A,
                int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc) {
  MMap c(C, m, n, Eigen::OuterStride<>(ldc));
  if (k == 0) {
    if (beta == 0.f)
      c.setZero();
    else if (beta != 1.f)
      c *= beta;
    return;
  }
  if (beta == 0.f)
    c.setZero();
  else if (beta != 1.f)
    c *= beta;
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

void check_args(bool ta, bool tb, int64_t M, int64_t N, int64_t K, int64_t lda, int64_t ldb,
                int64_t ldc) {
  M2C_CHECK(M >= 0 && N >= 0 && K >= 0, "gemm: negative size M=", M, " N=", N, " K=", K);
  M2C_CHECK(lda >= std::max<int64_t>(1, ta ? M : K) && ldb >= std::max<int64_t>(1, tb ? K : N) &&
                ldc >= std::max<int64_t>(1, N),
            "gemm: leading dimensions too small (lda=", lda, " ldb=", ldb, " ldc=", ldc,
            ") for M=", M, " N=", N, " K=", K);
}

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
  // The block grid: a function of the shape only. Split the larger output dim into nblk parts
  // (aligned to 16 columns / 8 rows, each >= 64 wide), more parts for bigger products.
  int64_t nblk = 1;
  if (flops >= 4.0e6) nblk = 2;
  if (flops >= 3.2e7) nblk = 4;
  if (flops >= 1.0e9) nblk = 8;
  const bool split_cols = N >= M;
  const int64_t len = split_cols ? N : M;
  const int64_t align = split_cols ? 16 : 8;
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
}

}  // namespace m2c::tensor
