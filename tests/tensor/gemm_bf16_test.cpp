// Precision::bf16 GEMM: the fp32 <-> bf16 conversions (round to nearest even, its edge cases,
// against a plain reference rounding written here), the bf16 kernel's accuracy against fp64
// references with bounds derived from its summation, every layout and the im2col packer, odd
// and chunk-crossing K, tile edges, alpha / beta, bf16-stored operands, bit-identical results for
// any thread count and gemm_serial, and the fp32 fallback (M2C_DISABLE_BF16=1, which the test
// re-runs this binary with). Tests of the bf16 kernel skip where the CPU lacks AVX512_BF16; the
// conversion and fallback tests run everywhere.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <string>
#include <tuple>
#include <vector>

#include "im2col_reference.h"
#include "m2c/base/parallel.h"
#include "m2c/base/rng.h"
#include "m2c/tensor/gemm.h"

namespace m2c::tensor {
namespace {


// The test's own fp32 -> bf16 rounding, by arithmetic rather than the library's bit trick: x is
// scaled so that bf16's last significand bit (8 significant bits; spacing 2^-133 below 2^-126)
// has weight 1, rounded to an integer with ties to even (nearbyint, default rounding mode) in
// double, and scaled back; results beyond bf16's largest finite value become inf.
float ref_bf16(float x) {
  if (std::isnan(x) || std::isinf(x) || x == 0.f) return x;
  const double ax = std::fabs(static_cast<double>(x));
  const int e = std::max(std::ilogb(ax), -126);  // exponent of the binade (denormals: -126)
  const double ulp = std::ldexp(1.0, e - 7);
  const double r = std::nearbyint(ax / ulp) * ulp;
  const double max_finite = std::ldexp(255.0, 127 - 7);  // 0x7f7f: (2 - 2^-7) 2^127
  const double v = r > max_finite ? std::numeric_limits<double>::infinity() : r;
  return static_cast<float>(std::signbit(x) ? -v : v);
}

std::vector<float> rnd(int64_t n, Rng& rng) {
  std::vector<float> v(n);
  for (auto& x : v) x = static_cast<float>(rng.normal());
  return v;
}

std::vector<float> rounded(const std::vector<float>& x) {
  std::vector<float> r(x.size());
  for (size_t i = 0; i < x.size(); ++i) r[i] = ref_bf16(x[i]);
  return r;
}

std::vector<uint16_t> stored(const std::vector<float>& x) {
  std::vector<uint16_t> h(x.size());
  to_bf16(x.data(), h.data(), static_cast<int64_t>(x.size()));
  return h;
}

// op(X)(i, j) of a row-major X that is (rows, cols) untransposed.
inline float at(const std::vector<float>& X, bool t, int64_t i, int64_t j, int64_t rows,
                int64_t cols) {
  return t ? X[j * rows + i] : X[i * cols + j];
}

bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), sizeof(float) * a.size()) == 0;
}

struct ThreadsGuard {
  int prev = num_threads();
  ~ThreadsGuard() { set_num_threads(prev); }
};

// ---- conversions (run on every machine) ----

