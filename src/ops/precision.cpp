// The ops' compute precision (a per-thread setting read at forward time), the per-step bf16
// copies of the weights, and the bf16 copies of saved activations (ops::saved_bf16()).
#include <algorithm>
#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

#include "m2c/ops/ops.h"
#include "ops_internal.h"

namespace m2c::ops {

namespace {
thread_local tensor::Precision t_precision = tensor::Precision::fp32;
thread_local Bf16WeightCache* t_cache = nullptr;
thread_local bool t_saved_bf16 = true;
thread_local SavedBf16Stats t_saved_stats;

// The bf16 copies of saved activations made on this thread, by source buffer, so the ops that
// consume one value (the query, key and value projections of one LayerNorm output) share one
// copy. Weak both ways: an entry keeps neither its source nor its copy alive. One whose source
// or copy died is stale (the address may since belong to another buffer); stale entries are
// swept whenever the map has doubled since the last sweep.
struct CopyEntry {
  std::weak_ptr<tensor::Storage> source;
  int64_t offset = 0, numel = 0;
  std::weak_ptr<const Tensor> copy;
};
struct CopyMap {
  std::unordered_map<const tensor::Storage*, CopyEntry> by_source;
  size_t sweep_at = 64;
};
thread_local CopyMap t_copies;
}  // namespace

tensor::Precision precision() { return t_precision; }

tensor::Precision precision_from_name(const std::string& name, const std::string& what) {
  if (name == "fp32") return tensor::Precision::fp32;
  M2C_CHECK(name == "bf16", what, " '", name, "': allowed fp32, bf16");
  return tensor::Precision::bf16;
}

PrecisionScope::PrecisionScope(tensor::Precision p) : prev_(t_precision) { t_precision = p; }
PrecisionScope::~PrecisionScope() { t_precision = prev_; }

bool saved_bf16() { return t_saved_bf16; }
SavedBf16Scope::SavedBf16Scope(bool on) : prev_(t_saved_bf16) { t_saved_bf16 = on; }
SavedBf16Scope::~SavedBf16Scope() { t_saved_bf16 = prev_; }
SavedBf16Stats saved_bf16_stats() { return t_saved_stats; }
SavedBf16Stats& detail::saved_bf16_counts() { return t_saved_stats; }

struct Bf16WeightCache::Impl {
  struct Entry {
    Tensor source;  // keeps the buffer alive: no other tensor can take its address
    std::shared_ptr<const Tensor> h;  // its bf16 copy
  };
  std::unordered_map<const float*, Entry> by_ptr;
};

Bf16WeightCache::Bf16WeightCache() : impl_(new Impl) {
  M2C_CHECK(t_cache == nullptr, "Bf16WeightCache: one is already alive on this thread");
  t_cache = this;
}

Bf16WeightCache::~Bf16WeightCache() {
  t_cache = nullptr;
  delete impl_;
}

struct Bf16WeightAccess {
  static detail::WeightOperand get(Bf16WeightCache& c, const Tensor& w) {
    auto& e = c.impl_->by_ptr[w.data()];
    if (!e.h || e.source.numel() != w.numel()) {
      e = {w, detail::bf16_copy(w.data(), w.numel())};
      ++c.conversions_;
      c.bytes_ += 2 * w.numel();
    }
    return {w.data(), e.h};
  }
};

namespace detail {

// Uninitialised from the tensor pool: the next step reuses the blocks this one frees (a fresh
// zero-filled buffer per weight and step cost a memset and page faults).
std::shared_ptr<const Tensor> bf16_copy(const float* x, int64_t n) {
  auto c = std::make_shared<Tensor>(bf16_storage(n));
  tensor::to_bf16_as_packed(x, bf16_values(*c), n);
  return c;
}

WeightOperand weight_operand(const Tensor& w, tensor::Precision p) {
  if (p != tensor::Precision::bf16 || t_cache == nullptr || !tensor::bf16_gemm_available())
    return {w.data(), nullptr};
  return Bf16WeightAccess::get(*t_cache, w);
}

bool saved_bf16_active(tensor::Precision p) {
  return p == tensor::Precision::bf16 && t_saved_bf16 && tensor::bf16_gemm_available();
}

SavedOperand save_operand(const Var& x, tensor::Precision p) {
  const Tensor& t = x.data();
  // A recorded op result whose buffer only its Var holds: that buffer dies with the caller's
  // last handle, so the copy replaces it. Anything else (a leaf, a buffer that another closure
  // or view holds) stays alive anyway, and a copy would only add to it.
  if (!saved_bf16_active(p) || !autograd::grad_enabled() || x.is_leaf() || t.numel() == 0 ||
      t.storage().use_count() != 1)
    return {t, nullptr};
  auto& m = t_copies.by_source;
  if (m.size() >= t_copies.sweep_at) {
    std::erase_if(m, [](const auto& kv) { return kv.second.source.expired() || kv.second.copy.expired(); });
    t_copies.sweep_at = std::max<size_t>(64, 2 * m.size());
  }
  CopyEntry& e = m[t.storage().get()];
  std::shared_ptr<const Tensor> h = e.copy.lock();
  // An op result is not written after its op returned (its consumers' closures rely on that),
  // so a live copy of the same live buffer still holds its values.
  if (!h || e.source.lock() != t.storage() || e.offset != t.offset() || e.numel != t.numel()) {
    h = bf16_copy(t.data(), t.numel());
    e = {t.storage(), t.offset(), t.numel(), h};
    ++t_saved_stats.copies;
    t_saved_stats.bytes += 2 * t.numel();
  }
  return {Tensor(), std::move(h)};
}

}  // namespace detail

}  // namespace m2c::ops
