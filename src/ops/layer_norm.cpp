// Fused layer normalisation over the last axis (biased variance, eps inside the sqrt, optional
// affine), as in PyTorch. Backward after llm.c: dx = rstd (dxhat - mean(dxhat) - xhat
// mean(dxhat xhat)); dw, db are column sums computed by column blocks (disjoint outputs).
#include <cmath>

#include "m2c/ops/ops.h"
#include "ops_internal.h"

namespace m2c::ops {

namespace {

using namespace detail;

// x (R, C) -> y (R, C); mean, rstd (R).
void layer_norm_forward(const float* x, const float* w, const float* b, int64_t R, int64_t C,
                        float eps, float* y, float* mean, float* rstd) {
  M2C_PARALLEL_FOR_IF(R * C >= kParallelElems)
  for (int64_t r = 0; r < R; ++r) {
    const float* xr = x + r * C;
    float s = 0.f;
    for (int64_t j = 0; j < C; ++j) s += xr[j];
    const float m = s / static_cast<float>(C);
    float v = 0.f;
    for (int64_t j = 0; j < C; ++j) v += (xr[j] - m) * (xr[j] - m);
    const float rs = 1.f / std::sqrt(v / static_cast<float>(C) + eps);
    mean[r] = m;
    rstd[r] = rs;
    float* yr = y + r * C;
    for (int64_t j = 0; j < C; ++j) {
      const float xh = (xr[j] - m) * rs;
      yr[j] = (w ? xh * w[j] : xh) + (b ? b[j] : 0.f);
    }
  }
}

// g (R, C) -> gx (R, C) +=, gw, gb (C) += (either may be null).
void layer_norm_backward(const float* g, const float* x, const float* w, const float* mean,
                         const float* rstd, int64_t R, int64_t C, float* gx, float* gw, float* gb) {
  if (gx) {
    M2C_PARALLEL_FOR_IF(R * C >= kParallelElems)
    for (int64_t r = 0; r < R; ++r) {
      const float* gr = g + r * C;
      const float* xr = x + r * C;
      const float m = mean[r], rs = rstd[r];
      float s1 = 0.f, s2 = 0.f;
      for (int64_t j = 0; j < C; ++j) {
        const float dxh = w ? gr[j] * w[j] : gr[j];
        s1 += dxh;
        s2 += dxh * (xr[j] - m) * rs;
      }
      s1 /= static_cast<float>(C);
      s2 /= static_cast<float>(C);
      float* dr = gx + r * C;
      for (int64_t j = 0; j < C; ++j) {
        const float dxh = w ? gr[j] * w[j] : gr[j];
        dr[j] += rs * (dxh - s1 - (xr[j] - m) * rs * s2);
      }
    }
  }
  if (gw || gb) {
    constexpr int64_t kCols = 64;
    const int64_t nblk = (C + kCols - 1) / kCols;
    M2C_PARALLEL_FOR_IF(R * C >= kParallelElems)
    for (int64_t blk = 0; blk < nblk; ++blk) {
      // Each column's sums in rows order, starting from gw / gb: in registers (the accumulators
      // cannot alias g or x).
      const int64_t j0 = blk * kCols, w = std::min(C - j0, kCols);
      float aw[kCols], ab[kCols];
      for (int64_t j = 0; j < w; ++j) {
        aw[j] = gw ? gw[j0 + j] : 0.f;
        ab[j] = gb ? gb[j0 + j] : 0.f;
      }
      for (int64_t r = 0; r < R; ++r) {
        const float* gr = g + r * C + j0;
        const float* xr = x + r * C + j0;
        const float m = mean[r], rs = rstd[r];
        if (gw)
          for (int64_t j = 0; j < w; ++j) aw[j] += gr[j] * (xr[j] - m) * rs;
        if (gb)
          for (int64_t j = 0; j < w; ++j) ab[j] += gr[j];
      }
      for (int64_t j = 0; j < w; ++j) {
        if (gw) gw[j0 + j] = aw[j];
        if (gb) gb[j0 + j] = ab[j];
      }
    }
  }
}

}  // namespace

Var layer_norm(const Var& x, const Var& w, const Var& b, float eps) {
  M2C_CHECK(x.defined() && x.ndim() >= 1, "layer_norm: needs a >= 1-D input");
  const int64_t C = last_dim(x.shape());
  const int64_t R = C ? x.numel() / C : 0;
  const Shape cs{C};
  if (w.defined())
    M2C_CHECK(w.shape() == cs, "layer_norm: weight ", w.shape().str(), " does not match input ",
              x.shape().str());
  if (b.defined())
    M2C_CHECK(b.shape() == cs, "layer_norm: bias ", b.shape().str(), " does not match input ",
              x.shape().str());
  Tensor y = Tensor::empty(x.shape());
  Tensor mean = Tensor::empty(Shape{R}), rstd = Tensor::empty(Shape{R});
  const Tensor tx = x.data();
  const Tensor tw = w.defined() ? w.data() : Tensor();
  layer_norm_forward(tx.data(), tw.data(), b.defined() ? b.data().data() : nullptr, R, C, eps,
                     y.data(), mean.data(), rstd.data());
  std::vector<Var> inputs{x};
  const int iw = w.defined() ? static_cast<int>(inputs.size()) : -1;
  if (w.defined()) inputs.push_back(w);
  const int ib = b.defined() ? static_cast<int>(inputs.size()) : -1;
  if (b.defined()) inputs.push_back(b);
  return autograd::make_result(
      y, "layer_norm", std::move(inputs),
      [tx, tw, mean, rstd, R, C, iw, ib](const Tensor& g, std::span<const Var> in) {
        float* gx = in[0].requires_grad() ? gptr(in[0]) : nullptr;
        float* gw = iw >= 0 && in[iw].requires_grad() ? gptr(in[iw]) : nullptr;
        float* gb = ib >= 0 && in[ib].requires_grad() ? gptr(in[ib]) : nullptr;
        layer_norm_backward(g.data(), tx.data(), tw.data(), mean.data(), rstd.data(), R, C, gx, gw,
                            gb);
      });
}

}  // namespace m2c::ops
