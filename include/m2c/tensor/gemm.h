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

// The arithmetic of a product. fp32: the kernel described above. bf16: every input element is
// rounded to bfloat16 (round to nearest even) while it is packed and the products are summed in
// fp32 (AVX512_BF16 `vdpbf16ps`, k taken in pairs); the summation order again depends on K only,
// so bf16 results are bit-identical for any thread count too. Like the instructions, bf16
// treats inputs below 2^-126 in magnitude as zero and flushes denormal sums to zero. Where the
// CPU lacks AVX512_BF16 (checked once with CPUID, leaf 7.1 EAX bit 5), without AVX-512 at
// compile time, or with the environment variable M2C_DISABLE_BF16 set (not "0"), a bf16 request
// runs the fp32 kernel (bf16-stored operands widened) and one warning line is logged.
enum class Precision : uint8_t { fp32, bf16 };

// Whether Precision::bf16 runs the bf16 kernel here (false: it falls back to fp32).
bool bf16_gemm_available();

// Round to nearest even fp32 -> bf16 (NaN stays NaN, quieted; overflow gives inf; denormals
// round like any other value) and the exact widening back.
uint16_t to_bf16(float x);
float from_bf16(uint16_t h);
void to_bf16(const float* x, uint16_t* out, int64_t n);
void from_bf16(const uint16_t* h, float* out, int64_t n);
// fp32 -> bf16 exactly as the bf16 kernel rounds an fp32 operand while packing it: to_bf16,
// except that denormal inputs (below 2^-126 in magnitude) become a zero of their sign, as
// vcvtne2ps2bf16 flushes them. So a bf16 copy made with it, as a bf16-stored operand, gives the
// same bits as the fp32 values it came from (to_bf16 would not: it rounds 0x007fffff up to
// 2^-126, which the packer makes 0). Runs that instruction where bf16_gemm_available().
void to_bf16_as_packed(const float* x, uint16_t* out, int64_t n);

// The packed kernel's longest inner chunk, in k, for a product of precision prec on this
// machine: an element's sum is a chain of fp32 partial sums of <= this many products each, one
// per chunk (for error bounds). 0 for the Eigen build (no fixed chunks).
int64_t gemm_inner_chunk(Precision prec);

// A GEMM input: fp32 values, or values already stored as bf16 (a weight converted once per
// step). bf16 storage is exact in fp32, so such an operand gives the same bits as its widened
// fp32 copy would at either precision.
struct GemmIn {
  const float* f32 = nullptr;
  const uint16_t* bf16 = nullptr;
  GemmIn(const float* p) : f32(p) {}      // NOLINT: implicit, so float call sites read as before
  GemmIn(const uint16_t* p) : bf16(p) {}  // NOLINT
  GemmIn at(int64_t offset) const { return bf16 ? GemmIn(bf16 + offset) : GemmIn(f32 + offset); }
};

// requires: M, N, K >= 0; lda >= (trans_a ? M : K); ldb >= (trans_b ? K : N); ldc >= N.
// beta == 0 overwrites C (NaNs in C are not propagated); otherwise C is scaled by beta first.
void gemm(bool trans_a, bool trans_b, int64_t M, int64_t N, int64_t K, float alpha, GemmIn A,
          int64_t lda, GemmIn B, int64_t ldb, float beta, float* C, int64_t ldc,
          Precision prec = Precision::fp32);

// C (M, N) = alpha op(A) op(B) + bias, bias (N) added to every row: the same bits as C's rows
// filled with bias and gemm(..., beta 1, ...), without that pass over C (the packed kernel adds
// bias as it stores the first inner chunk).
void gemm_bias(bool trans_a, bool trans_b, int64_t M, int64_t N, int64_t K, float alpha, GemmIn A,
               int64_t lda, GemmIn B, int64_t ldb, const float* bias, float* C, int64_t ldc,
               Precision prec = Precision::fp32);

// The same product on the calling thread only (for use inside parallel loops over heads/batch).
void gemm_serial(bool trans_a, bool trans_b, int64_t M, int64_t N, int64_t K, float alpha, GemmIn A,
                 int64_t lda, GemmIn B, int64_t ldb, float beta, float* C, int64_t ldc,
                 Precision prec = Precision::fp32);

// The im2col matrix of a stride-1, length-preserving conv1d over activations in (C, N, T)
// layout, as a GEMM operand that is never stored: col (C K, L), L = whole samples of T frames
// side by side, col[c K + k, l] = x[c ldx + l + k d - p] if 0 <= l % T + k d - p < T, else 0.
struct Im2colOperand {
  const float* x;
  int64_t ldx;  // row stride of x (>= L)
  int64_t T;    // frames per sample
  int64_t K;    // taps
  int d, p;     // dilation, padding
  const uint16_t* x16 = nullptr;  // x stored as bf16 instead (then x is null)
};

// C (M, N) = alpha A op(col) + beta C, A (M, Kd) row-major. trans_b false: op(col) = col, Kd =
// C K, N = L (a conv's forward); true: op(col) = col^T, Kd = L, N = C K (its weight gradient).
// Same bits as gemm() on the materialised col; the AVX-512 kernel packs col straight from x.
void gemm_im2col(bool trans_b, int64_t M, int64_t N, int64_t Kd, float alpha, GemmIn A, int64_t lda,
                 const Im2colOperand& col, float beta, float* C, int64_t ldc,
                 Precision prec = Precision::fp32);

}  // namespace m2c::tensor
