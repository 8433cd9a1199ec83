// The im2col matrix of a tensor::Im2colOperand written out: the reference that the GEMM's
// implicit operand is compared with (gemm_kernel_test, gemm_bf16_test).
#pragma once

#include <cstdint>
#include <vector>

#include "m2c/tensor/gemm.h"

namespace m2c::tensor {

// col (C K, L): col[c K + k, l] = x[c ldx + l + k d - p] when 0 <= l % T + k d - p < T, else 0.
inline std::vector<float> materialise_im2col(const Im2colOperand& im, int64_t C, int64_t L) {
  const int64_t rows = C * im.K;
  std::vector<float> col(static_cast<size_t>(rows * L));
  for (int64_t r = 0; r < rows; ++r)
    for (int64_t l = 0; l < L; ++l) {
      const int64_t shift = r % im.K * im.d - im.p, t = l % im.T + shift;
      col[r * L + l] = t >= 0 && t < im.T ? im.x[r / im.K * im.ldx + l + shift] : 0.f;
    }
  return col;
}

}  // namespace m2c::tensor
