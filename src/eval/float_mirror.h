// Private helper of the eval layer: stops the compiler from fusing a product into a following
// add (FMA contraction, on by default for C++ with -march=native), where the code mirrors
// numpy's separately rounded float32/float64 operations bit for bit.
#pragma once

namespace m2c::eval::detail {

template <class R>
inline R rounded(R x) {
#if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
  asm("" : "+x"(x));
#elif defined(__GNUC__)
  asm("" : "+w"(x));
#endif
  return x;
}

}  // namespace m2c::eval::detail