TEST(Bf16Convert, RoundToNearestEvenEdgeCases) {
  const std::pair<uint32_t, uint16_t> cases[] = {
      {0x3f800000, 0x3f80},  // 1: exact
      {0x3f808000, 0x3f80},  // 1 + 2^-8: a tie, down to the even 0x3f80
      {0x3f818000, 0x3f82},  // a tie above the odd 0x3f81: up to the even 0x3f82
      {0x3f808001, 0x3f81},  // just above a tie: up
      {0x3f807fff, 0x3f80},  // just below a tie: down
      {0xbf818000, 0xbf82},  // negative tie: magnitude as for +
      {0xbf808000, 0xbf80}, {0x3f80ffff, 0x3f81},
      {0x3fffffff, 0x4000},  // carries into the exponent
      {0x7f7f7fff, 0x7f7f},  // just below the tie above the largest finite bf16: stays finite
      {0x7f7f8000, 0x7f80},  // that tie (0x7f7f odd): rounds to inf
      {0x7f7fffff, 0x7f80},  // FLT_MAX: overflows to inf
      {0xff7fffff, 0xff80},  // -FLT_MAX: -inf
      {0x7f800000, 0x7f80},  // inf
      {0xff800000, 0xff80},  // -inf
      {0x00000000, 0x0000},  // +0
      {0x80000000, 0x8000},  // -0
      {0x00010000, 0x0001},  // the smallest bf16 denormal 2^-133: exact
      {0x00008000, 0x0000},  // half of it: a tie, to the even 0
      {0x00018000, 0x0002},  // 1.5 x it: a tie, to the even 2 x it
      {0x00008001, 0x0001},  // above half: up
      {0x00000001, 0x0000},  // the smallest fp32 denormal: 0
      {0x007fffff, 0x0080},  // the largest fp32 denormal: up to the smallest normal 2^-126
      {0x807f8000, 0x8080},  // negative denormal tie (0x807f odd): up to -2^-126
      {0x00800000, 0x0080},  // 2^-126
  };
  for (const auto& [in, want] : cases) {
    EXPECT_EQ(to_bf16(std::bit_cast<float>(in)), want) << std::hex << in;
    EXPECT_EQ(std::bit_cast<uint32_t>(ref_bf16(std::bit_cast<float>(in))), static_cast<uint32_t>(want) << 16)
        << "reference rounding " << std::hex << in;
  }
  // NaN stays NaN (quiet, sign and leading payload kept), never becomes inf.
  for (uint32_t nan : {0x7fc00000u, 0xffc00000u, 0x7f800001u, 0x7fa00000u, 0x7fffffffu, 0xff800001u,
                       0x7f80ffffu}) {
    const uint16_t h = to_bf16(std::bit_cast<float>(nan));
    EXPECT_TRUE(std::isnan(from_bf16(h))) << std::hex << nan << " -> " << h;
    EXPECT_EQ(h & 0x8000, (nan >> 16) & 0x8000) << std::hex << nan;
    EXPECT_EQ(h & 0x40, 0x40) << "quiet " << std::hex << nan;
    EXPECT_EQ(h & 0x3f, (nan >> 16) & 0x3f) << "payload " << std::hex << nan;
  }
}

TEST(Bf16Convert, WideningExactAndRoundTrips) {
  // Every bf16 value widens exactly (its bits in the top half) and rounds back to itself.
  for (uint32_t h = 0; h < 0x10000; ++h) {
    const float x = from_bf16(static_cast<uint16_t>(h));
    ASSERT_EQ(std::bit_cast<uint32_t>(x), h << 16);
    if (!std::isnan(x)) {
      ASSERT_EQ(to_bf16(x), h) << std::hex << h;
    }
  }
  // Random fp32 bit patterns (every binade, denormals included) against the reference rounding,
  // and the array forms against the scalar ones.
  Rng rng(3);
  std::vector<float> x(1 << 18);
  for (auto& v : x) {
    do v = std::bit_cast<float>(static_cast<uint32_t>(rng.next_u64() >> 32));
    while (std::isnan(v));
  }
  std::vector<uint16_t> h(x.size());
  to_bf16(x.data(), h.data(), static_cast<int64_t>(x.size()));
  std::vector<float> back(x.size());
  from_bf16(h.data(), back.data(), static_cast<int64_t>(h.size()));
  for (size_t i = 0; i < x.size(); ++i) {
    ASSERT_EQ(h[i], to_bf16(x[i])) << i;
    ASSERT_EQ(std::bit_cast<uint32_t>(back[i]), static_cast<uint32_t>(h[i]) << 16) << i;
    ASSERT_EQ(std::bit_cast<uint32_t>(ref_bf16(x[i])), static_cast<uint32_t>(h[i]) << 16) << std::hex << std::bit_cast<uint32_t>(x[i]);
  }
}

// ---- the bf16 kernel ----

#define M2C_REQUIRE_BF16()                                                        \
  do {                                                                            \
    if (!bf16_gemm_available())                                                   \
      GTEST_SKIP() << "no AVX512_BF16 here (or M2C_DISABLE_BF16 is set): "        \
                      "Precision::bf16 runs fp32, which GemmBf16Fallback checks"; \
  } while (0)

