// matmul (2-D, batched, batched x shared 2-D) and linear (x W^T + b, PyTorch's W layout), all
// through tensor::gemm. Batches of small products run in parallel over the batch with one serial
// GEMM each; large products use the blocked parallel gemm. The choice depends on shapes only.
#include <algorithm>
#include <utility>

#include "m2c/ops/ops.h"
#include "m2c/tensor/gemm.h"
#include "ops_internal.h"

namespace m2c::ops {

namespace {

using namespace detail;
using tensor::gemm;
using tensor::gemm_serial;

constexpr double kSmallGemmFlops = 4.0e6;

// out (R, out_f) = x (R, in_f) @ W^T [+ b] (linear's and gelu_linear's forward).
void linear_forward(tensor::GemmIn x, const WeightOperand& w, const float* b, int64_t R, int64_t in_f,
                    int64_t out_f, float* out, tensor::Precision prec) {
  if (b)
    tensor::gemm_bias(false, true, R, out_f, in_f, 1.f, x, in_f, w.in(), in_f, b, out, out_f, prec);
  else
    gemm(false, true, R, out_f, in_f, 1.f, x, in_f, w.in(), in_f, 0.f, out, out_f, prec);
}

// The backward of out (R, out_f) = x W^T + b for its gradient g: gx (R, in_f) += g W (= when
// gx.fresh), gw (out_f, in_f) += g^T x, gb (out_f) += column sums of g, each only where non-null.
void linear_backward(const float* g, tensor::GemmIn x, const WeightOperand& w, int64_t R,
                     int64_t in_f, int64_t out_f, autograd::GradSlot gx, float* gw, float* gb,
                     tensor::Precision prec) {
  if (gx.data)
    gemm(false, false, R, in_f, out_f, 1.f, g, out_f, w.in(), in_f, gx.fresh ? 0.f : 1.f, gx.data,
         in_f, prec);
  if (gw) gemm(true, false, out_f, in_f, R, 1.f, g, out_f, x, in_f, 1.f, gw, in_f, prec);
  if (gb) {
    // Each column's sum in rows order, starting from gb: in registers (acc cannot alias g).
    constexpr int64_t kCols = 64;
    const int64_t nblk = (out_f + kCols - 1) / kCols;
    M2C_PARALLEL_FOR_IF(R * out_f >= kParallelElems)
    for (int64_t blk = 0; blk < nblk; ++blk) {
      const int64_t j0 = blk * kCols, w = std::min(out_f - j0, kCols);
      float acc[kCols];
      for (int64_t j = 0; j < w; ++j) acc[j] = gb[j0 + j];
      for (int64_t r = 0; r < R; ++r)
        for (int64_t j = 0; j < w; ++j) acc[j] += g[r * out_f + j0 + j];
      for (int64_t j = 0; j < w; ++j) gb[j0 + j] = acc[j];
    }
  }
}

// Checks linear's operands; returns in_f and out_f.
std::pair<int64_t, int64_t> check_linear(const char* op, const Var& x, const Var& w, const Var& b) {
  M2C_CHECK(x.defined() && w.defined(), op, ": undefined input");
  const Shape& sx = x.shape();
  M2C_CHECK(w.ndim() == 2, op, ": weight must be (out, in), got ", w.shape().str());
  M2C_CHECK(sx.size() >= 1 && sx[sx.size() - 1] == w.dim(1), op, ": input ", sx.str(),
            " does not match weight (out, in) ", w.shape().str());
  if (b.defined())
    M2C_CHECK(b.ndim() == 1 && b.dim(0) == w.dim(0), op, ": bias ", b.shape().str(),
              " does not match weight ", w.shape().str());
  return {w.dim(1), w.dim(0)};
}

// C[b] (M,N) = op(A[b]) op(B[b]) + beta C[b] for b < nb; stride_* = 0 shares a matrix.
void batched_gemm(int64_t nb, bool ta, bool tb, int64_t M, int64_t N, int64_t K, tensor::GemmIn A,
                  int64_t stride_a, tensor::GemmIn B, int64_t stride_b, float beta, float* C,
                  int64_t stride_c, tensor::Precision prec) {
  const int64_t lda = ta ? M : K, ldb = tb ? K : N;
  if (2.0 * M * N * K < kSmallGemmFlops && nb > 1) {
    M2C_PARALLEL_FOR_IF(2.0 * M * N * K * nb >= kSmallGemmFlops)
    for (int64_t b = 0; b < nb; ++b)
      gemm_serial(ta, tb, M, N, K, 1.f, A.at(b * stride_a), lda, B.at(b * stride_b), ldb, beta,
                  C + b * stride_c, N, prec);
  } else {
    for (int64_t b = 0; b < nb; ++b)
      gemm(ta, tb, M, N, K, 1.f, A.at(b * stride_a), lda, B.at(b * stride_b), ldb, beta,
           C + b * stride_c, N, prec);
  }
}

}  // namespace

Var matmul(const Var& a, const Var& b) {
  M2C_CHECK(a.defined() && b.defined(), "matmul: undefined input");
  const Shape& sa = a.shape();
  const Shape& sb = b.shape();
  M2C_CHECK(sa.size() >= 2 && sb.size() >= 2, "matmul: needs >= 2-D inputs, got ", sa.str(),
            " and ", sb.str());
  const int64_t M = sa[sa.size() - 2], K = sa[sa.size() - 1];
  const int64_t K2 = sb[sb.size() - 2], N = sb[sb.size() - 1];
  M2C_CHECK(K == K2, "matmul: inner dimensions differ: ", sa.str(), " @ ", sb.str());
  Shape out_shape;
  int64_t nb = 1;
  bool shared_b = sb.size() == 2;
  if (!shared_b) {
    M2C_CHECK(sa.size() == sb.size(), "matmul: batch dims differ: ", sa.str(), " @ ", sb.str());
    for (int i = 0; i + 2 < sa.size(); ++i)
      M2C_CHECK(sa[i] == sb[i], "matmul: batch dims differ: ", sa.str(), " @ ", sb.str());
  }
  for (int i = 0; i + 2 < sa.size(); ++i) {
    out_shape.push_back(sa[i]);
    nb *= sa[i];
  }
  out_shape.push_back(M);
  out_shape.push_back(N);
  Tensor out = Tensor::empty(out_shape);
  const tensor::Precision prec = precision();
  // a and b feed only products (bf16 ones under bf16): saved as bf16 copies where that frees
  // memory, which the forward reads too (the same bf16 values either way).
  const SavedOperand oa = save_operand(a, prec), ob = save_operand(b, prec);
  if (shared_b) {
    gemm(false, false, nb * M, N, K, 1.f, oa.in(), K, ob.in(), N, 0.f, out.data(), N, prec);
  } else {
    batched_gemm(nb, false, false, M, N, K, oa.in(), M * K, ob.in(), K * N, 0.f, out.data(), M * N,
                 prec);
  }
  return autograd::make_result(
      out, "matmul", {a, b},
      [oa, ob, nb, M, N, K, shared_b, prec](const Tensor& g, std::span<const Var> in) {
        // dA (M,K) += g (M,N) @ B^T;  dB (K,N) += A^T @ g.
        if (in[0].requires_grad()) {
          const autograd::GradSlot ga = autograd::grad_slot(in[0]);
          const float beta = ga.fresh ? 0.f : 1.f;
          if (shared_b) {
            gemm(false, true, nb * M, K, N, 1.f, g.data(), N, ob.in(), N, beta, ga.data, K, prec);
          } else {
            batched_gemm(nb, false, true, M, K, N, g.data(), M * N, ob.in(), K * N, beta, ga.data,
                         M * K, prec);
          }
        }
        if (in[1].requires_grad()) {
          const autograd::GradSlot gb = autograd::grad_slot(in[1]);
          const float beta = gb.fresh ? 0.f : 1.f;
          if (shared_b) {
            gemm(true, false, K, N, nb * M, 1.f, oa.in(), K, g.data(), N, beta, gb.data, N, prec);
          } else {
            batched_gemm(nb, true, false, K, N, M, oa.in(), M * K, g.data(), M * N, beta, gb.data,
                         K * N, prec);
          }
        }
      });
}

Var linear(const Var& x, const Var& w, const Var& b) {
  const auto [in_f, out_f] = check_linear("linear", x, w, b);
  const bool has_b = b.defined();
  const int64_t R = in_f ? x.numel() / in_f : 0;
  Shape out_shape = x.shape();
  out_shape[out_shape.size() - 1] = out_f;
  Tensor out = Tensor::empty(out_shape);
  const Tensor tw = w.data();
  const tensor::Precision prec = precision();
  const WeightOperand wop = weight_operand(tw, prec);
  // x feeds only products (the weight gradient's in the backward): see matmul.
  const SavedOperand ox = save_operand(x, prec);
  linear_forward(ox.in(), wop, has_b ? b.data().data() : nullptr, R, in_f, out_f, out.data(), prec);
  std::vector<Var> inputs{x, w};
  if (has_b) inputs.push_back(b);
  return autograd::make_result(
      out, "linear", std::move(inputs),
      [ox, tw, wop, R, in_f, out_f, has_b, prec](const Tensor& g, std::span<const Var> in) {
        linear_backward(g.data(), ox.in(), wop, R, in_f, out_f,
                        in[0].requires_grad() ? autograd::grad_slot(in[0]) : autograd::GradSlot{},
                        in[1].requires_grad() ? gptr(in[1]) : nullptr,
                        has_b && in[2].requires_grad() ? gptr(in[2]) : nullptr, prec);
      });
}

Var gelu_linear(const Var& z, const Var& w, const Var& b) {
  const tensor::Precision prec = precision();
  if (!saved_bf16_active(prec) || !autograd::grad_enabled()) return linear(gelu(z), w, b);
  const auto [in_f, out_f] = check_linear("gelu_linear", z, w, b);
  const bool has_b = b.defined();
  const int64_t R = in_f ? z.numel() / in_f : 0, n = z.numel();
  Shape out_shape = z.shape();
  out_shape[out_shape.size() - 1] = out_f;
  Tensor out = Tensor::empty(out_shape);
  const Tensor tz = z.data(), tw = w.data();
  const WeightOperand wop = weight_operand(tw, prec);
  {
    // y = gelu(z) lives only for the product, as bf16 rounded the way the packer would round it.
    const Tensor y = bf16_storage(n);
    uint16_t* y16 = bf16_values(y);
    gelu_forward_bf16(tz.data(), y16, n);
    linear_forward(tensor::GemmIn(y16), wop, has_b ? b.data().data() : nullptr, R, in_f, out_f,
                   out.data(), prec);
  }
  std::vector<Var> inputs{z, w};
  if (has_b) inputs.push_back(b);
  return autograd::make_result(
      out, "gelu_linear", std::move(inputs),
      [tz, tw, wop, R, in_f, out_f, n, has_b, prec](const Tensor& g, std::span<const Var> in) {
        // gelu(z) again (the same bits) and, where z needs its gradient, gelu'(z) in the same
        // pass (one erf per element instead of two).
        const bool need_dz = in[0].requires_grad();
        const Tensor y = bf16_storage(n);
        uint16_t* y16 = bf16_values(y);
        Tensor d = need_dz ? Tensor::empty(tz.shape()) : Tensor();
        Tensor dy = need_dz ? Tensor::empty(tz.shape()) : Tensor();
        gelu_forward_bf16(tz.data(), y16, n, need_dz ? d.data() : nullptr);
        linear_backward(g.data(), tensor::GemmIn(y16), wop, R, in_f, out_f,
                        need_dz ? autograd::GradSlot{dy.data(), true} : autograd::GradSlot{},
                        in[1].requires_grad() ? gptr(in[1]) : nullptr,
                        has_b && in[2].requires_grad() ? gptr(in[2]) : nullptr, prec);
        if (need_dz) scale_into(dy.data(), d.data(), n, autograd::grad_slot(in[0]));
      });
}

}  // namespace m2c::ops
