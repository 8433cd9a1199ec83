// The ops' compute precision (a per-thread setting read at forward time) and the per-step bf16
// copies of the weights.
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
}  // namespace

tensor::Precision precision() { return t_precision; }

tensor::Precision precision_from_name(const std::string& name, const std::string& what) {
  if (name == "fp32") return tensor::Precision::fp32;
  M2C_CHECK(name == "bf16", what, " '", name, "': allowed fp32, bf16");
  return tensor::Precision::bf16;
}

PrecisionScope::PrecisionScope(tensor::Precision p) : prev_(t_precision) { t_precision = p; }
PrecisionScope::~PrecisionScope() { t_precision = prev_; }

struct Bf16WeightCache::Impl {
  struct Entry {
    Tensor source;  // keeps the buffer alive: no other tensor can take its address
    std::shared_ptr<const std::vector<uint16_t>> h;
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
    if (!e.h || static_cast<int64_t>(e.h->size()) != w.numel()) {
      auto h = std::make_shared<std::vector<uint16_t>>(static_cast<size_t>(w.numel()));
      tensor::to_bf16(w.data(), h->data(), w.numel());
      e = {w, std::move(h)};
      ++c.conversions_;
      c.bytes_ += 2 * w.numel();
    }
    return {w.data(), e.h};
  }
};

namespace detail {

WeightOperand weight_operand(const Tensor& w, tensor::Precision p) {
  if (p != tensor::Precision::bf16 || t_cache == nullptr || !tensor::bf16_gemm_available())
    return {w.data(), nullptr};
  return Bf16WeightAccess::get(*t_cache, w);
}

}  // namespace detail

}  // namespace m2c::ops