// The error bounds. The kernel rounds each input to bf16 (RNE) and sums the exact products
// a_k b_k (8-bit significands: a product fits fp32's 24 bits) in fp32:
//  - within one inner chunk of kc <= kc_max values (kc_max = gemm_inner_chunk(bf16), the K
//    split is fixed), a lane of vdpbf16ps starts from +0 and each instruction adds its pair's
//    two products with two rounded fp32 additions (k + 1 first, then k; DAZ/FTZ, so the inputs
//    and sums must stay clear of denormals, as they do here). The first addition to +0 is exact,
//    so a product passes through at most kc_max - 1 rounded additions;
//  - the chunk sums then enter C in order: chunk 0 as alpha acc (one rounding) or
//    fma(alpha, acc, beta C0) (one rounding, and beta C0 itself one more), each later chunk as
//    fma(alpha, acc, C) (one rounding): at most nk more roundings, nk = ceil(K / kc_max).
// So every term (alpha a_k b_k, or beta C0) passes through at most K' = kc_max + nk rounded
// operations, each with relative error <= u = 2^-24, and the recursive-summation bound
// (Higham, Accuracy and Stability, Lemma 3.1 and section 4.2) gives, against the fp64 product
// of the bf16-ROUNDED inputs,
//     |C - C_ref| <= gamma(K') (|alpha| sum_k |a_k b_k| + |beta C0|),  gamma(n) = n u / (1 - n u).
// This catches truncation instead of RNE (measured: truncated inputs give 6 to 190 x the
// bound on such shapes), a lost or double-counted pair, a wrong pair order or padding. Against
// the fp64 product of the UNROUNDED inputs each product also carries the two roundings to bf16,
// |a^ b^ - a b| <= (2 u_b + u_b^2) |a b| with u_b = 2^-8, and |a^ b^| <= (1 + u_b)^2 |a b|, so
//     |C - C_exact| <= (2 u_b + u_b^2 + gamma(K') (1 + u_b)^2) (|alpha| sum |a b| + |beta C0|).
double gamma_n(double n) {
  const double nu = n * std::ldexp(1.0, -24);
  return nu / (1 - nu);
}
double k_prime(int64_t K) {
  const int64_t kc = gemm_inner_chunk(Precision::bf16);
  return static_cast<double>(std::min(K, kc) + (K + kc - 1) / kc);
}

struct Ratios {
  double rounded = 0, unrounded = 0;  // max |C - ref| / bound over the elements
};

// C = alpha op(A) op(B) + beta C0 in bf16 against both fp64 references; returns the worst ratios.
Ratios check_bounds(bool ta, bool tb, int64_t M, int64_t N, int64_t K, float alpha,
                    const std::vector<float>& A, const std::vector<float>& B, float beta,
                    const std::vector<float>& C0, const std::vector<float>& got) {
  const std::vector<float> Ar = rounded(A), Br = rounded(B);
  const double g = gamma_n(k_prime(K)), ub = std::ldexp(1.0, -8);
  const double loose = 2 * ub + ub * ub + g * (1 + ub) * (1 + ub);
  Ratios r;
  for (int64_t i = 0; i < M; ++i)
    for (int64_t j = 0; j < N; ++j) {
      double s = 0, sr = 0, mag = 0, magr = 0;
      for (int64_t k = 0; k < K; ++k) {
        const double a = at(A, ta, i, k, M, K), b = at(B, tb, k, j, K, N);
        const double ar = at(Ar, ta, i, k, M, K), br = at(Br, tb, k, j, K, N);
        s += a * b;
        mag += std::fabs(a * b);
        sr += ar * br;
        magr += std::fabs(ar * br);
      }
      const double c0 = beta == 0.f ? 0.0 : beta * static_cast<double>(C0[i * N + j]);
      const double c = got[i * N + j];
      const double br_ = g * (std::fabs(alpha) * magr + std::fabs(c0));
      const double bu = loose * (std::fabs(alpha) * mag + std::fabs(c0));
      const double er = std::fabs(c - (alpha * sr + c0)), eu = std::fabs(c - (alpha * s + c0));
      if (!(er <= br_) || !(eu <= bu)) {
        ADD_FAILURE() << M << "x" << N << "x" << K << " ta=" << ta << " tb=" << tb
                      << " alpha=" << alpha << " beta=" << beta << " C(" << i << "," << j
                      << ")=" << c << ": |err| vs rounded fp64 " << er << " (bound " << br_
                      << "), vs unrounded " << eu << " (bound " << bu << ")";
        return r;
      }
      if (br_ > 0) r.rounded = std::max(r.rounded, er / br_);
      if (bu > 0) r.unrounded = std::max(r.unrounded, eu / bu);
    }
  return r;
}

