// Private to src/audio: a small thread-safe cache of immutable per-configuration setup objects
// (filterbanks, windows, CQT bases), so repeated extractions do not rebuild them. Values are
// built outside the lock by a pure function of the key, so a cached value has exactly the bits a
// fresh build would have; the `capacity` most recently used keys are kept.
#pragma once

#include <cstddef>
#include <list>
#include <memory>
#include <mutex>
#include <utility>

namespace m2c::audio::detail {

template <class Key, class Value>
class SetupCache {
 public:
  explicit SetupCache(size_t capacity) : capacity_(capacity) {}

  // The value of `key`, built by make() (returning a Value) on a miss.
  template <class Make>
  std::shared_ptr<const Value> get(const Key& key, Make&& make) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      for (auto it = entries_.begin(); it != entries_.end(); ++it)
        if (it->first == key) {
          entries_.splice(entries_.begin(), entries_, it);  // most recently used first
          return entries_.front().second;
        }
    }
    std::shared_ptr<const Value> v = std::make_shared<const Value>(make());
    std::lock_guard<std::mutex> lock(mu_);
    for (const auto& e : entries_)
      if (e.first == key) return e.second;  // built meanwhile by another thread (same bits)
    entries_.emplace_front(key, v);
    while (entries_.size() > capacity_) entries_.pop_back();
    return v;
  }

 private:
  size_t capacity_;
  std::mutex mu_;
  std::list<std::pair<Key, std::shared_ptr<const Value>>> entries_;
};

}  // namespace m2c::audio::detail
