// The GEMM kernel beyond tensor_test.cpp: multi-chunk inner dimensions and micro-tile edges
// against a naive double product, gemm() == gemm_serial() bit for bit, and (packed AVX-512
// kernel only) the position independence that lets conv batch samples without changing bits.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <tuple>
#include <vector>

#include "im2col_reference.h"
#include "m2c/base/parallel.h"
#include "m2c/base/rng.h"
#include "m2c/tensor/gemm.h"

namespace m2c::tensor {
namespace {

std::vector<float> rnd(int64_t n, Rng& rng) {
  std::vector<float> v(n);
  for (auto& x : v) x = static_cast<float>(rng.normal());
  return v;
}

// op(X)(i, j) of a row-major X that is (rows, cols) untransposed.
inline float at(const std::vector<float>& X, bool t, int64_t i, int64_t j, int64_t rows,
                int64_t cols) {
  return t ? X[j * rows + i] : X[i * cols + j];
}

TEST(GemmKernel, EdgesAndLongInnerDimension) {
  Rng rng(11);
  // M around the 12-row micro-tile and 192-row block, N around the 32-column tile, K over
  // one and several 512-chunks (including uneven splits).
  for (auto [M, N, K] : {std::tuple<int64_t, int64_t, int64_t>{13, 33, 257},
                         {7, 40, 1537},
                         {11, 31, 600},
                         {193, 65, 1030},
                         {1, 97, 513},
                         {25, 1, 300}}) {
    for (int t = 0; t < 4; ++t) {
      const bool ta = t & 1, tb = t & 2;
      const auto A = rnd(M * K, rng), B = rnd(K * N, rng), C0 = rnd(M * N, rng);
      for (float beta : {0.f, 1.f, -0.5f}) {
        auto got = C0;
        gemm(ta, tb, M, N, K, 1.25f, A.data(), ta ? M : K, B.data(), tb ? K : N, beta,
             got.data(), N);
        double max_err = 0;
        for (int64_t i = 0; i < M; ++i)
          for (int64_t j = 0; j < N; ++j) {
            double s = 0;
            for (int64_t k = 0; k < K; ++k)
              s += static_cast<double>(at(A, ta, i, k, M, K)) * at(B, tb, k, j, K, N);
            const double want = 1.25 * s + beta * C0[i * N + j];
            max_err = std::max(max_err, std::fabs(got[i * N + j] - want));
          }
        EXPECT_LT(max_err, 1e-4 * std::sqrt(static_cast<double>(K)) + 1e-5)
            << M << "x" << N << "x" << K << " ta=" << ta << " tb=" << tb << " beta=" << beta;
      }
    }
  }
}

TEST(GemmKernel, ParallelEqualsSerialBitForBit) {
  Rng rng(12);
  // the last two are over one packed B block (8 MB): the blocks then alternate between two
  // buffers while the threads run ahead; 40 rows also split the tiles by columns.
  for (auto [M, N, K] : {std::tuple<int64_t, int64_t, int64_t>{700, 300, 520},
                         {90, 2000, 64},
                         {2784, 96, 300},
                         {40, 5000, 1100},
                         {200, 1500, 3000}}) {
    for (int t = 0; t < 4; ++t) {
      const bool ta = t & 1, tb = t & 2;
      const auto A = rnd(M * K, rng), B = rnd(K * N, rng);
      std::vector<float> c1(M * N), c2(M * N);
      const int prev = num_threads();
      set_num_threads(2);
      gemm(ta, tb, M, N, K, 1.f, A.data(), ta ? M : K, B.data(), tb ? K : N, 0.f, c1.data(), N);
      set_num_threads(prev);
#if defined(__AVX512F__)
      gemm_serial(ta, tb, M, N, K, 1.f, A.data(), ta ? M : K, B.data(), tb ? K : N, 0.f,
                  c2.data(), N);
#else
      set_num_threads(1);
      gemm(ta, tb, M, N, K, 1.f, A.data(), ta ? M : K, B.data(), tb ? K : N, 0.f, c2.data(), N);
      set_num_threads(prev);
#endif
      EXPECT_EQ(0, std::memcmp(c1.data(), c2.data(), sizeof(float) * c1.size()))
          << M << "x" << N << "x" << K << " ta=" << ta << " tb=" << tb;
    }
  }
}

// gemm_bias == C filled with the bias + gemm(beta 1), bit for bit, at both precisions (bf16
// where the CPU has it), for tile edges, several chunks and blocks, K = 0, every layout, 1 and
// 2 threads and bf16-stored operands; a bias of -0 included (C = -0 + 0 products stays -0 both
// ways).
TEST(GemmKernel, BiasEqualsFilledCAndBetaOne) {
  Rng rng(15);
  for (auto [M, N, K] : {std::tuple<int64_t, int64_t, int64_t>{13, 33, 257},
                         {1, 1, 1},
                         {7, 40, 1537},
                         {193, 65, 1030},
                         {40, 2600, 1100},
                         {5, 9, 0}}) {
    for (int t = 0; t < 8; ++t) {
      const bool ta = t & 1, tb = t & 2, bf = t & 4;
      const Precision prec = bf ? Precision::bf16 : Precision::fp32;
      const auto A = rnd(M * K, rng), B = rnd(K * N, rng);
      auto bias = rnd(N, rng);
      bias[0] = -0.f;
      std::vector<uint16_t> A16(A.size());
      to_bf16(A.data(), A16.data(), static_cast<int64_t>(A.size()));
      for (int threads : {1, 2}) {
        for (bool stored : {false, true}) {
          const GemmIn a = stored ? GemmIn(A16.data()) : GemmIn(A.data());
          std::vector<float> want(M * N), got(M * N, 7.f);
          for (int64_t r = 0; r < M; ++r) std::copy_n(bias.data(), N, want.data() + r * N);
          const int64_t lda = std::max<int64_t>(1, ta ? M : K), ldb = std::max<int64_t>(1, tb ? K : N);
          const int prev = num_threads();
          set_num_threads(threads);
          gemm(ta, tb, M, N, K, 1.f, a, lda, B.data(), ldb, 1.f, want.data(), N, prec);
          gemm_bias(ta, tb, M, N, K, 1.f, a, lda, B.data(), ldb, bias.data(), got.data(), N, prec);
          set_num_threads(prev);
          EXPECT_EQ(0, std::memcmp(want.data(), got.data(), sizeof(float) * want.size()))
              << M << "x" << N << "x" << K << " ta=" << ta << " tb=" << tb << " bf16=" << bf
              << " threads=" << threads << " stored=" << stored;
        }
      }
    }
  }
}

// Several packed B blocks and chunks, beta != 0: against a double-precision product, and the
// same bits from 2 threads, 1 thread and gemm_serial inside a parallel loop.
TEST(GemmKernel, MultiBlockAccurateAndThreadIndependent) {
  Rng rng(14);
  const int64_t M = 29, N = 2600, K = 1700;  // 2600 x 1700 floats: two B blocks, 4 chunks
  const auto A = rnd(M * K, rng), B = rnd(K * N, rng), C0 = rnd(M * N, rng);
  const int prev = num_threads();
  std::vector<float> c2 = C0, c1 = C0, cs = C0;
  set_num_threads(2);
  gemm(false, true, M, N, K, 0.5f, A.data(), K, B.data(), K, -1.5f, c2.data(), N);
  set_num_threads(1);
  gemm(false, true, M, N, K, 0.5f, A.data(), K, B.data(), K, -1.5f, c1.data(), N);
  set_num_threads(2);
  M2C_PARALLEL_FOR
  for (int64_t i = 0; i < M; ++i)  // one row per iteration, as the ops layer's batched loops do
    gemm_serial(false, true, 1, N, K, 0.5f, A.data() + i * K, K, B.data(), K, -1.5f,
                cs.data() + i * N, N);
  set_num_threads(prev);
  EXPECT_EQ(0, std::memcmp(c2.data(), c1.data(), sizeof(float) * c1.size()));
#if defined(__AVX512F__)
  EXPECT_EQ(0, std::memcmp(c2.data(), cs.data(), sizeof(float) * c1.size()));
#endif
  double max_err = 0;
  for (int64_t i = 0; i < M; ++i)
    for (int64_t j = 0; j < N; ++j) {
      double s = 0;
      for (int64_t k = 0; k < K; ++k)
        s += static_cast<double>(A[i * K + k]) * B[j * K + k];
      const double want = 0.5 * s - 1.5 * C0[i * N + j];
      max_err = std::max(max_err, std::fabs(c2[i * N + j] - want));
    }
  EXPECT_LT(max_err, 1e-4 * std::sqrt(static_cast<double>(K)) + 1e-5);
}

#if defined(__AVX512F__)
// Packed kernel: an element's value does not depend on which rows / columns are computed with
// it (conv relies on this to batch samples along the columns bit-identically).
TEST(GemmKernel, PositionIndependent) {
  Rng rng(13);
  const int64_t M = 77, N = 150, K = 700;
  const auto A = rnd(M * K, rng), B = rnd(K * N, rng);
  std::vector<float> full(M * N), part(M * N, 0.f);
  gemm(false, false, M, N, K, 1.f, A.data(), K, B.data(), N, 0.f, full.data(), N);
  // rows 5..40 and columns 7..100 only, at an unaligned offset
  const int64_t r0 = 5, r1 = 40, c0 = 7, c1 = 100;
  gemm_serial(false, false, r1 - r0, c1 - c0, K, 1.f, A.data() + r0 * K, K, B.data() + c0, N, 0.f,
              part.data() + r0 * N + c0, N);
  for (int64_t i = r0; i < r1; ++i)
    EXPECT_EQ(0, std::memcmp(full.data() + i * N + c0, part.data() + i * N + c0,
                             sizeof(float) * (c1 - c0)))
        << "row " << i;
}
#endif

}  // namespace
}  // namespace m2c::tensor