TEST(GemmBf16, AccurateToTheBoundEveryLayoutAndEdge) {
  M2C_REQUIRE_BF16();
  Rng rng(21);
  // M and N around the 12 x 32 micro-tile (1, 11, 13, 31, 33, ...) and the 192-row A block; K
  // odd, around and across the inner chunks of 1024 (uneven splits), and tiny.
  const std::tuple<int64_t, int64_t, int64_t> shapes[] = {
      {1, 1, 1},     {1, 33, 2},      {11, 31, 3},     {13, 33, 17},  {31, 13, 64},
      {33, 11, 511}, {12, 32, 1023},  {13, 31, 1024},  {25, 1, 1025}, {1, 97, 2049},
      {7, 40, 3001}, {193, 65, 1030}, {40, 130, 2048}, {24, 64, 4097}};
  const std::pair<float, float> ab[] = {{1.f, 0.f}, {0.75f, -0.5f}, {-1.25f, 1.f}};
  Ratios worst;
  for (const auto& [M, N, K] : shapes)
    for (int t = 0; t < 4; ++t) {
      const bool ta = t & 1, tb = t & 2;
      const auto A = rnd(M * K, rng), B = rnd(K * N, rng), C0 = rnd(M * N, rng);
      for (const auto& [alpha, beta] : ab) {
        auto got = C0;
        gemm(ta, tb, M, N, K, alpha, A.data(), ta ? M : K, B.data(), tb ? K : N, beta, got.data(),
             N, Precision::bf16);
        const Ratios r = check_bounds(ta, tb, M, N, K, alpha, A, B, beta, C0, got);
        worst.rounded = std::max(worst.rounded, r.rounded);
        worst.unrounded = std::max(worst.unrounded, r.unrounded);
      }
    }
  std::printf(
      "[ bf16 bound ] largest |C - C_ref| / bound: %.4g vs rounded-input fp64, %.4g vs "
      "unrounded fp64\n",
      worst.rounded, worst.unrounded);
  RecordProperty("max_ratio_rounded", std::to_string(worst.rounded));
  RecordProperty("max_ratio_unrounded", std::to_string(worst.unrounded));
}

// With B the identity, C = A rounded to bf16 exactly (one product with 1 per element, the rest
// zeros): the packers' rounding, element for element, in every layout, at ties and around them;
// likewise for B with A the identity.
TEST(GemmBf16, PackersRoundToNearestEven) {
  M2C_REQUIRE_BF16();
  const uint32_t pattern[] = {0x3f808000, 0x3f818000, 0x3f808001, 0x3f807fff, 0xbf818000,
                              0x3f80c000, 0x40490fdb, 0xc2f6e979, 0x3e99999a, 0x3f7fffff};
  const int64_t R = 37, K = 45;  // tile edges and an odd K
  std::vector<float> X(R * K);
  for (size_t i = 0; i < X.size(); ++i) X[i] = std::bit_cast<float>(pattern[(i * 7) % 10]) * (1 + i % 3);
  std::vector<float> I(K * K, 0.f);
  for (int64_t k = 0; k < K; ++k) I[k * K + k] = 1.f;
  for (bool t : {false, true}) {
    // X as A (R, K): stored (R, K) or, transposed, (K, R)
    std::vector<float> Xs(R * K);
    for (int64_t i = 0; i < R; ++i)
      for (int64_t k = 0; k < K; ++k) (t ? Xs[k * R + i] : Xs[i * K + k]) = X[i * K + k];
    std::vector<float> C(R * K, -7.f);
    gemm(t, false, R, K, K, 1.f, Xs.data(), t ? R : K, I.data(), K, 0.f, C.data(), K,
         Precision::bf16);
    for (int64_t i = 0; i < R * K; ++i)
      ASSERT_EQ(std::bit_cast<uint32_t>(C[i]), std::bit_cast<uint32_t>(ref_bf16(X[i]))) << "A side ta=" << t << " at " << i;
    // X^T as B (K, R): stored (K, R) or, transposed, (R, K)
    std::vector<float> D(K * R, -7.f);
    gemm(false, !t, K, R, K, 1.f, I.data(), K, Xs.data(), t ? R : K, 0.f, D.data(), R,
         Precision::bf16);
    for (int64_t i = 0; i < R; ++i)
      for (int64_t k = 0; k < K; ++k)
        ASSERT_EQ(std::bit_cast<uint32_t>(D[k * R + i]), std::bit_cast<uint32_t>(ref_bf16(X[i * K + k])))
            << "B side tb=" << !t << " at " << i << "," << k;
  }
}

