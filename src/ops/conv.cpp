// conv1d and conv_transpose1d (PyTorch semantics) through im2col + GEMM, on activations in NCT
// (N, C, T) or CNT (C, N, T) layout (ConvLayout).
//   conv1d:            out[n] (Cout, To) = W (Cout, Cin K) @ col(x[n]) (Cin K, To) + b
//   conv_transpose1d:  out[n] (Cout, To) = col2im(W^T (Cout K, Cin) @ x[n] (Cin, T)) + b
// where col(src)[(c, k), t] = src[c, t s - p + k d] (0 outside). Forward and input-gradient GEMMs
// put a group of samples side by side along the GEMM's columns (one GEMM per group, so short
// sequences still make large GEMMs); weight gradients stack G samples along the GEMM's inner
// dimension and sum groups in order. Group sizes come from the shape only, and every GEMM runs
// over a thread-independent block grid, so results do not depend on the thread count.
// In CNT layout a group of samples already lies side by side along each channel row, so the
// GEMMs read and write the activations in place (no gather / scatter), and a 1-tap, stride-1,
// unpadded conv needs no im2col or col2im either. Both layouts give the same bits.
// Under ops::saved_bf16() the backward keeps x as a bf16 copy (it feeds only products), so the
// activation-side operands here are tensor::GemmIn, fp32 or bf16-stored; a gather or an im2col
// of a bf16 one widens it exactly into fp32 buffers.
#include <algorithm>
#include <cstring>

#include "m2c/ops/ops.h"
#include "m2c/tensor/gemm.h"
#include "ops_internal.h"

