// Graph memory (as PyTorch): an op result nobody holds any more keeps no value alive; only the
// tensors the closures saved remain until backward. Measured through the storage pool's in-use
// bytes, with gradients checked against the closed form.
#include <gtest/gtest.h>

#include <cmath>

#include "m2c/ops/ops.h"

namespace m2c::ops {
namespace {

int64_t in_use() { return tensor::pool_stats().bytes_in_use; }
int64_t bytes_of(int64_t n) {
  return static_cast<int64_t>(tensor::pool_bucket_bytes(static_cast<size_t>(n) * sizeof(float)));
}

TEST(GraphMemory, DroppedIntermediatesReleaseTheirValues) {
  constexpr int64_t n = 1 << 16;
  Rng rng(3);
  Var x = Var::param(Tensor::randn(Shape{n}, rng));
  const int64_t base = in_use();
  Var y;
  {
    Var a = mul_scalar(x, 2.f);  // saves nothing
    Var b = add_scalar(a, 1.f);  // saves nothing
    y = mul_scalar(b, 3.f);
    EXPECT_EQ(in_use() - base, 3 * bytes_of(n));  // a, b, y while the handles live
  }
  EXPECT_EQ(in_use() - base, bytes_of(n));  // only y: a and b are graph edges now
  sum(y).backward();
  const Tensor g = x.grad();
  for (int64_t i = 0; i < n; ++i) ASSERT_EQ(g.data()[i], 6.f) << i;
}

TEST(GraphMemory, ReluKeepsOnlyItsOutput) {
  constexpr int64_t n = 1 << 16;
  Rng rng(4);
  Var x = Var::param(Tensor::randn(Shape{n}, rng));
  const int64_t base = in_use();
  Var y;
  {
    Var a = mul_scalar(x, -1.f);  // a's value is not needed by anyone's backward
    y = relu(a);                  // saves its output, which y shares
  }
  EXPECT_EQ(in_use() - base, bytes_of(n));
  sum(y).backward();
  for (int64_t i = 0; i < n; ++i)
    ASSERT_EQ(x.grad().data()[i], x.data().data()[i] < 0.f ? -1.f : 0.f) << i;
}

TEST(GraphMemory, SavedInputsSurviveTheirHandles) {
  // mul saves both inputs: dropping the handles of a and b must not lose them.
  constexpr int64_t n = 4096;
  Rng rng(5);
  Var x = Var::param(Tensor::randn(Shape{n}, rng));
  Var y;
  {
    Var a = add_scalar(x, 1.f), b = mul_scalar(x, 2.f);
    y = mul(a, b);
  }
  sum(y).backward();  // d/dx (x + 1)(2x) = 4x + 2
  for (int64_t i = 0; i < n; ++i) {
    const float xi = x.data().data()[i];
    ASSERT_NEAR(x.grad().data()[i], 4.f * xi + 2.f, 1e-5f * (1.f + std::fabs(xi))) << i;
  }
}

TEST(GraphMemory, HeldIntermediatesKeepTheirValues) {
  Rng rng(6);
  Var x = Var::param(Tensor::randn(Shape{64}, rng));
  Var a = mul_scalar(x, 2.f);
  Var y = mul_scalar(a, 3.f);
  Var copy = a;  // copies count as handles
  a = Var();
  ASSERT_TRUE(copy.data().defined());
  EXPECT_EQ(copy.data().data()[5], 2.f * x.data().data()[5]);
  sum(y).backward();
  EXPECT_EQ(x.grad().data()[5], 6.f);
}

}  // namespace
}  // namespace m2c::ops
