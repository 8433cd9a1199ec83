// Broadcasting element-wise binary ops: add, sub, mul, div (numpy rules). The backward of an
// input that was broadcast reduce-sums the gradient back to the input's shape (sum_to_input).
#include <cmath>

#include "m2c/ops/ops.h"
#include "ops_internal.h"

namespace m2c::ops {

namespace detail {

Shape broadcast_shapes(const Shape& a, const Shape& b, const char* op) {
  const int n = std::max(a.size(), b.size());
  Shape out;
  for (int i = 0; i < n; ++i) {
    const int ia = i - (n - a.size()), ib = i - (n - b.size());
    const int64_t da = ia >= 0 ? a[ia] : 1, db = ib >= 0 ? b[ib] : 1;
    M2C_CHECK(da == db || da == 1 || db == 1, op, ": shapes ", a.str(), " and ", b.str(),
              " do not broadcast");
    out.push_back(da == 1 ? db : da);
  }
  return out;
}

void make_bcast_maps(const Shape& out, const Shape& a, const Shape& b, BcastMap* ma, BcastMap* mb) {
  const int n = out.size();
  std::vector<int64_t> da(n, 1), db(n, 1);
  for (int i = 0; i < a.size(); ++i) da[n - a.size() + i] = a[i];
  for (int i = 0; i < b.size(); ++i) db[n - b.size() + i] = b[i];
  // Trailing dims with one broadcast pattern form the contiguous inner block.
  int split = n;  // dims [split, n) are inner
  int pa = -1, pb = -1;
  while (split > 0) {
    const int d = split - 1;
    if (out[d] == 1) {
      --split;
      continue;
    }
    const int fa = da[d] == out[d], fb = db[d] == out[d];
    if (pa < 0) {
      pa = fa;
      pb = fb;
    } else if (fa != pa || fb != pb) {
      break;
    }
    --split;
  }
  int64_t inner = 1;
  for (int d = split; d < n; ++d) inner *= out[d];
  const int64_t rows = inner ? out.numel() / inner : 0;
  auto fill = [&](const std::vector<int64_t>& din, int full_pattern, BcastMap* m) {
    m->rows = rows;
    m->inner = inner;
    m->stride = full_pattern == 0 ? 0 : 1;
    // Contiguous strides of the input (aligned to n dims), 0 where broadcast.
    std::vector<int64_t> st(n, 0);
    int64_t s = 1;
    for (int d = n - 1; d >= 0; --d) {
      st[d] = din[d] == out[d] && out[d] != 1 ? s : 0;
      s *= din[d];
    }
    m->row_off.assign(rows, 0);
    for (int64_t r = 0; r < rows; ++r) {
      int64_t rem = r, off = 0;
      for (int d = split - 1; d >= 0; --d) {
        const int64_t idx = rem % out[d];
        rem /= out[d];
        off += idx * st[d];
      }
      m->row_off[r] = off;
    }
  };
  fill(da, pa < 0 ? 1 : pa, ma);
  fill(db, pb < 0 ? 1 : pb, mb);
}

// (An input of the output's shape goes through sum_to_grad's add_to_grad instead.)
void sum_to_input(const float* g, const BcastMap& m, float* dst) {
  const int64_t rows = m.rows, inner = m.inner;
  for (int64_t r = 0; r < rows; ++r) {
    const float* gr = g + r * inner;
    float* d = dst + m.row_off[r];
    if (m.stride == 1) {
      for (int64_t i = 0; i < inner; ++i) d[i] += gr[i];
    } else {
      float s = 0.f;
      for (int64_t i = 0; i < inner; ++i) s += gr[i];
      d[0] += s;
    }
  }
}

}  // namespace detail

namespace {

using namespace detail;

// v's grad += g reduced to v's shape; an input of the output's shape takes g itself, written
// where v's grad is fresh (add_to_grad), so it is neither zero-filled nor read.
void sum_to_grad(const float* g, const BcastMap& m, const Var& v) {
  if (m.stride == 1 && m.rows == 1)
    add_to_grad(autograd::grad_slot(v), m.inner, [g](int64_t i) { return g[i]; });
  else
    sum_to_input(g, m, gptr(v));
}

enum class BinOp { kAdd, kSub, kMul, kDiv };

inline float apply(BinOp op, float x, float y) {
  switch (op) {
    case BinOp::kAdd:
      return x + y;
    case BinOp::kSub:
      return x - y;
    case BinOp::kMul:
      return x * y;
    case BinOp::kDiv:
      return x / y;
  }
  return 0.f;
}

// out (broadcast shape) = op(a, b).
template <BinOp OP>
void binary_forward(const float* a, const BcastMap& ma, const float* b, const BcastMap& mb,
                    float* out) {
  const int64_t rows = ma.rows, inner = ma.inner;
  if (rows == 1 && ma.stride == 1 && mb.stride == 1) {
    M2C_PARALLEL_FOR_IF(inner >= kParallelElems)
    for (int64_t i = 0; i < inner; ++i) out[i] = apply(OP, a[i], b[i]);
    return;
  }
  M2C_PARALLEL_FOR_IF(rows * inner >= kParallelElems)
  for (int64_t r = 0; r < rows; ++r) {
    const float* ar = a + ma.row_off[r];
    const float* br = b + mb.row_off[r];
    float* o = out + r * inner;
    if (ma.stride && mb.stride) {
      for (int64_t i = 0; i < inner; ++i) o[i] = apply(OP, ar[i], br[i]);
    } else if (ma.stride) {
      const float y = br[0];
      for (int64_t i = 0; i < inner; ++i) o[i] = apply(OP, ar[i], y);
    } else if (mb.stride) {
      const float x = ar[0];
      for (int64_t i = 0; i < inner; ++i) o[i] = apply(OP, x, br[i]);
    } else {
      const float v = apply(OP, ar[0], br[0]);
      for (int64_t i = 0; i < inner; ++i) o[i] = v;
    }
  }
}

// Expands x (input shape, map m) to the output shape: out[r, i] = x[row_off[r] + i stride].
void expand(const float* x, const BcastMap& m, float* out) {
  M2C_PARALLEL_FOR_IF(m.rows * m.inner >= kParallelElems)
  for (int64_t r = 0; r < m.rows; ++r) {
    const float* xr = x + m.row_off[r];
    float* o = out + r * m.inner;
    for (int64_t i = 0; i < m.inner; ++i) o[i] = xr[i * m.stride];
  }
}

template <BinOp OP>
Var binary(const Var& a, const Var& b, const char* name) {
  M2C_CHECK(a.defined() && b.defined(), name, ": undefined input");
  const Shape out_shape = broadcast_shapes(a.shape(), b.shape(), name);
  auto ma = std::make_shared<BcastMap>(), mb = std::make_shared<BcastMap>();
  make_bcast_maps(out_shape, a.shape(), b.shape(), ma.get(), mb.get());
  Tensor out = Tensor::empty(out_shape);
  binary_forward<OP>(a.data().data(), *ma, b.data().data(), *mb, out.data());
  Tensor ta, tb;
  if (OP == BinOp::kMul || OP == BinOp::kDiv) {
    ta = a.data();
    tb = b.data();
  }
  return autograd::make_result(
      out, name, {a, b}, [ma, mb, ta, tb, out_shape](const Tensor& g, std::span<const Var> in) {
        const int64_t n = out_shape.numel();
        const float* gp = g.data();
        for (int s = 0; s < 2; ++s) {
          if (!in[s].requires_grad()) continue;
          const BcastMap& m = s == 0 ? *ma : *mb;
          if (OP == BinOp::kAdd || (OP == BinOp::kSub && s == 0)) {
            sum_to_grad(gp, m, in[s]);
            continue;
          }
          // Local gradient times g, in the output shape, then reduced to the input.
          Tensor tmp = Tensor::empty(out_shape);
          float* t = tmp.data();
          if (OP == BinOp::kSub) {
            M2C_PARALLEL_FOR_IF(n >= kParallelElems)
            for (int64_t i = 0; i < n; ++i) t[i] = -gp[i];
          } else {
            Tensor eb = Tensor::empty(out_shape);
            expand(tb.data(), *mb, eb.data());
            const float* y = eb.data();
            if (OP == BinOp::kMul && s == 0) {
              M2C_PARALLEL_FOR_IF(n >= kParallelElems)
              for (int64_t i = 0; i < n; ++i) t[i] = gp[i] * y[i];
            } else if (OP == BinOp::kDiv && s == 0) {
              M2C_PARALLEL_FOR_IF(n >= kParallelElems)
              for (int64_t i = 0; i < n; ++i) t[i] = gp[i] / y[i];
            } else {
              Tensor ea = Tensor::empty(out_shape);
              expand(ta.data(), *ma, ea.data());
              const float* x = ea.data();
              if (OP == BinOp::kMul) {
                M2C_PARALLEL_FOR_IF(n >= kParallelElems)
                for (int64_t i = 0; i < n; ++i) t[i] = gp[i] * x[i];
              } else {
                M2C_PARALLEL_FOR_IF(n >= kParallelElems)
                for (int64_t i = 0; i < n; ++i) t[i] = -gp[i] * x[i] / (y[i] * y[i]);
              }
            }
          }
          sum_to_grad(t, m, in[s]);
        }
      });
}

}  // namespace

Var add(const Var& a, const Var& b) { return binary<BinOp::kAdd>(a, b, "add"); }
Var sub(const Var& a, const Var& b) { return binary<BinOp::kSub>(a, b, "sub"); }
Var mul(const Var& a, const Var& b) { return binary<BinOp::kMul>(a, b, "mul"); }
Var div(const Var& a, const Var& b) { return binary<BinOp::kDiv>(a, b, "div"); }

}  // namespace m2c::ops
