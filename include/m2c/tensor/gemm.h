// Single-precision GEMM on row-major buffers, the one matrix-multiply kernel of m2c.
//
// C (M,N) = alpha * op(A) * op(B) + beta * C, op(X) = X or X^T; all matrices row-major with
// leading dimensions (row strides) lda/ldb/ldc. Eigen (built with EIGEN_DONT_PARALLELIZE) does
// each block single-threaded through Eigen::Map; gemm() splits C into a FIXED grid of blocks that
// depends only on (M, N, K) — never on the thread count — and runs the blocks in an OpenMP loop
// over disjoint outputs, so results are bit-identical for any number of threads (STYLE C14).
// Called inside an existing parallel region it runs serially (the caller owns the threads).
#pragma once

#include <cstdint>

namespace m2c::tensor {

// requires: M, N, K >= 0; lda >= (trans_a ? M : K); ldb >= (trans_b ? K : N); ldc >= N.
// beta == 0 overwrites C (NaNs in C are not propagated); otherwise C is scaled by beta first.
void gemm(bool trans_a, bool trans_b, int64_t M, int64_t N, int64_t K, float alpha, const float* A,
          int64_t lda, const float* B, int64_t ldb, float beta, float* C, int64_t ldc);

// The same product on the calling thread only (for use inside parallel loops over heads/batch).
void gemm_serial(bool trans_a, bool trans_b, int64_t M, int64_t N, int64_t K, float alpha,
                 const float* A, int64_t lda, const float* B, int64_t ldb, float beta, float* C,
                 int64_t ldc);

}  // namespace m2c::tensor
