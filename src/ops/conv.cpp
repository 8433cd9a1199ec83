// conv1d and conv_transpose1d (NCT layout, PyTorch semantics) through im2col + GEMM.
//   conv1d:            out[n] (Cout, To) = W (Cout, Cin K) @ col(x[n]) (Cin K, To) + b
//   conv_transpose1d:  out[n] (Cout, To) = col2im(W^T (Cout K, Cin) @ x[n] (Cin, T)) + b
// where col(src)[(c, k), t] = src[c, t s - p + k d] (0 outside). Forward and input-gradient GEMMs
// put a group of samples side by side along the GEMM's columns (one GEMM per group, so short
// sequences still make large GEMMs); weight gradients stack G samples along the GEMM's inner
// dimension and sum groups in order. Group sizes come from the shape only, and every GEMM runs
// over a thread-independent block grid, so results do not depend on the thread count.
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
};

// col (C K, Tcol) with row stride ldcol: col[(c K + k), t] = src (C, Tsrc)[c, t s - p + k d].
void im2col(const float* src, int64_t C, int64_t Tsrc, int64_t K, int s, int p, int d, int64_t Tcol,
            float* col, int64_t ldcol) {
  for (int64_t c = 0; c < C; ++c) {
    const float* sr = src + c * Tsrc;
    for (int64_t k = 0; k < K; ++k) {
      float* cr = col + (c * K + k) * ldcol;
      const int64_t base = k * d - p;
      if (s == 1) {
        // Valid t: 0 <= t + base < Tsrc.
        const int64_t t0 = std::clamp<int64_t>(-base, 0, Tcol);
        const int64_t t1 = std::clamp<int64_t>(Tsrc - base, t0, Tcol);
        for (int64_t t = 0; t < t0; ++t) cr[t] = 0.f;
        for (int64_t t = t0; t < t1; ++t) cr[t] = sr[t + base];  // short rows: no memcpy call
        for (int64_t t = t1; t < Tcol; ++t) cr[t] = 0.f;
      } else {
        for (int64_t t = 0; t < Tcol; ++t) {
          const int64_t i = t * s + base;
          cr[t] = i >= 0 && i < Tsrc ? sr[i] : 0.f;
        }
      }
    }
  }
}

