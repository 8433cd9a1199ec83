// Single-precision GEMM on row-major buffers, the one matrix-multiply kernel of m2c.
//
// C (M,N) = alpha * op(A) * op(B) + beta * C, op(X) = X or X^T; all matrices row-major with
// leading dimensions (row strides) lda/ldb/ldc. With AVX-512 (compile time) a packed kernel
// whose per-element summation order depends on K only, so any split of C over threads gives the
// same bits and gemm() == gemm_serial() exactly; without AVX-512, Eigen (EIGEN_DONT_PARALLELIZE)
// over a FIXED grid of blocks that depends only on (M, N, K). Either way results are
// bit-identical for any number of threads (STYLE C14). Called inside an existing parallel region
// gemm() runs serially (the caller owns the threads).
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

// The im2col matrix of a stride-1, length-preserving conv1d over activations in (C, N, T)
// layout, as a GEMM operand that is never stored: col (C K, L), L = whole samples of T frames
// side by side, col[c K + k, l] = x[c ldx + l + k d - p] if 0 <= l % T + k d - p < T, else 0.
struct Im2colOperand {
  const float* x;
  int64_t ldx;  // row stride of x (>= L)
  int64_t T;    // frames per sample
  int64_t K;    // taps
  int d, p;     // dilation, padding
};

// C (M, N) = alpha A op(col) + beta C, A (M, Kd) row-major. trans_b false: op(col) = col, Kd =
// C K, N = L (a conv's forward); true: op(col) = col^T, Kd = L, N = C K (its weight gradient).
// Same bits as gemm() on the materialised col; the AVX-512 kernel packs col straight from x.
void gemm_im2col(bool trans_b, int64_t M, int64_t N, int64_t Kd, float alpha, const float* A,
                 int64_t lda, const Im2colOperand& col, float beta, float* C, int64_t ldc);

}  // namespace m2c::tensor
