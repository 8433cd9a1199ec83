// Helpers shared by the op files (not a public header): broadcasting index maps, axis splits,
// thread-local scratch indexing, and the parallel-loop threshold.
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "m2c/autograd/var.h"
#include "m2c/base/error.h"
#include "m2c/base/parallel.h"
#include "m2c/tensor/gemm.h"
#include "m2c/tensor/tensor.h"

#ifdef M2C_HAVE_OPENMP
#include <omp.h>
#endif

namespace m2c::ops::detail {

using autograd::Var;
using tensor::IndexTensor;
using tensor::Shape;
using tensor::Tensor;

// Element-wise loops run in parallel above this many elements (each iteration writes its own
// output element, so results do not depend on the thread count).
constexpr int64_t kParallelElems = 1 << 15;

inline int thread_index() {
#ifdef M2C_HAVE_OPENMP
  return omp_get_thread_num();
#else
  return 0;
#endif
}

// The weight operand of a product at precision p: w's floats, or (bf16, with an
// ops::Bf16WeightCache alive on this thread and the bf16 kernel available) its bf16 copy, held
// here so a backward that outlives the cache still has it.
struct WeightOperand {
  const float* f32 = nullptr;
  std::shared_ptr<const std::vector<uint16_t>> h;
  tensor::GemmIn in() const { return h ? tensor::GemmIn(h->data()) : tensor::GemmIn(f32); }
};
WeightOperand weight_operand(const Tensor& w, tensor::Precision p);

// Grad pointer of v, zero-filled on first touch.
inline float* gptr(const Var& v) { return autograd::grad_ref(v).data(); }

// (outer, n, inner) split of a shape around `axis`.
struct AxisSplit {
  int64_t outer = 1, n = 1, inner = 1;
};
inline AxisSplit split_axis(const Shape& s, int axis) {
  AxisSplit r;
  for (int i = 0; i < axis; ++i) r.outer *= s[i];
  r.n = s[axis];
  for (int i = axis + 1; i < s.size(); ++i) r.inner *= s[i];
  return r;
}

// Rows of the last axis: (numel / C, C).
inline int64_t last_dim(const Shape& s) { return s.size() ? s[s.size() - 1] : 1; }

// Numpy broadcasting of two shapes; throws "<op>: shapes A and B do not broadcast".
Shape broadcast_shapes(const Shape& a, const Shape& b, const char* op);

// A broadcast index map from the output shape to one input: the output is walked as `rows` rows
// of `inner` contiguous elements; row r of the output reads the input at row_off[r] with
// element stride `stride` (0 if the input is broadcast along those inner dims, else 1).
struct BcastMap {
  int64_t rows = 1, inner = 1, stride = 1;
  std::vector<int64_t> row_off;
};
// The inner length is chosen from both inputs (shared by a's and b's maps).
void make_bcast_maps(const Shape& out, const Shape& a, const Shape& b, BcastMap* ma, BcastMap* mb);
// dst (input shape) += sum over the broadcast dims of g (output shape).
void sum_to_input(const float* g, const BcastMap& m, float* dst);

}  // namespace m2c::ops::detail