namespace m2c::ops {

namespace {

using namespace detail;
using tensor::gemm;

struct Geom {
  int64_t N, Cin, Cout, K, T, To;  // T: input length, To: output length
  int s, p, d;
  bool cnt;  // activations are (C, N, T), not (N, C, T)
  // im2col and col2im are the identity: the GEMMs use the activations themselves (CNT only).
  bool direct() const { return cnt && K == 1 && s == 1 && p == 0; }
  // im2col of a length-Tsrc input to Tcol columns can be packed by the GEMM straight from the
  // activations (tensor::gemm_im2col): CNT, stride 1, length kept.
  bool implicit(int64_t Tsrc, int64_t Tcol) const { return cnt && !direct() && s == 1 && Tsrc == Tcol; }
};

// Strides (in floats) of sample n and of channel c in an activation of C channels and length T.
struct Lay {
  int64_t sample, row;
};
Lay lay(const Geom& g, int64_t C, int64_t T) { return g.cnt ? Lay{T, g.N * T} : Lay{C * T, T}; }

// col (C K, gn Tcol) with row stride ldcol, for samples j < gn of src (sample j at src +
// j ls.sample, channel rows ls.row apart): col[(c K + k), j Tcol + t] = src_j[c, t s - p + k d]
// (0 outside). T: float or bf16 (uint16_t) storage.
template <class T>
void im2col(const T* src, Lay ls, int64_t C, int64_t Tsrc, const Geom& g, int64_t gn, int64_t Tcol,
            float* col, int64_t ldcol) {
  const int64_t K = g.K;
  const int s = g.s;
  M2C_PARALLEL_FOR_IF(C * K * gn * Tcol >= kParallelElems)
  for (int64_t c = 0; c < C; ++c)
    for (int64_t k = 0; k < K; ++k) {
      const int64_t base = k * g.d - g.p;
      for (int64_t j = 0; j < gn; ++j) {
        const T* sr = src + j * ls.sample + c * ls.row;
        float* cr = col + (c * K + k) * ldcol + j * Tcol;
        if (s == 1) {
          // Valid t: 0 <= t + base < Tsrc.
          const int64_t t0 = std::clamp<int64_t>(-base, 0, Tcol);
          const int64_t t1 = std::clamp<int64_t>(Tsrc - base, t0, Tcol);
          for (int64_t t = 0; t < t0; ++t) cr[t] = 0.f;
          for (int64_t t = t0; t < t1; ++t) cr[t] = widen(sr[t + base]);  // short rows: no memcpy
          for (int64_t t = t1; t < Tcol; ++t) cr[t] = 0.f;
        } else {
          for (int64_t t = 0; t < Tcol; ++t) {
            const int64_t i = t * s + base;
            cr[t] = i >= 0 && i < Tsrc ? widen(sr[i]) : 0.f;
          }
        }
      }
    }
}

// For samples j < gn of dst (laid out as ld): dst_j (C, Tdst) [c, t s - p + k d] (= 0 first
// unless accumulate) += col (C K, gn Tcol) [(c K + k), j Tcol + t], taps in order k = 0, 1, ...
void col2im_add(const float* col, int64_t ldcol, int64_t C, int64_t Tdst, const Geom& g, int64_t gn,
                int64_t Tcol, bool accumulate, float* dst, Lay ld) {
  const int64_t K = g.K;
  const int s = g.s;
  M2C_PARALLEL_FOR_IF(C * K * gn * Tcol >= kParallelElems)
  for (int64_t c = 0; c < C; ++c) {
    if (!accumulate)
      for (int64_t j = 0; j < gn; ++j) std::memset(dst + j * ld.sample + c * ld.row, 0, sizeof(float) * Tdst);
    for (int64_t k = 0; k < K; ++k) {
      const int64_t base = k * g.d - g.p;
      for (int64_t j = 0; j < gn; ++j) {
        float* dr = dst + j * ld.sample + c * ld.row;
        const float* cr = col + (c * K + k) * ldcol + j * Tcol;
        if (s == 1) {  // valid t: 0 <= t + base < Tdst, one contiguous (vectorised) run
          const int64_t t0 = std::clamp<int64_t>(-base, 0, Tcol);
          const int64_t t1 = std::clamp<int64_t>(Tdst - base, t0, Tcol);
          for (int64_t t = t0; t < t1; ++t) dr[t + base] += cr[t];
          continue;
        }
        for (int64_t t = 0; t < Tcol; ++t) {
          const int64_t i = t * s + base;
          if (i >= 0 && i < Tdst) dr[i] += cr[t];
        }
      }
    }
  }
}

// out (C channels of length T, laid out as lo) += b (C) broadcast.
void add_bias(const float* b, const Geom& g, int64_t C, int64_t T, Lay lo, float* out) {
  M2C_PARALLEL_FOR_IF(g.N * C * T >= kParallelElems)
  for (int64_t c = 0; c < C; ++c) {
    const float v = b[c];
    for (int64_t n = 0; n < g.N; ++n) {
      float* o = out + n * lo.sample + c * lo.row;
      for (int64_t t = 0; t < T; ++t) o[t] += v;
    }
  }
}

// db (C) += sum over n, t of gy (laid out as lo), in double: each sample's frames go into 8
// running sums by t mod 8 (vectorised; one fixed order), which are added last, in order.
void bias_grad(const float* gy, const Geom& g, int64_t C, int64_t T, Lay lo, float* db) {
  M2C_PARALLEL_FOR_IF(g.N * C * T >= kParallelElems)
  for (int64_t c = 0; c < C; ++c) {
    double acc[8] = {0, 0, 0, 0, 0, 0, 0, 0};
    for (int64_t n = 0; n < g.N; ++n) {
      const float* r = gy + n * lo.sample + c * lo.row;
      int64_t t = 0;
      for (; t + 8 <= T; t += 8)
        for (int i = 0; i < 8; ++i) acc[i] += r[t + i];
      for (int i = 0; t < T; ++t, ++i) acc[i] += r[t];
    }
    double s = 0;
    for (double a : acc) s += a;
    db[c] += static_cast<float>(s);
  }
}

// Samples per group so a weight-gradient GEMM has an inner dimension of >= 512.
int64_t group_size(int64_t N, int64_t len) {
  return std::clamp<int64_t>((512 + std::max<int64_t>(len, 1) - 1) / std::max<int64_t>(len, 1), 1,
                             std::max<int64_t>(N, 1));
}

// Samples batched into one forward / input-gradient GEMM: enough that the GEMM has >= 1024
// columns (short T: one GEMM over many samples instead of one small GEMM each), at most 4 M
// floats of column buffer (`rows` rows of `len` per sample), groups balanced. Shape only.
int64_t batch_group(int64_t N, int64_t len, int64_t rows) {
  len = std::max<int64_t>(len, 1);
  int64_t G = std::clamp<int64_t>((1024 + len - 1) / len, 1, std::max<int64_t>(N, 1));
  G = std::min(G, std::max<int64_t>(1, (int64_t{1} << 22) / std::max<int64_t>(1, rows * len)));
  const int64_t ng = (N + G - 1) / G;
  return (N + ng - 1) / ng;
}

// dst (C, ld) [c, j T + t] = src (N, C, T) [n0 + j, c, t] for j < gn.
void gather_samples(tensor::GemmIn src, int64_t n0, int64_t gn, int64_t C, int64_t T, float* dst,
                    int64_t ld) {
  with_operand(src, [&](const auto* sp) {
    M2C_PARALLEL_FOR_IF(gn > 1 && gn * C * T >= kParallelElems)
    for (int64_t j = 0; j < gn; ++j)
      for (int64_t c = 0; c < C; ++c) {
        const auto* s = sp + ((n0 + j) * C + c) * T;
        float* d = dst + c * ld + j * T;
        for (int64_t t = 0; t < T; ++t) d[t] = widen(s[t]);
      }
  });
}

// dst (N, C, T) [n0 + j, c, t] (= or +=) src (C, ld) [c, j T + t] for j < gn.
void scatter_samples(const float* src, int64_t ld, int64_t n0, int64_t gn, int64_t C, int64_t T,
                     bool accumulate, float* dst) {
  M2C_PARALLEL_FOR_IF(gn > 1 && gn * C * T >= kParallelElems)
  for (int64_t j = 0; j < gn; ++j)
    for (int64_t c = 0; c < C; ++c) {
      const float* s = src + c * ld + j * T;
      float* d = dst + ((n0 + j) * C + c) * T;
      if (accumulate)
        for (int64_t t = 0; t < T; ++t) d[t] += s[t];
      else
        for (int64_t t = 0; t < T; ++t) d[t] = s[t];
    }
}

// The im2col side of a conv GEMM for samples [n0, n0 + gn): the activations themselves (direct),
// the GEMM's implicit im2col, or im2col materialised into col (CK, L).
struct ColSource {
  tensor::GemmIn p{static_cast<const float*>(nullptr)};
  int64_t ld = 0;
  bool implicit = false;
  tensor::Im2colOperand im{};
};
ColSource col_source(tensor::GemmIn src, int64_t Cs, int64_t Ts, int64_t Tc, const Geom& g, int64_t n0,
                     int64_t gn, Tensor& col, int64_t L) {
  const Lay ls = lay(g, Cs, Ts);
  ColSource o;
  o.p = src.at(n0 * ls.sample);
  o.ld = ls.row;
  if (g.direct()) return o;
  if (g.implicit(Ts, Tc)) {
    o.implicit = true;
    o.im = {o.p.f32, ls.row, Ts, g.K, g.d, g.p, o.p.bf16};
    return o;
  }
  if (!col.defined()) col = Tensor::empty(Shape{Cs * g.K, L});
  with_operand(o.p, [&](const auto* sp) { im2col(sp, ls, Cs, Ts, g, gn, Tc, col.data(), L); });
  o.p = col.data();
  o.ld = L;
  return o;
}

// C (M, N) = A (M, Kd) @ op(b) + beta C; op(b) = b (trans false) or b^T.
void gemm_col(bool trans, int64_t M, int64_t N, int64_t Kd, tensor::GemmIn A, int64_t lda,
              const ColSource& b, float beta, float* C, int64_t ldc, tensor::Precision prec) {
  if (b.implicit)
    tensor::gemm_im2col(trans, M, N, Kd, 1.f, A, lda, b.im, beta, C, ldc, prec);
  else
    gemm(false, trans, M, N, Kd, 1.f, A, lda, b.p, b.ld, beta, C, ldc, prec);
}

// ---- the three GEMM passes shared by conv1d and conv_transpose1d ----
// Samples go in groups of G (batch_group) side by side along the GEMM's columns, L = G Tc. GEMM
// rows sum in the same order for any G, so grouping changes no bits. NCT gathers a group's
// samples into (C, L) buffers and scatters results back; CNT uses the activations in place
// (columns n0 Tc ... of rows g.N Tc apart).

// out[n] (R, Tc) = [out[n] +] W (R, CK) @ im2col(src[n] (Cs, Ts)) (CK, Tc), CK = Cs K.
void w_times_im2col(tensor::GemmIn src, int64_t Cs, int64_t Ts, tensor::GemmIn w, int64_t R,
                    int64_t Tc, const Geom& g, bool accumulate, float* out, tensor::Precision prec) {
  const int64_t CK = Cs * g.K;
  const int64_t G = batch_group(g.N, Tc, CK + R), L = G * Tc;
  const Lay lo = lay(g, R, Tc);
  const bool in_place = g.cnt || G == 1;
  Tensor col, outG = in_place ? Tensor() : Tensor::empty(Shape{R, L});
  for (int64_t n0 = 0; n0 < g.N; n0 += G) {
    const int64_t gn = std::min(G, g.N - n0);
    const ColSource b = col_source(src, Cs, Ts, Tc, g, n0, gn, col, L);
    if (in_place) {
      gemm_col(false, R, gn * Tc, CK, w, CK, b, accumulate ? 1.f : 0.f, out + n0 * lo.sample, lo.row,
               prec);
    } else {
      gemm_col(false, R, gn * Tc, CK, w, CK, b, 0.f, outG.data(), L, prec);
      scatter_samples(outG.data(), L, n0, gn, R, Tc, accumulate, out);
    }
  }
}

// out[n] (Cd, Td) = [out[n] +] col2im(W^T (CK, R) @ src[n] (R, Tc)), CK = Cd K.
void col2im_of_wt_times(tensor::GemmIn src, int64_t R, int64_t Tc, tensor::GemmIn w, int64_t Cd,
                        int64_t Td, const Geom& g, bool accumulate, float* out,
                        tensor::Precision prec) {
  const int64_t CK = Cd * g.K;
  const int64_t G = batch_group(g.N, Tc, CK + R), L = G * Tc;
  const Lay ls = lay(g, R, Tc), lo = lay(g, Cd, Td);
  const bool direct = g.direct(), in_place = g.cnt || G == 1;
  Tensor col = direct ? Tensor() : Tensor::empty(Shape{CK, L});
  Tensor srcG = in_place ? Tensor() : Tensor::empty(Shape{R, L});
  for (int64_t n0 = 0; n0 < g.N; n0 += G) {
    const int64_t gn = std::min(G, g.N - n0);
    tensor::GemmIn sp = src.at(n0 * ls.sample);
    int64_t lds = ls.row;
    if (!in_place) {
      gather_samples(src, n0, gn, R, Tc, srcG.data(), L);
      sp = srcG.data();
      lds = L;
    }
    if (direct) {
      gemm(true, false, CK, gn * Tc, R, 1.f, w, CK, sp, lds, accumulate ? 1.f : 0.f,
           out + n0 * lo.sample, lo.row, prec);
      continue;
    }
    gemm(true, false, CK, gn * Tc, R, 1.f, w, CK, sp, lds, 0.f, col.data(), L, prec);
    col2im_add(col.data(), L, Cd, Td, g, gn, Tc, accumulate, out + n0 * lo.sample, lo);
  }
}

// dw (R, CK) += sum_n a[n] (R, Tc) @ im2col(src[n] (Cs, Ts))^T, CK = Cs K.
void weight_grad(tensor::GemmIn a, int64_t R, int64_t Tc, tensor::GemmIn src, int64_t Cs, int64_t Ts,
                 const Geom& g, float* dw, tensor::Precision prec) {
  const int64_t CK = Cs * g.K;
  const int64_t G = group_size(g.N, Tc), L = G * Tc;
  const Lay la = lay(g, R, Tc);
  const bool in_place = g.cnt || G == 1;
  Tensor colG, aG = in_place ? Tensor() : Tensor::empty(Shape{R, L});
  for (int64_t n0 = 0; n0 < g.N; n0 += G) {
    const int64_t gn = std::min(G, g.N - n0);
    const ColSource b = col_source(src, Cs, Ts, Tc, g, n0, gn, colG, L);
    tensor::GemmIn A = a.at(n0 * la.sample);
    int64_t lda = la.row;
    if (!in_place) {
      gather_samples(a, n0, gn, R, Tc, aG.data(), L);
      A = aG.data();
      lda = L;
    }
    gemm_col(true, R, CK, gn * Tc, A, lda, b, 1.f, dw, CK, prec);
  }
}

// ---- conv1d: x (N, Cin, T), w (Cout, Cin, K) -> y (N, Cout, To) ----
void conv1d_forward(tensor::GemmIn x, tensor::GemmIn w, const Geom& g, float* y, tensor::Precision prec) {
  w_times_im2col(x, g.Cin, g.T, w, g.Cout, g.To, g, false, y, prec);
}

// dx (N, Cin, T) += col2im(W^T @ dy[n]) (= where fresh); dw (Cout, Cin K) += sum_n dy[n] @
// col(x[n])^T.
void conv1d_backward(const float* dy, tensor::GemmIn x, tensor::GemmIn w, const Geom& g,
                     autograd::GradSlot dx, float* dw, tensor::Precision prec) {
  if (dx.data) col2im_of_wt_times(dy, g.Cout, g.To, w, g.Cin, g.T, g, !dx.fresh, dx.data, prec);
  if (dw) weight_grad(dy, g.Cout, g.To, x, g.Cin, g.T, g, dw, prec);
}

// ---- conv_transpose1d: x (N, Cin, T), w (Cin, Cout, K) -> y (N, Cout, To) ----
void conv_transpose1d_forward(tensor::GemmIn x, tensor::GemmIn w, const Geom& g, float* y,
                              tensor::Precision prec) {
  col2im_of_wt_times(x, g.Cin, g.T, w, g.Cout, g.To, g, false, y, prec);
}

// dx[n] (Cin, T) += W (Cin, Cout K) @ col(dy[n]) (= where fresh); dw += sum_n x[n] @ col(dy[n])^T.
void conv_transpose1d_backward(const float* dy, tensor::GemmIn x, tensor::GemmIn w, const Geom& g,
                               autograd::GradSlot dx, float* dw, tensor::Precision prec) {
  if (dx.data) w_times_im2col(dy, g.Cout, g.To, w, g.Cin, g.T, g, !dx.fresh, dx.data, prec);
  if (dw) weight_grad(x, g.Cin, g.T, dy, g.Cout, g.To, g, dw, prec);
}

Var conv_common(const Var& x, const Var& w, const Var& b, const Geom& g, bool transposed,
                const char* name) {
  const Tensor tw = w.data();
  const tensor::Precision prec = precision();
  const WeightOperand wop = weight_operand(tw, prec);
  const SavedOperand sx = save_operand(x, prec);  // x feeds only products
  Tensor y = Tensor::empty(g.cnt ? Shape{g.Cout, g.N, g.To} : Shape{g.N, g.Cout, g.To});
  if (transposed)
    conv_transpose1d_forward(sx.in(), wop.in(), g, y.data(), prec);
  else
    conv1d_forward(sx.in(), wop.in(), g, y.data(), prec);
  if (b.defined()) add_bias(b.data().data(), g, g.Cout, g.To, lay(g, g.Cout, g.To), y.data());
  std::vector<Var> inputs{x, w};
  if (b.defined()) inputs.push_back(b);
  return autograd::make_result(y, name, std::move(inputs),
                               [sx, tw, wop, g, transposed, prec](const Tensor& gy, std::span<const Var> in) {
                                 // A fresh dx is written, not zero-filled and accumulated into
                                 // (GEMM beta 0 or col2im into zeros: the same bits).
                                 const autograd::GradSlot dx = in[0].requires_grad()
                                                                   ? autograd::grad_slot(in[0])
                                                                   : autograd::GradSlot{};
                                 float* dw = in[1].requires_grad() ? gptr(in[1]) : nullptr;
                                 if (dx.data || dw) {
                                   if (transposed)
                                     conv_transpose1d_backward(gy.data(), sx.in(), wop.in(), g,
                                                               dx, dw, prec);
                                   else
                                     conv1d_backward(gy.data(), sx.in(), wop.in(), g, dx, dw, prec);
                                 }
                                 if (in.size() > 2 && in[2].requires_grad())
                                   bias_grad(gy.data(), g, g.Cout, g.To, lay(g, g.Cout, g.To),
                                             gptr(in[2]));
                               });
}

// (N, C, T) or (C, N, T): the batch and channel axes of x.
int batch_axis(ConvLayout l) { return l == ConvLayout::kCNT ? 1 : 0; }
const char* layout_name(ConvLayout l) { return l == ConvLayout::kCNT ? "(Cin, N, T)" : "(N, Cin, T)"; }

}  // namespace

Var conv1d(const Var& x, const Var& w, const Var& b, Conv1dParams p) {
  const int na = batch_axis(p.layout), ca = 1 - na;
  M2C_CHECK(x.defined() && w.defined(), "conv1d: undefined input");
  M2C_CHECK(x.ndim() == 3, "conv1d: input must be ", layout_name(p.layout), ", got ", x.shape().str());
  M2C_CHECK(w.ndim() == 3, "conv1d: weight must be (Cout, Cin, K), got ", w.shape().str());
  M2C_CHECK(x.dim(ca) == w.dim(1), "conv1d: input ", x.shape().str(), " has ", x.dim(ca),
            " channels but weight ", w.shape().str(), " expects ", w.dim(1));
  M2C_CHECK(p.stride >= 1 && p.dilation >= 1 && p.padding >= 0, "conv1d: bad stride ", p.stride,
            " / dilation ", p.dilation, " / padding ", p.padding);
  if (b.defined())
    M2C_CHECK(b.shape() == Shape{w.dim(0)}, "conv1d: bias ", b.shape().str(),
              " does not match weight ", w.shape().str());
  Geom g{x.dim(na), x.dim(ca), w.dim(0), w.dim(2), x.dim(2), 0, p.stride, p.padding, p.dilation,
         p.layout == ConvLayout::kCNT};
  const int64_t span = g.d * (g.K - 1) + 1;
  M2C_CHECK(g.T + 2 * g.p >= span, "conv1d: input ", x.shape().str(), " padded by ", g.p,
            " is shorter than the kernel span ", span);
  g.To = (g.T + 2 * g.p - span) / g.s + 1;
  return conv_common(x, w, b, g, false, "conv1d");
}

Var conv_transpose1d(const Var& x, const Var& w, const Var& b, ConvTranspose1dParams p) {
  const int na = batch_axis(p.layout), ca = 1 - na;
  M2C_CHECK(x.defined() && w.defined(), "conv_transpose1d: undefined input");
  M2C_CHECK(x.ndim() == 3, "conv_transpose1d: input must be ", layout_name(p.layout), ", got ",
            x.shape().str());
  M2C_CHECK(w.ndim() == 3, "conv_transpose1d: weight must be (Cin, Cout, K), got ",
            w.shape().str());
  M2C_CHECK(x.dim(ca) == w.dim(0), "conv_transpose1d: input ", x.shape().str(), " has ", x.dim(ca),
            " channels but weight ", w.shape().str(), " expects ", w.dim(0));
  M2C_CHECK(p.stride >= 1 && p.dilation >= 1 && p.padding >= 0 && p.output_padding >= 0 &&
                (p.output_padding < p.stride || p.output_padding < p.dilation),
            "conv_transpose1d: bad stride ", p.stride, " / dilation ", p.dilation, " / padding ",
            p.padding, " / output_padding ", p.output_padding);
  if (b.defined())
    M2C_CHECK(b.shape() == Shape{w.dim(1)}, "conv_transpose1d: bias ", b.shape().str(),
              " does not match weight ", w.shape().str());
  Geom g{x.dim(na), x.dim(ca), w.dim(1), w.dim(2), x.dim(2), 0, p.stride, p.padding, p.dilation,
         p.layout == ConvLayout::kCNT};
  g.To = (g.T - 1) * g.s - 2 * g.p + g.d * (g.K - 1) + p.output_padding + 1;
  M2C_CHECK(g.To > 0, "conv_transpose1d: output length ", g.To, " for input ", x.shape().str());
  return conv_common(x, w, b, g, true, "conv_transpose1d");
}

}  // namespace m2c::ops