TEST(GemmBf16, NonFiniteInputsPropagate) {
  M2C_REQUIRE_BF16();
  const int64_t M = 13, N = 33, K = 40;
  Rng rng(5);
  auto A = rnd(M * K, rng), B = rnd(K * N, rng);
  A[2 * K + 7] = std::numeric_limits<float>::quiet_NaN();  // row 2 of C: all NaN
  A[5 * K + 3] = std::numeric_limits<float>::infinity();   // row 5: +-inf (B has no zeros)
  std::vector<float> C(M * N);
  gemm(false, false, M, N, K, 1.f, A.data(), K, B.data(), N, 0.f, C.data(), N, Precision::bf16);
  for (int64_t j = 0; j < N; ++j) {
    EXPECT_TRUE(std::isnan(C[2 * N + j])) << j;
    EXPECT_TRUE(std::isinf(C[5 * N + j])) << j;
    EXPECT_TRUE(std::isfinite(C[0 * N + j])) << j;
  }
}

// bf16-stored operands give the bits of fp32 operands holding the same (bf16-exact) values, in
// every combination, layout and through the im2col packer; at fp32 precision too (widened).
TEST(GemmBf16, StoredBf16EqualsFp32OfSameValues) {
  Rng rng(22);
  for (auto [M, N, K] :
       {std::tuple<int64_t, int64_t, int64_t>{13, 33, 257}, {40, 70, 1031}, {1, 31, 3}}) {
    for (int t = 0; t < 4; ++t) {
      const bool ta = t & 1, tb = t & 2;
      const auto A = rounded(rnd(M * K, rng)), B = rounded(rnd(K * N, rng));
      const auto A16 = stored(A), B16 = stored(B);
      const auto C0 = rnd(M * N, rng);
      for (Precision prec : {Precision::bf16, Precision::fp32}) {
        auto want = C0;
        gemm(ta, tb, M, N, K, 0.5f, A.data(), ta ? M : K, B.data(), tb ? K : N, 1.f, want.data(), N,
             prec);
        for (int combo = 1; combo < 4; ++combo) {
          const GemmIn a = combo & 1 ? GemmIn(A16.data()) : GemmIn(A.data());
          const GemmIn b = combo & 2 ? GemmIn(B16.data()) : GemmIn(B.data());
          auto got = C0;
          gemm(ta, tb, M, N, K, 0.5f, a, ta ? M : K, b, tb ? K : N, 1.f, got.data(), N, prec);
          EXPECT_TRUE(same_bits(want, got))
              << M << "x" << N << "x" << K << " ta=" << ta << " tb=" << tb << " combo=" << combo
              << " bf16=" << (prec == Precision::bf16);
          got = C0;
          gemm_serial(ta, tb, M, N, K, 0.5f, a, ta ? M : K, b, tb ? K : N, 1.f, got.data(), N,
                      prec);
          EXPECT_TRUE(same_bits(want, got)) << "serial combo=" << combo;
        }
      }
    }
  }
  // im2col with a bf16-stored A
  const int64_t C = 9, T = 17, Kt = 3, NS = 5, L = NS * T, Mo = 14;
  const auto x = rounded(rnd(C * L, rng));
  const Im2colOperand im{x.data(), L, T, Kt, 2, 2};
  for (bool tb : {false, true}) {
    const int64_t N = tb ? C * Kt : L, Kd = tb ? L : C * Kt;
    const auto A = rounded(rnd(Mo * Kd, rng));
    const auto A16 = stored(A);
    for (Precision prec : {Precision::bf16, Precision::fp32}) {
      std::vector<float> want(Mo * N), got(Mo * N);
      gemm_im2col(tb, Mo, N, Kd, 1.f, A.data(), Kd, im, 0.f, want.data(), N, prec);
      gemm_im2col(tb, Mo, N, Kd, 1.f, A16.data(), Kd, im, 0.f, got.data(), N, prec);
      EXPECT_TRUE(same_bits(want, got)) << "im2col tb=" << tb;
    }
  }
}

