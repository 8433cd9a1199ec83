// The storage pool (STYLE C13): a size-bucketed free list of 64-byte aligned blocks. A freed
// Storage goes back to the list of its bucket and is handed to the next request of that bucket,
// so a training step that repeats the same shapes allocates from the system only in step 1.
// Buckets: multiples of 256 B up to 4 KiB, then 8 steps per power of two (<= 12.5% waste).
// Guarded by one mutex (allocation happens outside kernels' inner loops).
#include <cstdlib>
#include <mutex>
#include <unordered_map>
#include <vector>

#include "m2c/base/error.h"
#include "m2c/tensor/tensor.h"

namespace m2c::tensor {

namespace {

struct Pool {
  std::mutex mu;
  std::unordered_map<size_t, std::vector<void*>> free_lists;
  PoolStats stats;
};

Pool& pool() {
  static Pool* p = new Pool;  // never destroyed: Storages may outlive static destructors
  return *p;
}

}  // namespace

size_t pool_bucket_bytes(size_t bytes) {
  if (bytes <= 4096) return bytes <= 256 ? 256 : (bytes + 255) / 256 * 256;
  size_t p = 4096;
  while (p * 2 <= bytes) p *= 2;
  const size_t step = p / 8;
  return (bytes + step - 1) / step * step;
}

Storage::Storage(int64_t n_floats) : capacity_(n_floats) {
  M2C_CHECK(n_floats >= 0, "Storage: negative size ", n_floats);
  bytes_ = pool_bucket_bytes(static_cast<size_t>(n_floats) * sizeof(float));
  Pool& P = pool();
  void* block = nullptr;
  {
    std::lock_guard<std::mutex> lock(P.mu);
    auto it = P.free_lists.find(bytes_);
    if (it != P.free_lists.end() && !it->second.empty()) {
      block = it->second.back();
      it->second.pop_back();
      P.stats.bytes_cached -= static_cast<int64_t>(bytes_);
      ++P.stats.n_reuse;
    }
    P.stats.bytes_in_use += static_cast<int64_t>(bytes_);
    if (P.stats.bytes_in_use > P.stats.peak_bytes_in_use)
      P.stats.peak_bytes_in_use = P.stats.bytes_in_use;
  }
  if (!block) {
    block = std::aligned_alloc(64, bytes_);
    if (!block) {
      std::lock_guard<std::mutex> lock(P.mu);
      P.stats.bytes_in_use -= static_cast<int64_t>(bytes_);
      M2C_FAIL("Storage: out of memory allocating ", bytes_, " bytes");
    }
    std::lock_guard<std::mutex> lock(P.mu);
    ++P.stats.n_alloc;
  }
  data_ = static_cast<float*>(block);
}

Storage::~Storage() {
  Pool& P = pool();
  std::lock_guard<std::mutex> lock(P.mu);
  P.free_lists[bytes_].push_back(data_);
  P.stats.bytes_in_use -= static_cast<int64_t>(bytes_);
  P.stats.bytes_cached += static_cast<int64_t>(bytes_);
}

PoolStats pool_stats() {
  Pool& P = pool();
  std::lock_guard<std::mutex> lock(P.mu);
  return P.stats;
}

void reset_pool_peak() {
  Pool& P = pool();
  std::lock_guard<std::mutex> lock(P.mu);
  P.stats.peak_bytes_in_use = P.stats.bytes_in_use;
}

void release_pool_cache() {
  Pool& P = pool();
  std::lock_guard<std::mutex> lock(P.mu);
  for (auto& [bytes, list] : P.free_lists) {
    for (void* b : list) std::free(b);
    list.clear();
  }
  P.stats.bytes_cached = 0;
}

}  // namespace m2c::tensor
