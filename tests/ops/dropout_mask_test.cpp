// The vectorised dropout masks (src/ops/counter_rng.h) equal the scalar definition
// keep(i) = counter_uniform(key, i) >= p element by element, forward and backward, including
// the scalar tail of lengths that are not a multiple of the vector width, at counter offsets 0 and
// odd (the backward reads the mask its forward kept).
#include <gtest/gtest.h>

#include "m2c/base/rng.h"
#include "m2c/ops/ops.h"

namespace m2c::ops {
namespace {

TEST(DropoutMask, MatchesCounterUniform) {
  for (int64_t n : {1, 15, 16, 17, 4096, 4099, 20000}) {
    for (float p : {0.1f, 0.5f, 0.9f}) {
      for (uint64_t c0 : {uint64_t{0}, uint64_t{1000003}}) {
        const uint64_t key = 0x1234567ull + static_cast<uint64_t>(n);
        Rng rng(3);
        Var x = Var::param(Tensor::randn({n}, rng));
        Var y = dropout(x, p, key, true, c0);
        Tensor g = Tensor::randn({n}, rng);
        y.backward(g);
        const float scale = 1.f / (1.f - p);
        const float* xv = x.data().data();
        const float* yv = y.data().data();
        const float* gx = x.grad().data();
        int64_t bad = 0;
        for (int64_t i = 0; i < n; ++i) {
          const bool keep = counter_uniform(key, c0 + static_cast<uint64_t>(i)) >= p;
          if (yv[i] != (keep ? xv[i] * scale : 0.f)) ++bad;
          if (gx[i] != (keep ? g.data()[i] * scale : 0.f)) ++bad;
        }
        EXPECT_EQ(bad, 0) << "n=" << n << " p=" << p << " counter0=" << c0;
      }
    }
  }
}

}  // namespace
}  // namespace m2c::ops