// Bit-identical for 1, 2 and 3 threads and gemm_serial (also called inside a parallel loop, one
// row each): several packed B blocks (a block holds <= 2^23 pair words: the last two have 2 and
// 3), chunks, guided and column-split tiles.
TEST(GemmBf16, BitIdenticalAcrossThreadsAndSerial) {
  M2C_REQUIRE_BF16();
  Rng rng(23);
  ThreadsGuard guard;
  for (auto [M, N, K] : {std::tuple<int64_t, int64_t, int64_t>{700, 300, 520},
                         {90, 2000, 64},
                         {2784, 96, 301},
                         {40, 1700, 1100},
                         {200, 1500, 3001},
                         {20, 8500, 2101},
                         {6, 17000, 2001}}) {
    const auto A = rnd(M * K, rng), B = rnd(K * N, rng), C0 = rnd(M * N, rng);
    for (int t = 0; t < 4; ++t) {  // the same values read as either layout
      const bool ta = t & 1, tb = t & 2;
      const int64_t lda = ta ? M : K, ldb = tb ? K : N;
      auto ref = C0;
      gemm_serial(ta, tb, M, N, K, 0.5f, A.data(), lda, B.data(), ldb, -1.5f, ref.data(), N,
                  Precision::bf16);
      for (int threads : {1, 2, 3}) {
        set_num_threads(threads);
        auto got = C0;
        gemm(ta, tb, M, N, K, 0.5f, A.data(), lda, B.data(), ldb, -1.5f, got.data(), N,
             Precision::bf16);
        EXPECT_TRUE(same_bits(ref, got))
            << M << "x" << N << "x" << K << " ta=" << ta << " tb=" << tb << " threads=" << threads;
      }
      if (ta || M > 100 || N * K > 4000000) continue;  // each row packs all of B again
      set_num_threads(2);
      auto rows = C0;
      M2C_PARALLEL_FOR
      for (int64_t i = 0; i < M; ++i)
        gemm_serial(false, tb, 1, N, K, 0.5f, A.data() + i * K, K, B.data(), ldb, -1.5f,
                    rows.data() + i * N, N, Precision::bf16);
      EXPECT_TRUE(same_bits(ref, rows)) << "row by row " << M << "x" << N << "x" << K;
    }
  }
}

// An element's value does not depend on which rows / columns are computed with it.
TEST(GemmBf16, PositionIndependent) {
  M2C_REQUIRE_BF16();
  Rng rng(24);
  const int64_t M = 77, N = 150, K = 1301;
  const auto A = rnd(M * K, rng), B = rnd(K * N, rng);
  std::vector<float> full(M * N), part(M * N, 0.f);
  gemm(false, false, M, N, K, 1.f, A.data(), K, B.data(), N, 0.f, full.data(), N, Precision::bf16);
  const int64_t r0 = 5, r1 = 40, c0 = 7, c1 = 100;
  gemm_serial(false, false, r1 - r0, c1 - c0, K, 1.f, A.data() + r0 * K, K, B.data() + c0, N, 0.f,
              part.data() + r0 * N + c0, N, Precision::bf16);
  for (int64_t i = r0; i < r1; ++i)
    EXPECT_EQ(0, std::memcmp(full.data() + i * N + c0, part.data() + i * N + c0,
                             sizeof(float) * (c1 - c0)))
        << "row " << i;
}

