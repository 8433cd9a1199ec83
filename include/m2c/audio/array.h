// Plain 2-D row-major arrays for the audio layer (no autograd). Spectrogram-like arrays are
// stored frames-major: row = frame t, column = bin/band k, matching the reference JSON layout.
#pragma once

#include <complex>
#include <cstdint>
#include <memory>
#include <new>
#include <type_traits>
#include <utility>
#include <vector>

namespace m2c::audio {

// std::allocator that default-initialises (no zero fill for arithmetic types) on resize, so a
// large output that parallel loops write completely is not first zeroed and page-faulted by one
// thread. Explicit fill values (vector(n, x), resize(n, x), assign) behave as usual.
template <class T>
struct DefaultInitAllocator : std::allocator<T> {
  template <class U>
  struct rebind {
    using other = DefaultInitAllocator<U>;
  };
  DefaultInitAllocator() = default;
  template <class U>
  DefaultInitAllocator(const DefaultInitAllocator<U>&) noexcept {}
  template <class U>
  void construct(U* p) noexcept(std::is_nothrow_default_constructible_v<U>) {
    ::new (static_cast<void*>(p)) U;
  }
  template <class U, class... A>
  void construct(U* p, A&&... a) {
    ::new (static_cast<void*>(p)) U(std::forward<A>(a)...);
  }
};
template <class T>
using UninitVector = std::vector<T, DefaultInitAllocator<T>>;

// Tag: construct a Mat whose values the caller writes in full (not zero-filled).
struct Uninit {};

template <class T>
struct Mat {
  int64_t rows = 0, cols = 0;
  UninitVector<T> v;  // rows * cols, row-major

  Mat() = default;
  Mat(int64_t r, int64_t c, T fill = T{}) : rows(r), cols(c), v(static_cast<size_t>(r * c), fill) {}
  Mat(int64_t r, int64_t c, Uninit) : rows(r), cols(c) { v.resize(static_cast<size_t>(r * c)); }
  T& operator()(int64_t r, int64_t c) { return v[static_cast<size_t>(r * cols + c)]; }
  const T& operator()(int64_t r, int64_t c) const { return v[static_cast<size_t>(r * cols + c)]; }
  T* row(int64_t r) { return v.data() + r * cols; }
  const T* row(int64_t r) const { return v.data() + r * cols; }
};

using MatF = Mat<float>;
using MatD = Mat<double>;
using ComplexF = std::complex<float>;
using MatCF = Mat<ComplexF>;

}  // namespace m2c::audio
