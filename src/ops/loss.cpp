// Losses: fused softmax + cross-entropy (mean over non-ignored rows, ignore_index), L1 and MSE
// (mean). Row losses are computed in parallel and summed in row order in double.
#include <cmath>
#include <limits>

#include "m2c/ops/ops.h"
#include "ops_internal.h"

namespace m2c::ops {

using namespace detail;

// loss = mean over rows r with t[r] != ignore of (logsumexp(x[r]) - x[r, t[r]]).
// x (R, C), t (R); lse (R) saved for backward.
static double cross_entropy_forward(const float* x, const int64_t* t, int64_t R, int64_t C,
                                    int64_t ignore, float* lse, int64_t* n_valid) {
  std::vector<double> row(R, 0.0);
  M2C_PARALLEL_FOR_IF(R * C >= kParallelElems)
  for (int64_t r = 0; r < R; ++r) {
    const float* xr = x + r * C;
    float m = -std::numeric_limits<float>::infinity();
    for (int64_t j = 0; j < C; ++j) m = std::max(m, xr[j]);
    float s = 0.f;
    for (int64_t j = 0; j < C; ++j) s += std::exp(xr[j] - m);
    lse[r] = m + std::log(s);
    row[r] = t[r] == ignore ? 0.0 : static_cast<double>(lse[r]) - xr[t[r]];
  }
  double total = 0;
  int64_t nv = 0;
  for (int64_t r = 0; r < R; ++r) {
    if (t[r] == ignore) continue;
    total += row[r];
    ++nv;
  }
  *n_valid = nv;
  return nv ? total / nv : 0.0;
}

// gx (R, C) += g / n_valid * (softmax(x[r]) - onehot(t[r])) for non-ignored rows.
static void cross_entropy_backward(float g, const float* x, const int64_t* t, const float* lse,
                                   int64_t R, int64_t C, int64_t ignore, int64_t n_valid,
                                   float* gx) {
  if (!n_valid) return;
  const float s = g / static_cast<float>(n_valid);
  M2C_PARALLEL_FOR_IF(R * C >= kParallelElems)
  for (int64_t r = 0; r < R; ++r) {
    if (t[r] == ignore) continue;
    const float* xr = x + r * C;
    float* dr = gx + r * C;
    for (int64_t j = 0; j < C; ++j) dr[j] += s * std::exp(xr[j] - lse[r]);
    dr[t[r]] -= s;
  }
}

Var cross_entropy(const Var& logits, const IndexTensor& target, int64_t ignore_index) {
  M2C_CHECK(logits.defined() && logits.ndim() >= 1 && target.defined(),
            "cross_entropy: undefined input");
  const int64_t C = last_dim(logits.shape());
  const int64_t R = C ? logits.numel() / C : 0;
  M2C_CHECK(target.numel() == R, "cross_entropy: logits ", logits.shape().str(),
            " need one target per row, got target ", target.shape().str());
  const int64_t* t = target.data();
  for (int64_t r = 0; r < R; ++r)
    M2C_CHECK(t[r] == ignore_index || (t[r] >= 0 && t[r] < C), "cross_entropy: target ", t[r],
              " at row ", r, " out of range [0, ", C, ") (ignore_index ", ignore_index, ")");
  auto lse = std::make_shared<std::vector<float>>(R);
  int64_t n_valid = 0;
  const Tensor x = logits.data();
  const double loss = cross_entropy_forward(x.data(), t, R, C, ignore_index, lse->data(), &n_valid);
  IndexTensor tt = target;
  return autograd::make_result(
      Tensor::scalar(static_cast<float>(loss)), "cross_entropy", {logits},
      [x, tt, lse, R, C, ignore_index, n_valid](const Tensor& g, std::span<const Var> in) {
        cross_entropy_backward(g.data()[0], x.data(), tt.data(), lse->data(), R, C, ignore_index,
                               n_valid, gptr(in[0]));
      });
}

namespace {

// Mean of |a-b| (l1) or (a-b)^2 over n elements, in fixed chunks combined in order.
double pointwise_loss(const float* a, const float* b, int64_t n, bool l1) {
  constexpr int64_t kChunk = 1 << 14;
  const int64_t nc = (n + kChunk - 1) / kChunk;
  std::vector<double> part(nc, 0.0);
  M2C_PARALLEL_FOR_IF(n >= kParallelElems)
  for (int64_t c = 0; c < nc; ++c) {
    double s = 0;
    for (int64_t i = c * kChunk; i < std::min(n, (c + 1) * kChunk); ++i) {
      const double d = static_cast<double>(a[i]) - b[i];
      s += l1 ? std::fabs(d) : d * d;
    }
    part[c] = s;
  }
  double s = 0;
  for (double p : part) s += p;
  return n ? s / n : 0.0;
}

Var pointwise(const Var& a, const Var& b, bool l1, const char* name) {
  M2C_CHECK(a.defined() && b.defined(), name, ": undefined input");
  tensor::check_same_shape(a.shape(), b.shape(), name);
  const Tensor ta = a.data(), tb = b.data();
  const int64_t n = a.numel();
  const double loss = pointwise_loss(ta.data(), tb.data(), n, l1);
  return autograd::make_result(Tensor::scalar(static_cast<float>(loss)), name, {a, b},
                               [ta, tb, n, l1](const Tensor& g, std::span<const Var> in) {
                                 const float s = n ? g.data()[0] / static_cast<float>(n) : 0.f;
                                 const float* x = ta.data();
                                 const float* y = tb.data();
                                 // d/da = s * sign(a-b) (l1) or 2 s (a-b) (mse); d/db = -d/da.
                                 for (int k = 0; k < 2; ++k) {
                                   if (!in[k].requires_grad()) continue;
                                   float* gx = gptr(in[k]);
                                   const float sk = k == 0 ? s : -s;
                                   M2C_PARALLEL_FOR_IF(n >= kParallelElems)
                                   for (int64_t i = 0; i < n; ++i) {
                                     const float d = x[i] - y[i];
                                     gx[i] += l1 ? sk * static_cast<float>((d > 0.f) - (d < 0.f))
                                                 : 2.f * sk * d;
                                   }
                                 }
                               });
}

}  // namespace

Var l1_loss(const Var& a, const Var& b) { return pointwise(a, b, true, "l1_loss"); }
Var mse_loss(const Var& a, const Var& b) { return pointwise(a, b, false, "mse_loss"); }

}  // namespace m2c::ops
