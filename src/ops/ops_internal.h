// Helpers shared by the op files (not a public header): broadcasting index maps, axis splits,
// thread-local scratch indexing, and the parallel-loop threshold.
#pragma once

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <memory>
#include <vector>

#include "m2c/autograd/var.h"
#include "m2c/ops/ops.h"
#include "m2c/base/error.h"
#include "m2c/base/parallel.h"
#include "m2c/tensor/gemm.h"
#include "m2c/tensor/tensor.h"

#ifdef M2C_HAVE_OPENMP
#include <omp.h>
#endif

// glibc's vector math library (libmvec, glibc >= 2.35, AVX-512 variants; within 4 ulp of the
// scalar functions) where the build targets AVX-512: GELU's erf and exp, the bf16 softmax's exp.
#if defined(__AVX512F__) && defined(__GLIBC__) && \
    (__GLIBC__ > 2 || (__GLIBC__ == 2 && __GLIBC_MINOR__ >= 35))
#include <immintrin.h>
#define M2C_MVEC 1
extern "C" __m512 _ZGVeN16v_erff(__m512);
extern "C" __m512 _ZGVeN16v_expf(__m512);
#endif

namespace m2c::ops::detail {

using autograd::Var;
using tensor::IndexTensor;
using tensor::Shape;
using tensor::Tensor;

#if M2C_MVEC
// The lanes of a 16-float vector that lie in the first `left` elements (all 16 if left >= 16).
inline __mmask16 lanes(int64_t left) {
  return left >= 16 ? __mmask16(0xFFFF) : __mmask16((1u << left) - 1);
}
#endif

// Element-wise loops run in parallel above this many elements (each iteration writes its own
// output element, so results do not depend on the thread count).
constexpr int64_t kParallelElems = 1 << 15;

// gx (n) += v(i), or gx = 0 + v(i) where gx is fresh (autograd::grad_slot): the bits that adding
// to zeros gives, -0 becoming +0, so results do not depend on which kernel touched gx first.
template <class V>
void add_to_grad(autograd::GradSlot gx, int64_t n, V v) {
  float* out = gx.data;
  if (gx.fresh) {
    M2C_PARALLEL_FOR_IF(n >= kParallelElems)
    for (int64_t i = 0; i < n; ++i) out[i] = 0.f + v(i);
  } else {
    M2C_PARALLEL_FOR_IF(n >= kParallelElems)
    for (int64_t i = 0; i < n; ++i) out[i] += v(i);
  }
}

#if M2C_MVEC
constexpr int64_t kLaneBlock = 4096;  // elements per parallel task of for_each_lane_group

// Calls body(i, mask) for every 16-lane group [i, i + 16) of [0, n) (mask: the lanes < n), in
// fixed blocks of kLaneBlock elements that run in parallel.
template <class Body>
void for_each_lane_group(int64_t n, Body body) {
  const int64_t nb = (n + kLaneBlock - 1) / kLaneBlock;
  M2C_PARALLEL_FOR_IF(n >= kParallelElems)
  for (int64_t b = 0; b < nb; ++b) {
    const int64_t end = std::min(n, (b + 1) * kLaneBlock);
    for (int64_t i = b * kLaneBlock; i < end; i += 16)
      body(i, lanes(end - i));
  }
}

// add_to_grad for the lanes m of [i, i + 16): gx += v, or gx = 0 + v where fresh.
inline void add_to_grad16(autograd::GradSlot gx, int64_t i, __mmask16 m, __m512 v) {
  const __m512 old = gx.fresh ? _mm512_setzero_ps() : _mm512_maskz_loadu_ps(m, gx.data + i);
  _mm512_mask_storeu_ps(gx.data + i, m, _mm512_add_ps(old, v));
}
#endif

inline int thread_index() {
#ifdef M2C_HAVE_OPENMP
  return omp_get_thread_num();
#else
  return 0;
#endif
}

// x's n values as a bf16 copy (tensor::to_bf16_as_packed, two values per float of storage), in
// a pooled tensor; and such a copy as a GEMM operand.
std::shared_ptr<const Tensor> bf16_copy(const float* x, int64_t n);
// Uninitialised pooled storage for n bf16 values (two per float), and its values.
inline Tensor bf16_storage(int64_t n) { return Tensor::empty(Shape{(n + 1) / 2}); }
inline uint16_t* bf16_values(const Tensor& t) { return reinterpret_cast<uint16_t*>(t.data()); }
inline tensor::GemmIn bf16_operand(const Tensor& packed) {
  return tensor::GemmIn(reinterpret_cast<const uint16_t*>(packed.data()));
}

// The weight operand of a product at precision p: w's floats, or (bf16, with an
// ops::Bf16WeightCache alive on this thread and the bf16 kernel available) its bf16 copy, held
// here so a backward that outlives the cache still has it.
struct WeightOperand {
  const float* f32 = nullptr;
  std::shared_ptr<const Tensor> h;  // the bf16 copy
  tensor::GemmIn in() const { return h ? bf16_operand(*h) : tensor::GemmIn(f32); }
};
WeightOperand weight_operand(const Tensor& w, tensor::Precision p);

// Whether ops at precision p keep bf16 copies of their saved GEMM operands (ops::saved_bf16()).
bool saved_bf16_active(tensor::Precision p);

// An input a backward keeps for its bf16 products only (see ops::saved_bf16()): the fp32 tensor,
// or its bf16 copy (two values per float of storage, same layout), shared by the ops that
// consume the same value.
struct SavedOperand {
  Tensor f32;                      // undefined when h is set
  std::shared_ptr<const Tensor> h;
  tensor::GemmIn in() const {
    return h ? bf16_operand(*h) : tensor::GemmIn(f32.data());
  }
};
// x's saved form for an op running at precision p.
SavedOperand save_operand(const Var& x, tensor::Precision p);
// This thread's ops::saved_bf16_stats(), to count in.
ops::SavedBf16Stats& saved_bf16_counts();

// GELU's kernels (unary.cpp), shared with gelu_linear: y (n) = gelu(x) and, where d is non-null,
// d (n) = gelu'(x); gx (n) += g gelu'(x) (as add_to_grad where fresh).
void gelu_forward(const float* x, float* y, int64_t n, float* d = nullptr);
// The same y rounded to bf16 as the GEMM packer rounds it (tensor::to_bf16_as_packed), each block
// while in cache: for a y that only feeds bf16 products.
void gelu_forward_bf16(const float* x, uint16_t* y16, int64_t n, float* d = nullptr);
void gelu_backward(const float* g, const float* x, int64_t n, autograd::GradSlot gx);
// dst (n) += g (n) d (n) (dst = 0 + g d when fresh).
void scale_into(const float* g, const float* d, int64_t n, autograd::GradSlot dst);

// Element i of a GEMM operand's storage as fp32 (bf16 widens exactly).
inline float widen(float v) { return v; }
inline float widen(uint16_t h) {
  const uint32_t u = static_cast<uint32_t>(h) << 16;
  float v;
  std::memcpy(&v, &u, sizeof v);
  return v;
}
// Calls f with x's typed pointer (const float* or const uint16_t*).
template <class F>
void with_operand(tensor::GemmIn x, F&& f) {
  if (x.bf16)
    f(x.bf16);
  else
    f(x.f32);
}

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
