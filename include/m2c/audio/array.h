// Plain 2-D row-major arrays for the audio layer (no autograd). Spectrogram-like arrays are
// stored frames-major: row = frame t, column = bin/band k, matching the reference JSON layout.
#pragma once

#include <complex>
#include <cstdint>
#include <vector>

namespace m2c::audio {

template <class T>
struct Mat {
  int64_t rows = 0, cols = 0;
  std::vector<T> v;  // rows * cols, row-major

  Mat() = default;
  Mat(int64_t r, int64_t c, T fill = T{}) : rows(r), cols(c), v(static_cast<size_t>(r * c), fill) {}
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