namespace m2c::tensor {
namespace {

// gemm_im2col == gemm on the materialised im2col matrix, bit for bit, on 1 and 2 threads: both
// operand sides, taps reaching across sample boundaries (dilated, padded), frame counts that are
// not multiples of 16 or 32, several inner chunks and several packed B blocks, and x's rows
// padded (ldx > L).
TEST(GemmKernel, Im2colOperandEqualsMaterialised) {
  struct Case {
    int64_t C, N, T, K;
    int d, p;
    int64_t M;
  };
  for (const Case& c : {Case{7, 5, 30, 3, 1, 1, 13}, Case{200, 4, 30, 3, 9, 9, 20},
                        Case{3, 9, 7, 3, 3, 3, 5}, Case{40, 11, 17, 5, 1, 2, 33},
                        Case{180, 40, 30, 3, 1, 1, 64}, Case{2, 3, 1, 1, 1, 0, 3},
                        Case{400, 64, 30, 3, 3, 3, 24}}) {  // last: 2 blocks of B
    Rng rng(c.C * 131 + c.T);
    const int64_t L = c.N * c.T, ldx = L + 3, rows = c.C * c.K;
    const std::vector<float> x = rnd(c.C * ldx, rng);
    const Im2colOperand im{x.data(), ldx, c.T, c.K, c.d, c.p};
    const std::vector<float> col = materialise_im2col(im, c.C, L);
    for (bool tb : {false, true}) {
      const int64_t N = tb ? rows : L, Kd = tb ? L : rows;
      const std::vector<float> A = rnd(c.M * Kd, rng), C0 = rnd(c.M * N, rng);
      for (int threads : {1, 2}) {
        const int prev = num_threads();
        set_num_threads(threads);
        std::vector<float> want = C0, got = C0;
        gemm(false, tb, c.M, N, Kd, 1.f, A.data(), Kd, col.data(), L, 0.5f, want.data(), N);
        gemm_im2col(tb, c.M, N, Kd, 1.f, A.data(), Kd, im, 0.5f, got.data(), N);
        set_num_threads(prev);
        EXPECT_EQ(0, std::memcmp(want.data(), got.data(), sizeof(float) * want.size()))
            << "C " << c.C << " N " << c.N << " T " << c.T << " K " << c.K << " d " << c.d
            << " p " << c.p << " tb " << tb << " threads " << threads;
      }
    }
  }
}

}  // namespace
}  // namespace m2c::tensor