// gemm_im2col in bf16 == gemm in bf16 on the materialised im2col matrix, bit for bit, both
// ways, on 1 and 2 threads, and within the bound; taps across sample edges, odd frame counts,
// several chunks, and (the last, 192 x 87600) two packed B blocks of the conv forward.
TEST(GemmBf16, Im2colBothWays) {
  M2C_REQUIRE_BF16();
  struct Case {
    int64_t C, N, T, K;
    int d, p;
    int64_t M;
  };
  ThreadsGuard guard;
  Ratios worst;
  for (const Case& c :
       {Case{7, 5, 30, 3, 1, 1, 13}, Case{200, 4, 30, 3, 9, 9, 20}, Case{3, 9, 7, 3, 3, 3, 5},
        Case{40, 11, 17, 5, 1, 2, 33}, Case{2, 3, 1, 1, 1, 0, 3}, Case{400, 64, 30, 3, 3, 3, 24},
        Case{64, 2920, 30, 3, 1, 1, 5}}) {
    Rng rng(c.C * 131 + c.T);
    const int64_t L = c.N * c.T, ldx = L + 3, rows = c.C * c.K;
    const std::vector<float> x = rnd(c.C * ldx, rng);
    const Im2colOperand im{x.data(), ldx, c.T, c.K, c.d, c.p};
    const std::vector<float> col = materialise_im2col(im, c.C, L);
    for (bool tb : {false, true}) {
      const int64_t N = tb ? rows : L, Kd = tb ? L : rows;
      const std::vector<float> A = rnd(c.M * Kd, rng), C0 = rnd(c.M * N, rng);
      std::vector<float> want = C0;
      gemm(false, tb, c.M, N, Kd, 1.f, A.data(), Kd, col.data(), L, 0.5f, want.data(), N,
           Precision::bf16);
      if (c.M * N * Kd < 3e7) {
        // col as op(B): (Kd, N) = col (rows, L) or col^T
        const Ratios r = check_bounds(false, tb, c.M, N, Kd, 1.f, A, col, 0.5f, C0, want);
        worst.rounded = std::max(worst.rounded, r.rounded);
      }
      for (int threads : {1, 2}) {
        set_num_threads(threads);
        std::vector<float> got = C0;
        gemm_im2col(tb, c.M, N, Kd, 1.f, A.data(), Kd, im, 0.5f, got.data(), N, Precision::bf16);
        EXPECT_TRUE(same_bits(want, got)) << "C " << c.C << " N " << c.N << " T " << c.T << " K "
                                          << c.K << " tb " << tb << " threads " << threads;
      }
    }
  }
  std::printf("[ bf16 bound ] im2col: largest |C - C_ref| / bound %.4g\n", worst.rounded);
}

// ---- the fallback ----

