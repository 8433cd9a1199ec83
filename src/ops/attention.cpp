// Fused multi-head scaled-dot-product attention with an additive mask and optional dropout on the
// weights, plus the mask builders (boolean -> additive, the GPT's 3x3 tiled block-causal mask).
// Heads are read in place from (B, T, C) with row stride C (no permute copies); each (batch,
// head) pair is one task of serial GEMMs, run in parallel (disjoint outputs). The softmax weights
// P are saved in fp32 (under ops::saved_bf16() they are recomputed in the backward instead, and
// q, k and v kept as bf16 copies: they feed only products); dropout masks are regenerated from
// the counter-based key.
#include <algorithm>
#include <cmath>
#include <limits>

#include "m2c/ops/ops.h"
#include "m2c/tensor/gemm.h"
#include "counter_rng.h"
#include "ops_internal.h"

namespace m2c::ops {

using namespace detail;
using tensor::gemm_serial;

namespace {

struct AttnGeom {
  int64_t B, Tq, Tk, C, H, D;
  float scale;  // 1 / sqrt(D)
  float p;      // dropout prob on weights
  uint64_t key;
  bool mask_batched;
  uint64_t counter0 = 0;  // dropout counter of element 0 (a data-parallel shard's global offset)
  tensor::Precision prec = tensor::Precision::fp32;  // of the four products (ops::precision())
};

inline float drop_scale(const AttnGeom& g) { return g.p < 1.f ? 1.f / (1.f - g.p) : 0.f; }

// Pd (Tq, Tk) = dropout(P) for task bh.
void dropped_weights(const float* P, const AttnGeom& g, int64_t bh, float* Pd) {
  const float sc = drop_scale(g);
  const uint64_t base = g.counter0 + static_cast<uint64_t>(bh * g.Tq * g.Tk);
  apply_counter_dropout(P, g.Tq * g.Tk, g.p, sc, g.key, base, Pd, DropStore::kSet);
}

// row (n) = softmax(row + mrow) (mrow may be null); a row whose entries are all -inf gets zeros.
// The scalar form: std::exp and a sum in index order (the fp32 path's bits).
void softmax_row_scalar(float* row, const float* mrow, int64_t n) {
  if (mrow)
    for (int64_t j = 0; j < n; ++j) row[j] += mrow[j];
  float m = -std::numeric_limits<float>::infinity();
  for (int64_t j = 0; j < n; ++j) m = std::max(m, row[j]);
  if (m == -std::numeric_limits<float>::infinity()) {
    for (int64_t j = 0; j < n; ++j) row[j] = 0.f;
    return;
  }
  float s = 0.f;
  for (int64_t j = 0; j < n; ++j) {
    row[j] = std::exp(row[j] - m);
    s += row[j];
  }
  const float inv = 1.f / s;
  for (int64_t j = 0; j < n; ++j) row[j] *= inv;
}

// r (n) = p (r - sum_j r_j p_j): the softmax backward of one row, given its weights p.
void softmax_row_backward_scalar(float* r, const float* p, int64_t n) {
  float s = 0.f;
  for (int64_t j = 0; j < n; ++j) s += r[j] * p[j];
  for (int64_t j = 0; j < n; ++j) r[j] = p[j] * (r[j] - s);
}

#if M2C_MVEC
// The least x whose expf is a normal float (expf(-87.33) = 1.2e-38 = FLT_MIN).
constexpr float kExpNormalMin = -87.33f;

// The same two rows in 16-lane vectors: libmvec's expf and lane-wise sums (a fixed order, so
// deterministic, but not the scalar form's bits), weights below FLT_MIN flushed to 0. Used by the
// bf16 path only, so fp32 keeps its bits; the products around it round to bf16 anyway.
void softmax_row_vec(float* row, const float* mrow, int64_t n) {
  const float ninf = -std::numeric_limits<float>::infinity();
  __m512 vmax = _mm512_set1_ps(ninf);
  for (int64_t j = 0; j < n; j += 16) {
    const __mmask16 k = lanes(n - j);
    __m512 x = _mm512_maskz_loadu_ps(k, row + j);
    if (mrow) {
      x = _mm512_add_ps(x, _mm512_maskz_loadu_ps(k, mrow + j));
      _mm512_mask_storeu_ps(row + j, k, x);
    }
    vmax = _mm512_mask_max_ps(vmax, k, vmax, x);
  }
  const float m = _mm512_reduce_max_ps(vmax);
  if (m == ninf) {
    for (int64_t j = 0; j < n; ++j) row[j] = 0.f;
    return;
  }
  // libmvec's expf takes a slow path (13-30x) for arguments whose result is denormal or 0, as the
  // masked entries' are: those weights (below FLT_MIN, 1.2e-38 of the row's largest) are set to 0.
  const __m512 vm = _mm512_set1_ps(m), lo = _mm512_set1_ps(kExpNormalMin);
  __m512 vs = _mm512_setzero_ps();
  for (int64_t j = 0; j < n; j += 16) {
    const __mmask16 k = lanes(n - j);
    const __m512 x = _mm512_sub_ps(_mm512_maskz_loadu_ps(k, row + j), vm);
    const __mmask16 below = _mm512_cmp_ps_mask(x, lo, _CMP_LT_OQ);  // false for NaN
    const __m512 e = _mm512_maskz_mov_ps(~below, _ZGVeN16v_expf(_mm512_max_ps(lo, x)));  // NaN stays
    _mm512_mask_storeu_ps(row + j, k, e);
    vs = _mm512_mask_add_ps(vs, k, vs, e);
  }
  const __m512 inv = _mm512_set1_ps(1.f / _mm512_reduce_add_ps(vs));
  for (int64_t j = 0; j < n; j += 16) {
    const __mmask16 k = lanes(n - j);
    _mm512_mask_storeu_ps(row + j, k, _mm512_mul_ps(_mm512_maskz_loadu_ps(k, row + j), inv));
  }
}

void softmax_row_backward_vec(float* r, const float* p, int64_t n) {
  __m512 vs = _mm512_setzero_ps();
  for (int64_t j = 0; j < n; j += 16) {
    const __mmask16 k = lanes(n - j);
    vs = _mm512_fmadd_ps(_mm512_maskz_loadu_ps(k, r + j), _mm512_maskz_loadu_ps(k, p + j), vs);
  }
  const __m512 s = _mm512_set1_ps(_mm512_reduce_add_ps(vs));
  for (int64_t j = 0; j < n; j += 16) {
    const __mmask16 k = lanes(n - j);
    const __m512 d = _mm512_sub_ps(_mm512_maskz_loadu_ps(k, r + j), s);
    _mm512_mask_storeu_ps(r + j, k, _mm512_mul_ps(_mm512_maskz_loadu_ps(k, p + j), d));
  }
}
#endif

}  // namespace

void detail::softmax_row(float* row, const float* mrow, int64_t n, tensor::Precision prec) {
#if M2C_MVEC
  if (prec == tensor::Precision::bf16) return softmax_row_vec(row, mrow, n);
#endif
  (void)prec;
  softmax_row_scalar(row, mrow, n);
}

void detail::softmax_row_backward(float* r, const float* p, int64_t n, tensor::Precision prec) {
#if M2C_MVEC
  if (prec == tensor::Precision::bf16) return softmax_row_backward_vec(r, p, n);
#endif
  (void)prec;
  softmax_row_backward_scalar(r, p, n);
}

namespace {

// S (Tq, Tk) = softmax(scale q_bh k_bh^T + mask_b), the weights of task bh (a row whose entries
// are all -inf gets zeros). The backward may call it again for the same bits.
void softmax_weights(tensor::GemmIn q, tensor::GemmIn k, const float* mask, const AttnGeom& g, int64_t bh,
                     float* S) {
  const int64_t b = bh / g.H, h = bh % g.H, TT = g.Tq * g.Tk;
  gemm_serial(false, true, g.Tq, g.Tk, g.D, g.scale, q.at(b * g.Tq * g.C + h * g.D), g.C,
              k.at(b * g.Tk * g.C + h * g.D), g.C, 0.f, S, g.Tk, g.prec);
  const float* mk = mask ? mask + (g.mask_batched ? b * TT : 0) : nullptr;
  for (int64_t i = 0; i < g.Tq; ++i)
    detail::softmax_row(S + i * g.Tk, mk ? mk + i * g.Tk : nullptr, g.Tk, g.prec);
}

// y (B, Tq, C) = attention(q (B, Tq, C), k, v (B, Tk, C)); P (B, H, Tq, Tk) = softmax weights,
// or null: not kept (the backward recomputes them).
void attention_forward(tensor::GemmIn q, tensor::GemmIn k, tensor::GemmIn v, const float* mask,
                       const AttnGeom& g, float* P, float* y) {
  const int64_t TT = g.Tq * g.Tk;
  const int nt = std::max(1, num_threads());
  const int64_t per_thread = (g.p > 0.f ? TT : 0) + (P ? 0 : TT);
  Tensor scratch = Tensor::empty(Shape{nt, std::max<int64_t>(1, per_thread)});
  M2C_PARALLEL_FOR_IF(4.0 * g.B * g.H * TT * g.D >= 4.0e6)
  for (int64_t bh = 0; bh < g.B * g.H; ++bh) {
    const int64_t b = bh / g.H, h = bh % g.H;
    float* own = scratch.data() + thread_index() * per_thread;
    float* S = P ? P + bh * TT : own;
    softmax_weights(q, k, mask, g, bh, S);
    const float* W = S;
    if (g.p > 0.f) {
      float* Pd = own + (P ? 0 : TT);
      dropped_weights(S, g, bh, Pd);
      W = Pd;
    }
    gemm_serial(false, false, g.Tq, g.D, g.Tk, 1.f, W, g.Tk, v.at(b * g.Tk * g.C + h * g.D), g.C, 0.f,
                y + b * g.Tq * g.C + h * g.D, g.C, g.prec);
  }
}

// dq, dk, dv (+=, or = where fresh) from dy (B, Tq, C); any of them may be null. P null: the
// weights recomputed from q, k and mask. Each (batch, head) writes dv, then dq, then dk, in its
// own rows and columns.
void attention_backward(const float* dy, tensor::GemmIn q, tensor::GemmIn k, tensor::GemmIn v,
                        const float* mask, const float* P, const AttnGeom& g, autograd::GradSlot sq,
                        autograd::GradSlot sk, autograd::GradSlot sv) {
  float *dq = sq.data, *dk = sk.data, *dv = sv.data;
  const float bq = sq.fresh ? 0.f : 1.f, bk = sk.fresh ? 0.f : 1.f, bv = sv.fresh ? 0.f : 1.f;
  const int64_t TT = g.Tq * g.Tk;
  const int nt = std::max(1, num_threads());
  const int64_t per_thread = (P ? 2 : 3) * TT;
  Tensor scratch = Tensor::empty(Shape{nt, per_thread});
  const float sc = drop_scale(g);
  M2C_PARALLEL_FOR_IF(4.0 * g.B * g.H * TT * g.D >= 4.0e6)
  for (int64_t bh = 0; bh < g.B * g.H; ++bh) {
    const int64_t b = bh / g.H, h = bh % g.H;
    const int64_t qo = b * g.Tq * g.C + h * g.D, ko = b * g.Tk * g.C + h * g.D;
    float* dS = scratch.data() + thread_index() * per_thread;
    float* Pd = dS + TT;
    const float* Pb = P ? P + bh * TT : dS + 2 * TT;
    if (!P) softmax_weights(q, k, mask, g, bh, dS + 2 * TT);
    const float* W = Pb;
    if (g.p > 0.f) {
      dropped_weights(Pb, g, bh, Pd);
      W = Pd;
    }
    if (dv)
      gemm_serial(true, false, g.Tk, g.D, g.Tq, 1.f, W, g.Tk, dy + qo, g.C, bv, dv + ko, g.C, g.prec);
    if (!dq && !dk) continue;
    // dW (Tq, Tk) = dy_bh @ v_bh^T, then through dropout and softmax.
    gemm_serial(false, true, g.Tq, g.Tk, g.D, 1.f, dy + qo, g.C, v.at(ko), g.C, 0.f, dS, g.Tk, g.prec);
    if (g.p > 0.f) {
      apply_counter_dropout(dS, TT, g.p, sc, g.key, g.counter0 + static_cast<uint64_t>(bh * TT), dS,
                            DropStore::kSet);
    }
    for (int64_t i = 0; i < g.Tq; ++i) detail::softmax_row_backward(dS + i * g.Tk, Pb + i * g.Tk, g.Tk, g.prec);
    if (dq)
      gemm_serial(false, false, g.Tq, g.D, g.Tk, g.scale, dS, g.Tk, k.at(ko), g.C, bq, dq + qo, g.C,
                  g.prec);
    if (dk)
      gemm_serial(true, false, g.Tk, g.D, g.Tq, g.scale, dS, g.Tk, q.at(qo), g.C, bk, dk + ko, g.C,
                  g.prec);
  }
}

}  // namespace

Var attention(const Var& q, const Var& k, const Var& v, const Tensor& mask, AttentionParams p) {
  M2C_CHECK(q.defined() && k.defined() && v.defined(), "attention: undefined input");
  M2C_CHECK(q.ndim() == 3 && k.ndim() == 3 && v.ndim() == 3,
            "attention: q, k, v must be (B, T, C),"
            " got ",
            q.shape().str(), ", ", k.shape().str(), ", ", v.shape().str());
  M2C_CHECK(k.shape() == v.shape(), "attention: k ", k.shape().str(), " and v ", v.shape().str(),
            " differ");
  M2C_CHECK(q.dim(0) == k.dim(0) && q.dim(2) == k.dim(2), "attention: q ", q.shape().str(),
            " and k ", k.shape().str(), " differ in batch or channels");
  M2C_CHECK(p.n_head >= 1 && q.dim(2) % p.n_head == 0, "attention: channels ", q.dim(2),
            " not divisible by n_head ", p.n_head);
  M2C_CHECK(p.dropout_p >= 0.f && p.dropout_p < 1.f, "attention: dropout_p must be in [0, 1), got ",
            p.dropout_p);
  AttnGeom g{q.dim(0), q.dim(1),    k.dim(1),      q.dim(2), p.n_head, q.dim(2) / p.n_head,
             0.f,      p.dropout_p, p.dropout_key, false};
  g.scale = 1.f / std::sqrt(static_cast<float>(g.D));
  g.counter0 = p.dropout_counter0;
  g.prec = precision();
  if (mask.defined()) {
    const Shape m2{g.Tq, g.Tk}, m3{g.B, g.Tq, g.Tk};
    M2C_CHECK(mask.shape() == m2 || mask.shape() == m3, "attention: mask ", mask.shape().str(),
              " must be ", m2.str(), " or ", m3.str());
    g.mask_batched = mask.shape() == m3;
  }
  const SavedOperand sq = save_operand(q, g.prec), sk = save_operand(k, g.prec),
                     sv = save_operand(v, g.prec);
  // Under saved_bf16() the weights P (fp32, B H Tq Tk) are not kept but recomputed in the
  // backward from the saved q, k and the mask: the same product of the same values, so the same
  // bits, for one more QK^T per head.
  Tensor P = saved_bf16_active(g.prec) ? Tensor() : Tensor::empty(Shape{g.B, g.H, g.Tq, g.Tk});
  Tensor y = Tensor::empty(q.shape());
  attention_forward(sq.in(), sk.in(), sv.in(), mask.defined() ? mask.data() : nullptr, g, P.data(),
                    y.data());
  return autograd::make_result(
      y, "attention", {q, k, v}, [sq, sk, sv, P, mask, g](const Tensor& gy, std::span<const Var> in) {
        // In the order of the writes (v, q, k): where two are one Var, only the first is fresh.
        const autograd::GradSlot dv = in[2].requires_grad() ? autograd::grad_slot(in[2]) : autograd::GradSlot{};
        const autograd::GradSlot dq = in[0].requires_grad() ? autograd::grad_slot(in[0]) : autograd::GradSlot{};
        const autograd::GradSlot dk = in[1].requires_grad() ? autograd::grad_slot(in[1]) : autograd::GradSlot{};
        attention_backward(gy.data(), sq.in(), sk.in(), sv.in(), mask.defined() ? mask.data() : nullptr,
                           P.data(), g, dq, dk, dv);
      });
}

Tensor mask_from_bool(const std::vector<uint8_t>& allowed, int64_t tq, int64_t tk) {
  M2C_CHECK(static_cast<int64_t>(allowed.size()) == tq * tk, "mask_from_bool: ", allowed.size(),
            " entries for a (", tq, ", ", tk, ") mask");
  Tensor m = Tensor::empty(Shape{tq, tk});
  for (int64_t i = 0; i < tq * tk; ++i)
    m.data()[i] = allowed[i] ? 0.f : -std::numeric_limits<float>::infinity();
  return m;
}

Tensor block_causal_mask(int64_t t, int64_t streams) {
  M2C_CHECK(t >= 1 && streams >= 1, "block_causal_mask: bad t ", t, " or streams ", streams);
  const int64_t T = t * streams;
  std::vector<uint8_t> allowed(T * T);
  for (int64_t i = 0; i < T; ++i)
    for (int64_t j = 0; j < T; ++j) allowed[i * T + j] = (j % t) <= (i % t);
  return mask_from_bool(allowed, T, T);
}

}  // namespace m2c::ops
