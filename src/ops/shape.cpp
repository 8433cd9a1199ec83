// Shape ops: reshape (a view), concat, slice, permute / transpose and constant pad along one
// axis. All but reshape copy; every backward is the matching gather/scatter of the gradient.
#include <cstring>

#include "m2c/ops/ops.h"
#include "ops_internal.h"

namespace m2c::ops {

using namespace detail;

Var reshape(const Var& a, const Shape& shape) {
  M2C_CHECK(a.defined(), "reshape: undefined input");
  Tensor out = a.data().reshape(shape);
  return autograd::make_result(out, "reshape", {a}, [](const Tensor& g, std::span<const Var> in) {
    float* gx = gptr(in[0]);
    const float* gp = g.data();
    const int64_t n = g.numel();
    M2C_PARALLEL_FOR_IF(n >= kParallelElems)
    for (int64_t i = 0; i < n; ++i) gx[i] += gp[i];
  });
}

Var concat(const std::vector<Var>& xs, int axis) {
  M2C_CHECK(!xs.empty(), "concat: no inputs");
  for (const Var& x : xs) M2C_CHECK(x.defined(), "concat: undefined input");
  const Shape& s0 = xs[0].shape();
  const int ax = s0.axis(axis, "concat");
  std::vector<int64_t> ns;
  int64_t total = 0;
  for (const Var& x : xs) {
    const Shape& s = x.shape();
    bool ok = s.size() == s0.size();
    for (int d = 0; ok && d < s.size(); ++d) ok = d == ax || s[d] == s0[d];
    M2C_CHECK(ok, "concat: shapes ", s0.str(), " and ", s.str(), " differ outside axis ", axis);
    ns.push_back(s[ax]);
    total += s[ax];
  }
  Shape out_shape = s0;
  out_shape[ax] = total;
  const AxisSplit sp = split_axis(out_shape, ax);
  Tensor out = Tensor::empty(out_shape);
  // out (outer, total, inner): input i fills columns [off_i, off_i + n_i) of each outer row.
  const int64_t row = total * sp.inner;
  int64_t off = 0;
  for (size_t i = 0; i < xs.size(); ++i) {
    const float* src = xs[i].data().data();
    const int64_t len = ns[i] * sp.inner;
    float* dst = out.data() + off;
    M2C_PARALLEL_FOR_IF(sp.outer * len >= kParallelElems)
    for (int64_t o = 0; o < sp.outer; ++o)
      if (len) std::memcpy(dst + o * row, src + o * len, sizeof(float) * len);
    off += len;
  }
  return autograd::make_result(out, "concat", xs,
                               [ns, sp, row](const Tensor& g, std::span<const Var> in) {
                                 int64_t off = 0;
                                 for (size_t i = 0; i < in.size(); ++i) {
                                   const int64_t len = ns[i] * sp.inner;
                                   if (in[i].requires_grad()) {
                                     float* gx = gptr(in[i]);
                                     const float* gp = g.data() + off;
                                     M2C_PARALLEL_FOR_IF(sp.outer * len >= kParallelElems)
                                     for (int64_t o = 0; o < sp.outer; ++o)
                                       for (int64_t j = 0; j < len; ++j)
                                         gx[o * len + j] += gp[o * row + j];
                                   }
                                   off += len;
                                 }
                               });
}

Var slice(const Var& a, int axis, int64_t begin, int64_t end) {
  M2C_CHECK(a.defined(), "slice: undefined input");
  const int ax = a.shape().axis(axis, "slice");
  const AxisSplit sp = split_axis(a.shape(), ax);
  M2C_CHECK(0 <= begin && begin <= end && end <= sp.n, "slice: range [", begin, ", ", end,
            ") out of bounds for axis ", axis, " of ", a.shape().str());
  Shape out_shape = a.shape();
  out_shape[ax] = end - begin;
  Tensor out = Tensor::empty(out_shape);
  const int64_t len = (end - begin) * sp.inner, row = sp.n * sp.inner, off = begin * sp.inner;
  const float* src = a.data().data();
  float* dst = out.data();
  M2C_PARALLEL_FOR_IF(sp.outer * len >= kParallelElems)
  for (int64_t o = 0; o < sp.outer; ++o)
    if (len) std::memcpy(dst + o * len, src + o * row + off, sizeof(float) * len);
  return autograd::make_result(out, "slice", {a},
                               [sp, len, row, off](const Tensor& g, std::span<const Var> in) {
                                 float* gx = gptr(in[0]);
                                 const float* gp = g.data();
                                 M2C_PARALLEL_FOR_IF(sp.outer * len >= kParallelElems)
                                 for (int64_t o = 0; o < sp.outer; ++o)
                                   for (int64_t j = 0; j < len; ++j)
                                     gx[o * row + off + j] += gp[o * len + j];
                               });
}

namespace {

// Out (permuted shape) row r reads the input at in_off[r] with stride inner_stride.
struct PermMap {
  int64_t rows = 1, inner = 1, inner_stride = 1;
  std::vector<int64_t> in_off;
};

PermMap make_perm_map(const Shape& in, const std::vector<int>& perm, Shape* out_shape) {
  const int n = in.size();
  std::vector<int64_t> st(n, 1);
  for (int d = n - 2; d >= 0; --d) st[d] = st[d + 1] * in[d + 1];
  Shape out;
  for (int d = 0; d < n; ++d) out.push_back(in[perm[d]]);
  *out_shape = out;
  PermMap m;
  m.inner = n ? out[n - 1] : 1;
  m.inner_stride = n ? st[perm[n - 1]] : 1;
  m.rows = m.inner ? out.numel() / m.inner : 0;
  m.in_off.assign(m.rows, 0);
  for (int64_t r = 0; r < m.rows; ++r) {
    int64_t rem = r, off = 0;
    for (int d = n - 2; d >= 0; --d) {
      off += (rem % out[d]) * st[perm[d]];
      rem /= out[d];
    }
    m.in_off[r] = off;
  }
  return m;
}

}  // namespace

Var permute(const Var& a, const std::vector<int>& perm) {
  M2C_CHECK(a.defined(), "permute: undefined input");
  const int n = a.ndim();
  std::vector<int> p(perm);
  bool ok = static_cast<int>(p.size()) == n;
  std::vector<int> seen(n, 0);
  for (int& d : p) {
    if (d < 0) d += n;
    ok = ok && d >= 0 && d < n && !seen[d]++;
  }
  M2C_CHECK(ok, "permute: bad permutation for shape ", a.shape().str());
  Shape out_shape;
  auto m = std::make_shared<PermMap>(make_perm_map(a.shape(), p, &out_shape));
  Tensor out = Tensor::empty(out_shape);
  const float* x = a.data().data();
  float* y = out.data();
  M2C_PARALLEL_FOR_IF(m->rows * m->inner >= kParallelElems)
  for (int64_t r = 0; r < m->rows; ++r) {
    const float* xr = x + m->in_off[r];
    float* yr = y + r * m->inner;
    for (int64_t i = 0; i < m->inner; ++i) yr[i] = xr[i * m->inner_stride];
  }
  // The map is a bijection, so the scatter below writes each input element once.
  return autograd::make_result(out, "permute", {a}, [m](const Tensor& g, std::span<const Var> in) {
    float* gx = gptr(in[0]);
    const float* gp = g.data();
    M2C_PARALLEL_FOR_IF(m->rows * m->inner >= kParallelElems)
    for (int64_t r = 0; r < m->rows; ++r) {
      float* dr = gx + m->in_off[r];
      const float* gr = gp + r * m->inner;
      for (int64_t i = 0; i < m->inner; ++i) dr[i * m->inner_stride] += gr[i];
    }
  });
}

Var transpose(const Var& a, int d0, int d1) {
  M2C_CHECK(a.defined(), "transpose: undefined input");
  const int a0 = a.shape().axis(d0, "transpose"), a1 = a.shape().axis(d1, "transpose");
  std::vector<int> p(a.ndim());
  for (int i = 0; i < a.ndim(); ++i) p[i] = i;
  std::swap(p[a0], p[a1]);
  return permute(a, p);
}

Var pad(const Var& a, int axis, int64_t before, int64_t after, float value) {
  M2C_CHECK(a.defined(), "pad: undefined input");
  M2C_CHECK(before >= 0 && after >= 0, "pad: negative padding ", before, ", ", after);
  const int ax = a.shape().axis(axis, "pad");
  const AxisSplit sp = split_axis(a.shape(), ax);
  Shape out_shape = a.shape();
  out_shape[ax] = sp.n + before + after;
  Tensor out = Tensor::full(out_shape, value);
  const int64_t len = sp.n * sp.inner, row = out_shape[ax] * sp.inner, off = before * sp.inner;
  const float* src = a.data().data();
  float* dst = out.data();
  M2C_PARALLEL_FOR_IF(sp.outer * len >= kParallelElems)
  for (int64_t o = 0; o < sp.outer; ++o)
    if (len) std::memcpy(dst + o * row + off, src + o * len, sizeof(float) * len);
  return autograd::make_result(out, "pad", {a},
                               [sp, len, row, off](const Tensor& g, std::span<const Var> in) {
                                 float* gx = gptr(in[0]);
                                 const float* gp = g.data();
                                 M2C_PARALLEL_FOR_IF(sp.outer * len >= kParallelElems)
                                 for (int64_t o = 0; o < sp.outer; ++o)
                                   for (int64_t j = 0; j < len; ++j)
                                     gx[o * len + j] += gp[o * row + off + j];
                               });
}

}  // namespace m2c::ops
