// Vector quantisation: nearest code by squared distance, evaluated as Bailando does,
// d = ||z||^2 - 2 z.k + ||k||^2 (the dot products by one GEMM), argmin with ties to the lowest
// index; z_q = codebook[codes] with the straight-through gradient (dz_e = dz_q).
#include <limits>

#include "m2c/ops/ops.h"
#include "m2c/tensor/gemm.h"
#include "ops_internal.h"

namespace m2c::ops {

using namespace detail;

// codes (N) = argmin_k d(z (N, D), cb (K, D)).
static void nearest_codes_kernel(const float* z, const float* cb, int64_t N, int64_t K, int64_t D,
                                 int64_t* codes) {
  std::vector<float> kk(K);
  for (int64_t j = 0; j < K; ++j) {
    float s = 0.f;
    for (int64_t d = 0; d < D; ++d) s += cb[j * D + d] * cb[j * D + d];
    kk[j] = s;
  }
  // Rows in blocks so the (rows, K) dot-product buffer stays small.
  constexpr int64_t kRows = 256;
  Tensor dots = Tensor::empty(Shape{std::min(N, kRows), K});
  for (int64_t r0 = 0; r0 < N; r0 += kRows) {
    const int64_t nr = std::min(kRows, N - r0);
    tensor::gemm(false, true, nr, K, D, 1.f, z + r0 * D, D, cb, D, 0.f, dots.data(), K);
    M2C_PARALLEL_FOR_IF(nr * K >= kParallelElems)
    for (int64_t i = 0; i < nr; ++i) {
      const float* zr = z + (r0 + i) * D;
      float zz = 0.f;
      for (int64_t d = 0; d < D; ++d) zz += zr[d] * zr[d];
      const float* dr = dots.data() + i * K;
      float best = std::numeric_limits<float>::infinity();
      int64_t bj = 0;
      for (int64_t j = 0; j < K; ++j) {
        const float dist = zz - 2.f * dr[j] + kk[j];
        if (dist < best) {
          best = dist;
          bj = j;
        }
      }
      codes[r0 + i] = bj;
    }
  }
}

IndexTensor nearest_codes(const Tensor& z, const Tensor& codebook) {
  M2C_CHECK(z.defined() && codebook.defined(), "nearest_codes: undefined input");
  M2C_CHECK(codebook.ndim() == 2 && codebook.dim(0) > 0,
            "nearest_codes: codebook must be (K, D),"
            " got ",
            codebook.shape().str());
  M2C_CHECK(z.ndim() >= 1 && last_dim(z.shape()) == codebook.dim(1), "nearest_codes: z ",
            z.shape().str(), " does not match codebook ", codebook.shape().str());
  const int64_t D = codebook.dim(1), N = D ? z.numel() / D : 0;
  Shape s;
  for (int i = 0; i + 1 < z.ndim(); ++i) s.push_back(z.shape()[i]);
  IndexTensor codes(s);
  nearest_codes_kernel(z.data(), codebook.data(), N, codebook.dim(0), D, codes.data());
  return codes;
}

VqResult vector_quantize(const Var& z_e, const Tensor& codebook) {
  M2C_CHECK(z_e.defined(), "vector_quantize: undefined input");
  VqResult r;
  r.codes = nearest_codes(z_e.data(), codebook);
  const int64_t D = codebook.dim(1), N = r.codes.numel();
  Tensor zq = Tensor::empty(z_e.shape());
  const float* cb = codebook.data();
  const int64_t* c = r.codes.data();
  float* o = zq.data();
  M2C_PARALLEL_FOR_IF(N * D >= kParallelElems)
  for (int64_t i = 0; i < N; ++i)
    for (int64_t d = 0; d < D; ++d) o[i * D + d] = cb[c[i] * D + d];
  // Straight-through: z_q = z_e + sg(z_q - z_e), so dz_e += dz_q.
  r.z_q = autograd::make_result(zq, "vector_quantize", {z_e},
                                [](const Tensor& g, std::span<const Var> in) {
                                  float* gx = gptr(in[0]);
                                  const float* gp = g.data();
                                  const int64_t n = g.numel();
                                  M2C_PARALLEL_FOR_IF(n >= kParallelElems)
                                  for (int64_t i = 0; i < n; ++i) gx[i] += gp[i];
                                });
  return r;
}

}  // namespace m2c::ops
