// The differentiable ops of m2c (STYLE C2, C5). Each op family lives in one file under src/ops/
// with its forward kernel, backward kernel and this Var wrapper side by side. All ops take and
// return autograd::Var; under NoGradGuard (or with no input requiring grad) they only compute.
//
// Conventions: float32, contiguous row-major; axes may be negative; shape mismatches throw
// m2c::Error naming the op and both shapes. Broadcasting follows numpy (align trailing dims,
// size-1 dims stretch); the backward of a broadcast input reduce-sums the gradient to its shape.
// Integer inputs (indices, targets, codes) are tensor::IndexTensor.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "m2c/autograd/var.h"
#include "m2c/tensor/gemm.h"

namespace m2c::ops {

using autograd::Var;
using tensor::IndexTensor;
using tensor::Shape;
using tensor::Tensor;

// ---- element-wise binary, broadcasting (binary.cpp) ----
Var add(const Var& a, const Var& b);
Var sub(const Var& a, const Var& b);
Var mul(const Var& a, const Var& b);
Var div(const Var& a, const Var& b);
// ---- scalar forms and unary (unary.cpp) ----
Var neg(const Var& a);
Var add_scalar(const Var& a, float s);   // a + s
Var mul_scalar(const Var& a, float s);   // a * s
Var rsub_scalar(float s, const Var& a);  // s - a
Var rdiv_scalar(float s, const Var& a);  // s / a
Var exp(const Var& a);
Var log(const Var& a);
Var tanh(const Var& a);
Var sigmoid(const Var& a);
Var relu(const Var& a);
Var gelu(const Var& a);  // exact: 0.5 x (1 + erf(x / sqrt 2)) (PyTorch's default)
Var sqrt(const Var& a);
Var square(const Var& a);
Var abs(const Var& a);

inline Var operator+(const Var& a, const Var& b) { return add(a, b); }
inline Var operator-(const Var& a, const Var& b) { return sub(a, b); }
inline Var operator*(const Var& a, const Var& b) { return mul(a, b); }
inline Var operator/(const Var& a, const Var& b) { return div(a, b); }
inline Var operator-(const Var& a) { return neg(a); }
inline Var operator+(const Var& a, float s) { return add_scalar(a, s); }
inline Var operator+(float s, const Var& a) { return add_scalar(a, s); }
inline Var operator-(const Var& a, float s) { return add_scalar(a, -s); }
inline Var operator-(float s, const Var& a) { return rsub_scalar(s, a); }
inline Var operator*(const Var& a, float s) { return mul_scalar(a, s); }
inline Var operator*(float s, const Var& a) { return mul_scalar(a, s); }
inline Var operator/(const Var& a, float s) { return mul_scalar(a, 1.f / s); }
inline Var operator/(float s, const Var& a) { return rdiv_scalar(s, a); }

// ---- compute precision (precision.cpp) ----
// The precision of the products inside matmul, linear, conv1d, conv_transpose1d and attention
// (QK^T, AV): read on this thread when the op runs forward and kept for its backward, so a graph
// built under bf16 runs its input- and weight-gradient GEMMs in bf16 too (fp32 accumulation).
// Everything else (LayerNorm, softmax, GELU, dropout, losses, reductions, the VQ distances and
// argmin, the optimizer) is fp32 whatever the setting. Default fp32, bit for bit as without it.
tensor::Precision precision();
// "fp32" or "bf16" as a Precision; any other name throws, naming `what` (e.g. "train.precision").
tensor::Precision precision_from_name(const std::string& name, const std::string& what);

// Sets precision() on this thread for its lifetime (nestable). bf16 where the CPU cannot run
// the bf16 kernel runs fp32 (tensor::gemm logs that once).
class PrecisionScope {
 public:
  explicit PrecisionScope(tensor::Precision p);
  ~PrecisionScope();
  PrecisionScope(const PrecisionScope&) = delete;
  PrecisionScope& operator=(const PrecisionScope&) = delete;

 private:
  tensor::Precision prev_;
};

// While one is alive on this thread, bf16 products take the weight operand of linear, conv1d
// and conv_transpose1d (w) from a bf16 copy made on its first use and reused after: one
// conversion per weight per training step (the trainer opens one per step, around forward and
// backward) or per generation. The weights must not change while it is alive. Holds each
// source tensor, so a freed buffer is never mistaken for a cached one. Not nestable.
class Bf16WeightCache {
 public:
  Bf16WeightCache();
  ~Bf16WeightCache();
  Bf16WeightCache(const Bf16WeightCache&) = delete;
  Bf16WeightCache& operator=(const Bf16WeightCache&) = delete;
  int64_t conversions() const { return conversions_; }  // weights converted so far
  int64_t bytes() const { return bytes_; }              // bf16 bytes held

