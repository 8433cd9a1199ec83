// Embedding: a row gather from a (V, C) table; backward scatter-adds the output gradient into the
// rows it came from. The scatter walks rows in order inside column blocks (disjoint outputs), so
// repeated indices accumulate in a fixed order for any thread count.
#include "m2c/ops/ops.h"
#include "ops_internal.h"

namespace m2c::ops {

using namespace detail;

// out (R, C) = w[idx[r]] for r < R.
static void embedding_forward(const float* w, const int64_t* idx, int64_t R, int64_t C,
                              float* out) {
  M2C_PARALLEL_FOR_IF(R * C >= kParallelElems)
  for (int64_t r = 0; r < R; ++r) {
    const float* src = w + idx[r] * C;
    float* dst = out + r * C;
    for (int64_t j = 0; j < C; ++j) dst[j] = src[j];
  }
}

// gw (V, C) [idx[r]] += g (R, C) [r].
static void embedding_backward(const float* g, const int64_t* idx, int64_t R, int64_t C,
                               float* gw) {
  constexpr int64_t kCols = 64;
  const int64_t nblk = (C + kCols - 1) / kCols;
  M2C_PARALLEL_FOR_IF(R * C >= kParallelElems)
  for (int64_t blk = 0; blk < nblk; ++blk) {
    const int64_t j0 = blk * kCols, j1 = std::min(C, j0 + kCols);
    for (int64_t r = 0; r < R; ++r) {
      float* dst = gw + idx[r] * C;
      const float* src = g + r * C;
      for (int64_t j = j0; j < j1; ++j) dst[j] += src[j];
    }
  }
}

Var embedding(const Var& weight, const IndexTensor& idx) {
  M2C_CHECK(weight.defined() && idx.defined(), "embedding: undefined input");
  M2C_CHECK(weight.ndim() == 2, "embedding: weight must be (V, C), got ", weight.shape().str());
  const int64_t V = weight.dim(0), C = weight.dim(1), R = idx.numel();
  const int64_t* ip = idx.data();
  for (int64_t r = 0; r < R; ++r)
    M2C_CHECK(ip[r] >= 0 && ip[r] < V, "embedding: index ", ip[r], " at ", r,
              " out of range for weight ", weight.shape().str());
  Shape out_shape = idx.shape();
  out_shape.push_back(C);
  Tensor out = Tensor::empty(out_shape);
  embedding_forward(weight.data().data(), ip, R, C, out.data());
  IndexTensor saved = idx;
  return autograd::make_result(out, "embedding", {weight},
                               [saved, R, C](const Tensor& g, std::span<const Var> in) {
                                 embedding_backward(g.data(), saved.data(), R, C, gptr(in[0]));
                               });
}

}  // namespace m2c::ops