// Runs wherever Precision::bf16 falls back (no AVX512_BF16, or M2C_DISABLE_BF16=1, which
// GemmBf16.DisabledByEnvFallsBackWithOneWarning sets to run this here): every bf16 request
// gives the fp32 kernel's bits, bf16-stored operands widened.
TEST(GemmBf16Fallback, EqualsFp32) {
  if (bf16_gemm_available())
    GTEST_SKIP() << "the bf16 kernel runs here; DisabledByEnvFallsBackWithOneWarning re-runs "
                    "this test with M2C_DISABLE_BF16=1";
  EXPECT_EQ(gemm_inner_chunk(Precision::bf16), gemm_inner_chunk(Precision::fp32));
  Rng rng(25);
  ThreadsGuard guard;
  for (auto [M, N, K] :
       {std::tuple<int64_t, int64_t, int64_t>{13, 33, 257}, {300, 200, 1100}, {1, 7, 3}}) {
    for (int t = 0; t < 4; ++t) {
      const bool ta = t & 1, tb = t & 2;
      const auto A = rnd(M * K, rng), B = rnd(K * N, rng), C0 = rnd(M * N, rng);
      const auto A16 = stored(A), B16 = stored(B);
      std::vector<float> Aw(A.size()), Bw(B.size());
      from_bf16(A16.data(), Aw.data(), static_cast<int64_t>(A16.size()));
      from_bf16(B16.data(), Bw.data(), static_cast<int64_t>(B16.size()));
      const int64_t lda = ta ? M : K, ldb = tb ? K : N;
      for (int threads : {1, 2}) {
        set_num_threads(threads);
        auto want = C0, got = C0;
        gemm(ta, tb, M, N, K, 0.5f, A.data(), lda, B.data(), ldb, 1.f, want.data(), N);
        gemm(ta, tb, M, N, K, 0.5f, A.data(), lda, B.data(), ldb, 1.f, got.data(), N,
             Precision::bf16);
        EXPECT_TRUE(same_bits(want, got)) << M << "x" << N << "x" << K << " t=" << t;
        got = C0;
        gemm_serial(ta, tb, M, N, K, 0.5f, A.data(), lda, B.data(), ldb, 1.f, got.data(), N,
                    Precision::bf16);
        EXPECT_TRUE(same_bits(want, got)) << "serial";
        want = C0;
        got = C0;
        gemm(ta, tb, M, N, K, 0.5f, Aw.data(), lda, Bw.data(), ldb, 1.f, want.data(), N);
        gemm(ta, tb, M, N, K, 0.5f, A16.data(), lda, B16.data(), ldb, 1.f, got.data(), N,
             Precision::bf16);
        EXPECT_TRUE(same_bits(want, got)) << "bf16-stored";
      }
    }
  }
  const int64_t C = 9, T = 17, Kt = 3, L = 5 * T, Mo = 14;
  const auto x = rnd(C * L, rng);
  const Im2colOperand im{x.data(), L, T, Kt, 2, 2};
  for (bool tb : {false, true}) {
    const int64_t N = tb ? C * Kt : L, Kd = tb ? L : C * Kt;
    const auto A = rnd(Mo * Kd, rng);
    std::vector<float> want(Mo * N), got(Mo * N);
    gemm_im2col(tb, Mo, N, Kd, 1.f, A.data(), Kd, im, 0.f, want.data(), N);
    gemm_im2col(tb, Mo, N, Kd, 1.f, A.data(), Kd, im, 0.f, got.data(), N, Precision::bf16);
    EXPECT_TRUE(same_bits(want, got)) << "im2col tb=" << tb;
  }
}

// M2C_DISABLE_BF16=1 forces the fallback on this machine: this binary re-runs
// GemmBf16Fallback.EqualsFp32 under it, which must pass (not skip) and log exactly one warning.
TEST(GemmBf16, DisabledByEnvFallsBackWithOneWarning) {
  char exe[4096];
  const ssize_t n = readlink("/proc/self/exe", exe, sizeof exe - 1);
  ASSERT_GT(n, 0);
  exe[n] = '\0';
  const std::string cmd = "M2C_DISABLE_BF16=1 '" + std::string(exe) +
                          "' --gtest_filter=GemmBf16Fallback.EqualsFp32 2>&1";
  FILE* p = popen(cmd.c_str(), "r");
  ASSERT_NE(p, nullptr);
  std::string out;
  char buf[4096];
  for (size_t got; (got = std::fread(buf, 1, sizeof buf, p)) > 0;) out.append(buf, got);
  const int status = pclose(p);
  EXPECT_EQ(status, 0) << out;
  EXPECT_NE(out.find("[  PASSED  ] 1 test"), std::string::npos) << out;
  EXPECT_EQ(out.find("SKIPPED"), std::string::npos) << out;
  const std::string warn =
      "[warn] gemm: Precision::bf16 runs the fp32 kernel instead (M2C_DISABLE_BF16 is set)";
  size_t count = 0;
  for (size_t at = out.find(warn); at != std::string::npos; at = out.find(warn, at + 1)) ++count;
  EXPECT_EQ(count, 1u) << out;
}

}  // namespace
}  // namespace m2c::tensor