// dst (C, Tdst) [c, t s - p + k d] += col (C K, Tcol) [(c K + k), t].
void col2im_add(const float* col, int64_t ldcol, int64_t C, int64_t Tdst, int64_t K, int s, int p,
                int d, int64_t Tcol, float* dst) {
  for (int64_t c = 0; c < C; ++c) {
    float* dr = dst + c * Tdst;
    for (int64_t k = 0; k < K; ++k) {
      const float* cr = col + (c * K + k) * ldcol;
      const int64_t base = k * d - p;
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

// out (N, C, T) += b (C) broadcast.
void add_bias(const float* b, int64_t N, int64_t C, int64_t T, float* out) {
  M2C_PARALLEL_FOR_IF(N * C * T >= kParallelElems)
  for (int64_t nc = 0; nc < N * C; ++nc) {
    const float v = b[nc % C];
    float* o = out + nc * T;
    for (int64_t t = 0; t < T; ++t) o[t] += v;
  }
}

// db (C) += sum over n, t of g (N, C, T).
void bias_grad(const float* g, int64_t N, int64_t C, int64_t T, float* db) {
  M2C_PARALLEL_FOR_IF(N * C * T >= kParallelElems)
  for (int64_t c = 0; c < C; ++c) {
    double s = 0;
    for (int64_t n = 0; n < N; ++n)
      for (int64_t t = 0; t < T; ++t) s += g[(n * C + c) * T + t];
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
void gather_samples(const float* src, int64_t n0, int64_t gn, int64_t C, int64_t T, float* dst,
                    int64_t ld) {
  M2C_PARALLEL_FOR_IF(gn > 1 && gn * C * T >= kParallelElems)
  for (int64_t j = 0; j < gn; ++j)
    for (int64_t c = 0; c < C; ++c) {
      const float* s = src + ((n0 + j) * C + c) * T;
      float* d = dst + c * ld + j * T;
      for (int64_t t = 0; t < T; ++t) d[t] = s[t];
    }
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

// ---- the three GEMM passes shared by conv1d and conv_transpose1d ----
// Samples go in groups of G (batch_group) side by side along the GEMM's columns, L = G Tc. GEMM
// rows sum in the same order for any G, so grouping changes no bits.

// out[n] (R, Tc) = [out[n] +] W (R, CK) @ im2col(src[n] (Cs, Ts)) (CK, Tc), CK = Cs K.
void w_times_im2col(const float* src, int64_t Cs, int64_t Ts, const float* w, int64_t R,
                    int64_t Tc, const Geom& g, bool accumulate, float* out) {
  const int64_t CK = Cs * g.K;
  const int64_t G = batch_group(g.N, Tc, CK + R), L = G * Tc;
  Tensor col = Tensor::empty(Shape{CK, L});
  Tensor outG = G > 1 ? Tensor::empty(Shape{R, L}) : Tensor();
  for (int64_t n0 = 0; n0 < g.N; n0 += G) {
    const int64_t gn = std::min(G, g.N - n0);
    M2C_PARALLEL_FOR_IF(gn > 1 && CK * L >= kParallelElems)
    for (int64_t j = 0; j < gn; ++j)
      im2col(src + (n0 + j) * Cs * Ts, Cs, Ts, g.K, g.s, g.p, g.d, Tc, col.data() + j * Tc, L);
    if (G == 1) {
      gemm(false, false, R, Tc, CK, 1.f, w, CK, col.data(), L, accumulate ? 1.f : 0.f,
           out + n0 * R * Tc, Tc);
    } else {
      gemm(false, false, R, gn * Tc, CK, 1.f, w, CK, col.data(), L, 0.f, outG.data(), L);
      scatter_samples(outG.data(), L, n0, gn, R, Tc, accumulate, out);
    }
  }
}

// out[n] (Cd, Td) = [out[n] +] col2im(W^T (CK, R) @ src[n] (R, Tc)), CK = Cd K.
void col2im_of_wt_times(const float* src, int64_t R, int64_t Tc, const float* w, int64_t Cd,
                        int64_t Td, const Geom& g, bool accumulate, float* out) {
  const int64_t CK = Cd * g.K;
  const int64_t G = batch_group(g.N, Tc, CK + R), L = G * Tc;
  Tensor col = Tensor::empty(Shape{CK, L});
  Tensor srcG = G > 1 ? Tensor::empty(Shape{R, L}) : Tensor();
  for (int64_t n0 = 0; n0 < g.N; n0 += G) {
    const int64_t gn = std::min(G, g.N - n0);
    const float* sp = src + n0 * R * Tc;
    if (G > 1) {
      gather_samples(src, n0, gn, R, Tc, srcG.data(), L);
      sp = srcG.data();
    }
    gemm(true, false, CK, gn * Tc, R, 1.f, w, CK, sp, L, 0.f, col.data(), L);
    M2C_PARALLEL_FOR_IF(gn > 1 && CK * L >= kParallelElems)
    for (int64_t j = 0; j < gn; ++j) {
      float* on = out + (n0 + j) * Cd * Td;
      if (!accumulate) std::memset(on, 0, sizeof(float) * Cd * Td);
      col2im_add(col.data() + j * Tc, L, Cd, Td, g.K, g.s, g.p, g.d, Tc, on);
    }
  }
}

// dw (R, CK) += sum_n a[n] (R, Tc) @ im2col(src[n] (Cs, Ts))^T, CK = Cs K.
void weight_grad(const float* a, int64_t R, int64_t Tc, const float* src, int64_t Cs, int64_t Ts,
                 const Geom& g, float* dw) {
  const int64_t CK = Cs * g.K;
  const int64_t G = group_size(g.N, Tc), L = G * Tc;
  Tensor colG = Tensor::empty(Shape{CK, L}), aG = Tensor::empty(Shape{R, L});
  for (int64_t n0 = 0; n0 < g.N; n0 += G) {
    const int64_t gn = std::min(G, g.N - n0);
    M2C_PARALLEL_FOR_IF(gn > 1 && CK * L >= kParallelElems)
    for (int64_t j = 0; j < gn; ++j)
      im2col(src + (n0 + j) * Cs * Ts, Cs, Ts, g.K, g.s, g.p, g.d, Tc, colG.data() + j * Tc, L);
    gather_samples(a, n0, gn, R, Tc, aG.data(), L);
    gemm(false, true, R, CK, gn * Tc, 1.f, aG.data(), L, colG.data(), L, 1.f, dw, CK);
  }
}

// ---- conv1d: x (N, Cin, T), w (Cout, Cin, K) -> y (N, Cout, To) ----
void conv1d_forward(const float* x, const float* w, const Geom& g, float* y) {
  w_times_im2col(x, g.Cin, g.T, w, g.Cout, g.To, g, false, y);
}

// dx (N, Cin, T) += col2im(W^T @ dy[n]); dw (Cout, Cin K) += sum_n dy[n] @ col(x[n])^T.
void conv1d_backward(const float* dy, const float* x, const float* w, const Geom& g, float* dx,
                     float* dw) {
  if (dx) col2im_of_wt_times(dy, g.Cout, g.To, w, g.Cin, g.T, g, true, dx);
  if (dw) weight_grad(dy, g.Cout, g.To, x, g.Cin, g.T, g, dw);
}

// ---- conv_transpose1d: x (N, Cin, T), w (Cin, Cout, K) -> y (N, Cout, To) ----
void conv_transpose1d_forward(const float* x, const float* w, const Geom& g, float* y) {
  col2im_of_wt_times(x, g.Cin, g.T, w, g.Cout, g.To, g, false, y);
}

// dx[n] (Cin, T) += W (Cin, Cout K) @ col(dy[n]); dw += sum_n x[n] @ col(dy[n])^T.
void conv_transpose1d_backward(const float* dy, const float* x, const float* w, const Geom& g,
                               float* dx, float* dw) {
  if (dx) w_times_im2col(dy, g.Cout, g.To, w, g.Cin, g.T, g, true, dx);
  if (dw) weight_grad(x, g.Cin, g.T, dy, g.Cout, g.To, g, dw);
}

Var conv_common(const Var& x, const Var& w, const Var& b, const Geom& g, bool transposed,
                const char* name) {
  const Tensor tx = x.data(), tw = w.data();
  Tensor y = Tensor::empty(Shape{g.N, g.Cout, g.To});
  if (transposed)
    conv_transpose1d_forward(tx.data(), tw.data(), g, y.data());
  else
    conv1d_forward(tx.data(), tw.data(), g, y.data());
  if (b.defined()) add_bias(b.data().data(), g.N, g.Cout, g.To, y.data());
  std::vector<Var> inputs{x, w};
  if (b.defined()) inputs.push_back(b);
  return autograd::make_result(y, name, std::move(inputs),
                               [tx, tw, g, transposed](const Tensor& gy, std::span<const Var> in) {
                                 float* dx = in[0].requires_grad() ? gptr(in[0]) : nullptr;
                                 float* dw = in[1].requires_grad() ? gptr(in[1]) : nullptr;
                                 if (dx || dw) {
                                   if (transposed)
                                     conv_transpose1d_backward(gy.data(), tx.data(), tw.data(), g,
                                                               dx, dw);
                                   else
                                     conv1d_backward(gy.data(), tx.data(), tw.data(), g, dx, dw);
                                 }
                                 if (in.size() > 2 && in[2].requires_grad())
                                   bias_grad(gy.data(), g.N, g.Cout, g.To, gptr(in[2]));
                               });
}

}  // namespace

Var conv1d(const Var& x, const Var& w, const Var& b, Conv1dParams p) {
  M2C_CHECK(x.defined() && w.defined(), "conv1d: undefined input");
  M2C_CHECK(x.ndim() == 3, "conv1d: input must be (N, Cin, T), got ", x.shape().str());
  M2C_CHECK(w.ndim() == 3, "conv1d: weight must be (Cout, Cin, K), got ", w.shape().str());
  M2C_CHECK(x.dim(1) == w.dim(1), "conv1d: input ", x.shape().str(), " has ", x.dim(1),
            " channels but weight ", w.shape().str(), " expects ", w.dim(1));
  M2C_CHECK(p.stride >= 1 && p.dilation >= 1 && p.padding >= 0, "conv1d: bad stride ", p.stride,
            " / dilation ", p.dilation, " / padding ", p.padding);
  if (b.defined())
    M2C_CHECK(b.shape() == Shape{w.dim(0)}, "conv1d: bias ", b.shape().str(),
              " does not match weight ", w.shape().str());
  Geom g{x.dim(0), x.dim(1), w.dim(0), w.dim(2), x.dim(2), 0, p.stride, p.padding, p.dilation};
  const int64_t span = g.d * (g.K - 1) + 1;
  M2C_CHECK(g.T + 2 * g.p >= span, "conv1d: input ", x.shape().str(), " padded by ", g.p,
            " is shorter than the kernel span ", span);
  g.To = (g.T + 2 * g.p - span) / g.s + 1;
  return conv_common(x, w, b, g, false, "conv1d");
}

Var conv_transpose1d(const Var& x, const Var& w, const Var& b, ConvTranspose1dParams p) {
  M2C_CHECK(x.defined() && w.defined(), "conv_transpose1d: undefined input");
  M2C_CHECK(x.ndim() == 3, "conv_transpose1d: input must be (N, Cin, T), got ", x.shape().str());
  M2C_CHECK(w.ndim() == 3, "conv_transpose1d: weight must be (Cin, Cout, K), got ",
            w.shape().str());
  M2C_CHECK(x.dim(1) == w.dim(0), "conv_transpose1d: input ", x.shape().str(), " has ", x.dim(1),
            " channels but weight ", w.shape().str(), " expects ", w.dim(0));
  M2C_CHECK(p.stride >= 1 && p.dilation >= 1 && p.padding >= 0 && p.output_padding >= 0 &&
                (p.output_padding < p.stride || p.output_padding < p.dilation),
            "conv_transpose1d: bad stride ", p.stride, " / dilation ", p.dilation, " / padding ",
            p.padding, " / output_padding ", p.output_padding);
  if (b.defined())
    M2C_CHECK(b.shape() == Shape{w.dim(1)}, "conv_transpose1d: bias ", b.shape().str(),
              " does not match weight ", w.shape().str());
  Geom g{x.dim(0), x.dim(1), w.dim(1), w.dim(2), x.dim(2), 0, p.stride, p.padding, p.dilation};
  g.To = (g.T - 1) * g.s - 2 * g.p + g.d * (g.K - 1) + p.output_padding + 1;
  M2C_CHECK(g.To > 0, "conv_transpose1d: output length ", g.To, " for input ", x.shape().str());
  return conv_common(x, w, b, g, true, "conv_transpose1d");
}

}  // namespace m2c::ops
