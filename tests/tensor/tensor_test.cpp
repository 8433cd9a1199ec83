// Tensor, Shape, views, the storage pool, NdArray conversion, and GEMM (against a naive double
// product, every transpose combination, and bit-identical with 1 and 2 threads).
#include "m2c/tensor/tensor.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <tuple>

#include "m2c/base/error.h"
#include "m2c/base/parallel.h"
#include "m2c/tensor/gemm.h"

namespace m2c::tensor {
namespace {

TEST(Shape, Basics) {
  Shape s{2, 3, 4};
  EXPECT_EQ(s.size(), 3);
  EXPECT_EQ(s.numel(), 24);
  EXPECT_EQ(s.dim(-1), 4);
  EXPECT_EQ(s.str(), "(2, 3, 4)");
  EXPECT_EQ(Shape{}.numel(), 1);
  EXPECT_EQ(Shape{}.str(), "()");
  EXPECT_THROW(s.dim(3), Error);
  EXPECT_EQ(s.axis(-2, "t"), 1);
  EXPECT_THROW(s.axis(5, "t"), Error);
  EXPECT_THROW((Shape{1, 2, 3, 4, 5, 6, 7, 8, 9}), Error);
  EXPECT_EQ(Shape(std::vector<int64_t>{5, 6}), (Shape{5, 6}));
}

TEST(Tensor, FactoriesAndAccess) {
  Tensor z = Tensor::zeros({2, 3});
  for (float v : z.to_vector()) EXPECT_EQ(v, 0.f);
  Tensor t = Tensor::from_vector({2, 3}, {0, 1, 2, 3, 4, 5});
  EXPECT_EQ(t.at({1, 2}), 5.f);
  EXPECT_EQ(t.at({0, 1}), 1.f);
  EXPECT_THROW(t.at({2, 0}), Error);
  EXPECT_THROW(Tensor::from_vector({2, 2}, {1, 2, 3}), Error);
  EXPECT_EQ(Tensor::scalar(3.5f).item(), 3.5f);
  EXPECT_THROW(t.item(), Error);
  EXPECT_EQ(Tensor::arange(4).to_vector(), (std::vector<float>{0, 1, 2, 3}));
  EXPECT_EQ(reinterpret_cast<uintptr_t>(t.data()) % 64, 0u);
}

TEST(Tensor, ViewsShareStorage) {
  Tensor t = Tensor::from_vector({3, 2}, {0, 1, 2, 3, 4, 5});
  Tensor r = t.reshape({2, -1});
  EXPECT_EQ(r.shape(), (Shape{2, 3}));
  r.data()[0] = 10.f;
  EXPECT_EQ(t.at({0, 0}), 10.f);
  EXPECT_THROW(t.reshape({4, -1}), Error);
  EXPECT_THROW(t.reshape({-1, -1}), Error);
  Tensor s = t.slice0(1, 3);
  EXPECT_EQ(s.shape(), (Shape{2, 2}));
  EXPECT_EQ(s.at({0, 0}), 2.f);
  s.data()[1] = 7.f;
  EXPECT_EQ(t.at({1, 1}), 7.f);
  Tensor row = t.select0(2);
  EXPECT_EQ(row.shape(), (Shape{2}));
  EXPECT_EQ(row.at({1}), 5.f);
  EXPECT_THROW(t.slice0(2, 4), Error);
  EXPECT_THROW(t.select0(3), Error);
  Tensor c = t.clone();
  c.data()[0] = -1.f;
  EXPECT_EQ(t.at({0, 0}), 10.f);
}

TEST(Pool, ReusesFreedBlocksAndTracksPeak) {
  release_pool_cache();
  reset_pool_peak();
  const PoolStats s0 = pool_stats();
  float* first = nullptr;
  {
    Tensor a = Tensor::empty({1000, 1000});
    first = a.data();
    const PoolStats s1 = pool_stats();
    EXPECT_GE(s1.bytes_in_use - s0.bytes_in_use, 4000000);
    EXPECT_GE(s1.peak_bytes_in_use, s1.bytes_in_use);
  }
  const PoolStats s2 = pool_stats();
  EXPECT_EQ(s2.bytes_in_use, s0.bytes_in_use);
  EXPECT_GE(s2.bytes_cached, 4000000);
  // A request in the same bucket gets the same block back.
  Tensor b = Tensor::empty({999, 1001});
  EXPECT_EQ(b.data(), first);
  EXPECT_EQ(pool_stats().n_reuse, s2.n_reuse + 1);
  EXPECT_GE(pool_stats().peak_bytes_in_use - s0.bytes_in_use, 4000000);
}

TEST(Pool, BucketsBoundWaste) {
  for (size_t b : {1ul, 255ul, 257ul, 4096ul, 4097ul, 10000ul, 123456789ul}) {
    const size_t k = pool_bucket_bytes(b);
    EXPECT_GE(k, b);
    if (b > 4096) {
      EXPECT_LE(static_cast<double>(k), 1.125 * b + 1) << b;
    }
  }
}

TEST(Tensor, NdArrayRoundTrip) {
  Tensor t = Tensor::from_vector({2, 2}, {1.5f, -2, 3, 4});
  io::NdArray a = to_ndarray(t);
  EXPECT_EQ(a.shape, (std::vector<int64_t>{2, 2}));
  Tensor u = from_ndarray(a);
  EXPECT_EQ(u.to_vector(), t.to_vector());
  io::NdArray d = io::make_f64({3}, std::vector<double>{1, 2, 3}.data());
  EXPECT_EQ(from_ndarray(d).to_vector(), (std::vector<float>{1, 2, 3}));
  IndexTensor idx({3}, {4, 5, 6});
  io::NdArray ia = to_ndarray(idx);
  EXPECT_EQ(index_from_ndarray(ia).values(), idx.values());
  EXPECT_THROW(index_from_ndarray(a), Error);
}

// Naive double-precision reference of C = alpha op(A) op(B) + beta C.
std::vector<float> naive_gemm(bool ta, bool tb, int64_t M, int64_t N, int64_t K, float alpha,
                              const std::vector<float>& A, const std::vector<float>& B, float beta,
                              std::vector<float> C) {
  for (int64_t i = 0; i < M; ++i)
    for (int64_t j = 0; j < N; ++j) {
      double s = 0;
      for (int64_t k = 0; k < K; ++k) {
        const double a = ta ? A[k * M + i] : A[i * K + k];
        const double b = tb ? B[j * K + k] : B[k * N + j];
        s += a * b;
      }
      C[i * N + j] = static_cast<float>(alpha * s + beta * C[i * N + j]);
    }
  return C;
}

std::vector<float> random_vec(int64_t n, Rng& rng) {
  std::vector<float> v(n);
  for (auto& x : v) x = static_cast<float>(rng.normal());
  return v;
}

TEST(Gemm, MatchesNaiveForAllTransposes) {
  Rng rng(1);
  for (auto [M, N, K] : {std::tuple<int64_t, int64_t, int64_t>{1, 1, 1},
                         {7, 5, 3},
                         {33, 65, 17},
                         {300, 200, 100},
                         {64, 1100, 70},
                         {1100, 40, 90}}) {
    for (int t = 0; t < 4; ++t) {
      const bool ta = t & 1, tb = t & 2;
      const auto A = random_vec(M * K, rng), B = random_vec(K * N, rng), C = random_vec(M * N, rng);
      for (float beta : {0.f, 1.f, 0.5f}) {
        auto want = naive_gemm(ta, tb, M, N, K, 0.75f, A, B, beta, C);
        auto got = C;
        gemm(ta, tb, M, N, K, 0.75f, A.data(), ta ? M : K, B.data(), tb ? K : N, beta, got.data(),
             N);
        double max_err = 0;
        for (size_t i = 0; i < got.size(); ++i)
          max_err = std::max(max_err, static_cast<double>(std::fabs(got[i] - want[i])));
        EXPECT_LT(max_err, 1e-4 * std::sqrt(static_cast<double>(K)) + 1e-5)
            << M << "x" << N << "x" << K << " ta=" << ta << " tb=" << tb << " beta=" << beta;
      }
    }
  }
}

TEST(Gemm, LeadingDimensionsAndErrors) {
  // A 2x2 block inside a 3x4 row-major matrix.
  std::vector<float> A{1, 2, 9, 9, 3, 4, 9, 9, 9, 9, 9, 9};
  std::vector<float> B{1, 0, 0, 1};
  std::vector<float> C(2 * 3, -1.f);
  gemm(false, false, 2, 2, 2, 1.f, A.data(), 4, B.data(), 2, 0.f, C.data(), 3);
  EXPECT_EQ(C, (std::vector<float>{1, 2, -1, 3, 4, -1}));
  EXPECT_THROW(gemm(false, false, 2, 2, 3, 1.f, A.data(), 2, B.data(), 2, 0.f, C.data(), 2), Error);
}

TEST(Gemm, BitIdenticalWithOneAndTwoThreads) {
  Rng rng(2);
  for (auto [M, N, K] : {std::tuple<int64_t, int64_t, int64_t>{512, 512, 512},
                         {2784, 96, 768},
                         {96, 3072, 200},
                         {100, 100, 100}}) {
    const auto A = random_vec(M * K, rng), B = random_vec(K * N, rng);
    std::vector<float> c1(M * N), c2(M * N);
    const int prev = num_threads();
    set_num_threads(1);
    gemm(false, true, M, N, K, 1.f, A.data(), K, B.data(), K, 0.f, c1.data(), N);
    set_num_threads(2);
    gemm(false, true, M, N, K, 1.f, A.data(), K, B.data(), K, 0.f, c2.data(), N);
    set_num_threads(prev);
    EXPECT_EQ(0, std::memcmp(c1.data(), c2.data(), sizeof(float) * c1.size()))
        << M << "x" << N << "x" << K;
  }
}

}  // namespace
}  // namespace m2c::tensor