 private:
  friend struct Bf16WeightAccess;
  struct Impl;
  Impl* impl_;
  int64_t conversions_ = 0, bytes_ = 0;
};

// Saved activations in bf16: while precision() is bf16 (and the bf16 kernel runs here), an op
// whose backward uses a saved input only as an operand of its bf16 products keeps a bf16 copy
// of it, rounded as the kernel's packer rounds (tensor::to_bf16_as_packed), instead of the fp32
// tensor: linear's x, matmul's a and b, attention's q, k and v (its softmax weights stay fp32),
// conv1d's and conv_transpose1d's x. The products see the same bf16 values either way, so values
// and gradients are bit-identical with copies or without. A copy is made only where it frees
// memory: for an op result whose buffer nothing else holds yet (its fp32 buffer is then freed
// when the caller drops it); a leaf, or a tensor another closure saved, keeps its fp32 tensor.
// Ops consuming the same value share one copy. relu then keeps a bit per element (y > 0)
// instead of its output, attention recomputes its softmax weights in the backward and
// gelu_linear its GELU output (each the same computation on the same values: the same bits).
// On by default; thread-local, like precision().
bool saved_bf16();
class SavedBf16Scope {  // sets saved_bf16() on this thread for its lifetime (nestable)
 public:
  explicit SavedBf16Scope(bool on);
  ~SavedBf16Scope();
  SavedBf16Scope(const SavedBf16Scope&) = delete;
  SavedBf16Scope& operator=(const SavedBf16Scope&) = delete;

 private:
  bool prev_;
};
// Counts on this thread since it started (for tests and diagnostics): bf16 copies made, their
// bytes, and relu bit masks kept.
struct SavedBf16Stats {
  int64_t copies = 0, bytes = 0, relu_masks = 0;
};
SavedBf16Stats saved_bf16_stats();

// ---- matmul (matmul.cpp) ----
// a (M,K) @ b (K,N) -> (M,N). Batched: a (B...,M,K) @ b (B...,K,N) -> (B...,M,N) with equal
// batch dims, or b 2-D (K,N) shared by every batch row of a (then a is flattened to (B*M,K)).
Var matmul(const Var& a, const Var& b);
// x (..., in) @ W^T + b: W (out, in) in PyTorch's layout, b (out) or undefined -> (..., out).
Var linear(const Var& x, const Var& w, const Var& b);
// linear(gelu(z), w, b), the same bits. Under saved_bf16() it keeps z (which GELU's derivative
// needs anyway) and not gelu(z): the backward recomputes gelu(z) (element-wise, the same bits)
// for the weight gradient, so a transformer MLP keeps one 4 C-wide activation per token, not two.
Var gelu_linear(const Var& z, const Var& w, const Var& b);

// ---- reductions (reduce.cpp) ----
Var sum(const Var& a);   // total, 0-d
Var mean(const Var& a);  // total, 0-d
Var sum(const Var& a, int axis, bool keepdim = false);
Var mean(const Var& a, int axis, bool keepdim = false);
// Max along an axis; the gradient goes to the first maximal element.
Var max(const Var& a, int axis, bool keepdim = false);
Var max(const Var& a);  // total, 0-d
// Indices of the max along the last axis (first on ties), shape without that axis.
IndexTensor argmax_last(const Tensor& a);

// ---- softmax family and losses (softmax.cpp, loss.cpp) ----
Var softmax(const Var& a);      // along the last axis
Var log_softmax(const Var& a);  // along the last axis
// logits (N, C) [or (..., C), flattened], target (N) [or (...)] int64 in [0, C) or ignore_index.
// Mean of -log_softmax(logits)[target] over non-ignored rows (0 if all rows are ignored).
Var cross_entropy(const Var& logits, const IndexTensor& target, int64_t ignore_index = -100);
Var l1_loss(const Var& a, const Var& b);   // mean |a - b|, same shapes
Var mse_loss(const Var& a, const Var& b);  // mean (a - b)^2, same shapes

// ---- normalisation (layer_norm.cpp) ----
// Over the last axis: (x - mean) / sqrt(var + eps) * w + b, biased variance (PyTorch).
// w, b: (C) or undefined (no affine).
Var layer_norm(const Var& x, const Var& w, const Var& b, float eps = 1e-5f);

// ---- gather (embedding.cpp) ----
// weight (V, C), idx (...) in [0, V) -> (..., C); backward scatter-adds into weight rows.
Var embedding(const Var& weight, const IndexTensor& idx);

// ---- shape ops (shape.cpp) ----
Var reshape(const Var& a, const Shape& shape);  // view; one dim may be -1
Var concat(const std::vector<Var>& xs, int axis);
Var slice(const Var& a, int axis, int64_t begin, int64_t end);  // [begin, end), copy
Var permute(const Var& a, const std::vector<int>& perm);        // copy
Var transpose(const Var& a, int d0, int d1);                    // copy
// Constant padding along one axis (zero pad along time by default).
Var pad(const Var& a, int axis, int64_t before, int64_t after, float value = 0.f);

// ---- convolutions (conv.cpp), PyTorch semantics ----
// Activation layout: kNCT is PyTorch's (N, C, T); kCNT is (C, N, T), the whole batch side by
// side along each channel row. Both give the same bits; kCNT saves the per-call gathers and
// scatters around the GEMMs, which matters when T is short (the M2C music windows).
enum class ConvLayout { kNCT, kCNT };
struct Conv1dParams {
  int stride = 1;
  int padding = 0;
  int dilation = 1;
  ConvLayout layout = ConvLayout::kNCT;
};
// x (N, Cin, T), w (Cout, Cin, K), b (Cout) or undefined ->
// (N, Cout, (T + 2 pad - dil (K - 1) - 1) / stride + 1); in kCNT x (Cin, N, T) -> (Cout, N, .).
Var conv1d(const Var& x, const Var& w, const Var& b, Conv1dParams p = {});
struct ConvTranspose1dParams {
  int stride = 1;
  int padding = 0;
  int output_padding = 0;
  int dilation = 1;
  ConvLayout layout = ConvLayout::kNCT;
};
// x (N, Cin, T), w (Cin, Cout, K), b (Cout) or undefined ->
// (N, Cout, (T - 1) stride - 2 pad + dil (K - 1) + output_padding + 1); kCNT as conv1d.
Var conv_transpose1d(const Var& x, const Var& w, const Var& b, ConvTranspose1dParams p = {});

// ---- dropout (dropout.cpp) ----
// Inverted dropout: keep with prob 1-p and scale by 1/(1-p). Element i is dropped iff
// counter_uniform(key, counter0 + i) < p, so masks do not depend on the thread count. training
// false or p == 0 returns a (no-copy) identity. counter0: the flat index of element 0 in the
// whole batch (a data-parallel shard of samples [s0, ...) passes s0 * numel / dim(0)), so a
// sharded batch drops what the unsharded one does.
Var dropout(const Var& a, float p, uint64_t key, bool training = true, uint64_t counter0 = 0);
// Draws key = rng.next_u64() (one draw per call, whether or not training).
Var dropout(const Var& a, float p, Rng& rng, bool training = true, uint64_t counter0 = 0);

// ---- attention (attention.cpp) ----
// Multi-head scaled-dot-product attention. q (B, Tq, C), k, v (B, Tk, C); head h uses channels
// [h D, (h+1) D), D = C / n_head. scores = q k^T / sqrt(D) + mask; w = softmax(scores);
// [dropout(w) if dropout_p > 0]; y = w v -> (B, Tq, C).
// mask: undefined, (Tq, Tk) or (B, Tq, Tk) additive float (0 keeps, -inf drops). A row whose
// entries are all -inf gets zero weights (output 0) instead of NaN.
struct AttentionParams {
  int n_head = 1;
  float dropout_p = 0.f;  // dropout on the attention weights
  uint64_t dropout_key = 0;
  uint64_t dropout_counter0 = 0;  // counter of weight (0, 0, 0, 0); a shard of samples [s0, ...)
                                  // passes s0 H Tq Tk (see dropout)
};
Var attention(const Var& q, const Var& k, const Var& v, const Tensor& mask, AttentionParams p);
// Additive mask from a boolean one: allowed[i * Tk + j] != 0 keeps (0), else -inf. -> (Tq, Tk).
Tensor mask_from_bool(const std::vector<uint8_t>& allowed, int64_t tq, int64_t tk);
// The GPT mask: `streams` x `streams` tiles of a causal t x t mask; token i sees token j iff
// (j mod t) <= (i mod t). -> (streams t, streams t) additive.
Tensor block_causal_mask(int64_t t, int64_t streams = 3);

// ---- vector quantisation (vq.cpp) ----
// z_e (..., D), codebook (K, D). codes = argmin_k ||z||^2 - 2 z.k + ||k||^2 (ties -> lowest k),
// z_q = codebook[codes] with the straight-through gradient z_e + sg(z_q - z_e): dz_e = dz_q.
// No gradient flows to the codebook (use embedding(codebook_var, codes) for a codebook loss).
struct VqResult {
  IndexTensor codes;  // (...)
  Var z_q;            // (..., D)
};
VqResult vector_quantize(const Var& z_e, const Tensor& codebook);
// The nearest-code search alone: z (N, D), codebook (K, D) -> codes (N).
IndexTensor nearest_codes(const Tensor& z, const Tensor& codebook);

namespace detail {
// One row of attention's softmax, in place: row = softmax(row + mrow) (mrow may be null; a row of
// -inf gives zeros), and its backward r = p (r - <r, p>). At bf16 (AVX-512 builds) 16-lane
// vectors with libmvec's expf; otherwise std::exp and sums in index order (fp32's bits).
void softmax_row(float* row, const float* mrow, int64_t n, tensor::Precision prec);
void softmax_row_backward(float* r, const float* p, int64_t n, tensor::Precision prec);
}  // namespace detail

}  // namespace m2c::ops
